"""Instructor solution of Exercise 2.6 (one contact impulse with Coulomb friction), written out in full."""
import numpy as np


def contact_impulse(lam, J, Y, A, b_n, qd, mu):
    lam = np.array(lam, dtype=float)
    qd = np.array(qd, dtype=float)
    normal = max(0.0, lam[0] + (b_n - J[0] @ qd) / A[0])
    qd = qd + Y[0] * (normal - lam[0])
    lam[0] = normal
    tangent = lam[1:] - (J[1:] @ qd) / A[1:]
    size = np.linalg.norm(tangent)
    if size > mu * normal:
        tangent = tangent * (mu * normal / size) if size > 0.0 else np.zeros(2)
    qd = qd + Y[1] * (tangent[0] - lam[1]) + Y[2] * (tangent[1] - lam[2])
    lam[1:] = tangent
    return lam, qd
