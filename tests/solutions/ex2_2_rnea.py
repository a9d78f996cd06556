"""Instructor solution of Exercise 2.2 (RNEA), written out in full."""
import numpy as np

from ex1_1_cross_products import crf
from ex2_1_forward_kinematics import forward_kinematics


def rnea(model, q, qd, qdd, f_ext=None):
    t = model.tree
    Xup, S, v, c, X0 = forward_kinematics(model, q, qd)
    a0 = -np.concatenate([np.zeros(3), t.gravity])
    a, f = np.zeros((t.n_bodies, 6)), np.zeros((t.n_bodies, 6))
    for i in range(t.n_bodies):
        dofs = slice(t.v_index[i], t.v_index[i] + t.n_dof[i])
        parent = t.parent[i]
        a[i] = Xup[i] @ (a[parent] if parent >= 0 else a0) + S[i] @ qdd[dofs] + c[i]
        f[i] = t.inertia[i] @ a[i] + crf(v[i]) @ t.inertia[i] @ v[i]
        if f_ext is not None:
            f[i] -= np.linalg.inv(X0[i]).T @ f_ext[i]
    tau = np.zeros(t.nv)
    for i in reversed(range(t.n_bodies)):
        tau[t.v_index[i]:t.v_index[i] + t.n_dof[i]] = S[i].T @ f[i]
        if t.parent[i] >= 0:
            f[t.parent[i]] += Xup[i].T @ f[i]
    return tau
