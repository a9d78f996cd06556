"""Instructor solution of Exercise 2.4 (ABA), written out in full."""
import numpy as np

from ex1_1_cross_products import crf
from ex2_1_forward_kinematics import forward_kinematics


def aba(model, q, qd, tau, f_ext=None):
    t = model.tree
    nb = t.n_bodies
    Xup, S, v, c, X0 = forward_kinematics(model, q, qd)
    IA = np.array(t.inertia, dtype=float)
    pA = np.array([crf(v[i]) @ t.inertia[i] @ v[i] for i in range(nb)])
    if f_ext is not None:
        for i in range(nb):
            pA[i] -= np.linalg.inv(X0[i]).T @ f_ext[i]

    def dofs(i):
        return slice(t.v_index[i], t.v_index[i] + t.n_dof[i])

    U, D_inv, u = [None] * nb, [None] * nb, [None] * nb
    for i in reversed(range(nb)):
        U[i] = IA[i] @ S[i]
        D_inv[i] = np.linalg.inv(S[i].T @ U[i])
        u[i] = tau[dofs(i)] - S[i].T @ pA[i]
        parent = t.parent[i]
        if parent >= 0:
            Ia = IA[i] - U[i] @ D_inv[i] @ U[i].T
            pa = pA[i] + Ia @ c[i] + U[i] @ D_inv[i] @ u[i]
            IA[parent] += Xup[i].T @ Ia @ Xup[i]
            pA[parent] += Xup[i].T @ pa
    a0 = -np.concatenate([np.zeros(3), t.gravity])
    a, qdd = np.zeros((nb, 6)), np.zeros(t.nv)
    for i in range(nb):
        parent = t.parent[i]
        a[i] = Xup[i] @ (a[parent] if parent >= 0 else a0) + c[i]
        qdd[dofs(i)] = D_inv[i] @ (u[i] - U[i].T @ a[i])
        a[i] += S[i] @ qdd[dofs(i)]
    return qdd
