"""Instructor solution of Exercise 2.1 (jcalc, forward kinematics), written out in full."""
import numpy as np

from ex1_1_cross_products import crm
from ex1_2_plucker import plux, skew

FREE = 0


def rotation(axis, angle):
    A = skew(axis)
    return np.eye(3) + np.sin(angle) * A + (1.0 - np.cos(angle)) * A @ A


def quaternion_rotation(quat):
    w, u = quat[0], np.asarray(quat[1:], dtype=float)
    return (w * w - u @ u) * np.eye(3) + 2.0 * np.outer(u, u) + 2.0 * w * skew(u)


def jcalc(model, i, q):
    t = model.tree
    qi = t.q_index[i]
    if t.joint_type[i] == FREE:
        return plux(quaternion_rotation(q[qi + 3:qi + 7]).T, q[qi:qi + 3]), np.eye(6)
    axis = np.asarray(t.joint_axis[i], dtype=float)
    S = np.concatenate([axis, np.zeros(3)]).reshape(6, 1)
    return plux(rotation(axis, q[qi]).T, np.zeros(3)), S


def forward_kinematics(model, q, qd):
    t = model.tree
    nb = t.n_bodies
    Xup, X0 = np.zeros((nb, 6, 6)), np.zeros((nb, 6, 6))
    v, c, S = np.zeros((nb, 6)), np.zeros((nb, 6)), []
    for i in range(nb):
        XJ, S_i = jcalc(model, i, q)
        S.append(S_i)
        vi = t.v_index[i]
        vJ = S_i @ qd[vi:vi + t.n_dof[i]]
        Xup[i] = XJ @ t.X_tree[i]
        parent = t.parent[i]
        if parent < 0:
            v[i], X0[i] = vJ, Xup[i]
        else:
            v[i] = Xup[i] @ v[parent] + vJ
            X0[i] = Xup[i] @ X0[parent]
        c[i] = crm(v[i]) @ vJ
    return Xup, S, v, c, X0
