"""Instructor solution of Exercise 2.3 (CRBA), written out in full."""
import numpy as np

from ex2_1_forward_kinematics import forward_kinematics


def crba(model, q):
    t = model.tree
    Xup, S, _, _, _ = forward_kinematics(model, q, np.zeros(t.nv))
    Ic = np.array(t.inertia, dtype=float)
    for i in reversed(range(1, t.n_bodies)):
        Ic[t.parent[i]] += Xup[i].T @ Ic[i] @ Xup[i]

    def dofs(i):
        return slice(t.v_index[i], t.v_index[i] + t.n_dof[i])

    H = np.zeros((t.nv, t.nv))
    for i in range(t.n_bodies):
        F = Ic[i] @ S[i]
        H[dofs(i), dofs(i)] = S[i].T @ F
        j = i
        while t.parent[j] >= 0:
            F = Xup[j].T @ F
            j = t.parent[j]
            H[dofs(i), dofs(j)] = F.T @ S[j]
            H[dofs(j), dofs(i)] = S[j].T @ F
    return H
