"""Exercise 2.1: joint transforms and forward kinematics (docs/physics.md §2 Forward kinematics;
RBDA Table 4.1 and §4.4; physics/reference.py, "Kinematics and dynamics").

A model (``physics.model.Model``; ``model.tree`` holds its arrays) is a tree of NB bodies numbered
so that parent[i] < i; body 0 is the free-floating root. Work in body coordinates, as the book:

``jcalc(model, i, q)`` -> (XJ (6, 6), S (6, n_dof)): the joint transform and motion subspace of
body i's joint, with qi = tree.q_index[i]:

    revolute (tree.joint_type[i] == physics.REVOLUTE), unit axis a = tree.joint_axis[i], θ = q[qi] (rad):
        XJ = plux(R(a, θ)ᵀ, 0),         S = (a; 0) as a 6x1 column
    free (tree.joint_type[i] == physics.FREE), p = q[qi:qi+3] (m), quaternion = q[qi+3:qi+7] (w, x, y, z):
        XJ = plux(R(quaternion)ᵀ, p),   S = the 6x6 identity

with R(a, θ) = ``physics.reference.rotation`` and R(quaternion) = ``physics.reference.quaternion_rotation``.

``forward_kinematics(model, q, qd)`` -> (Xup (NB, 6, 6), S (a list of NB arrays), v (NB, 6), c (NB, 6),
X0 (NB, 6, 6)), for each body i in order, λ(i) = tree.parent[i] (-1: the world), the DoFs of body i
being qd[tree.v_index[i] : tree.v_index[i] + tree.n_dof[i]]:

    XJ, S_i = jcalc(model, i, q),   Xup_i = XJ @ tree.X_tree[i],   vJ = S_i @ q̇_i
    v_i = Xup_i @ v_λ(i) + vJ      (v_root = vJ)                   rad/s, m/s
    c_i = crm(v_i) @ vJ            (velocity-product acceleration)  rad/s², m/s²
    X0_i = Xup_i @ X0_λ(i)         (X0_root = Xup_root: world -> body i)

q (nq,), qd (nv,): float arrays. You may use physics.reference's plux, rotation,
quaternion_rotation and crm, or your own from Exercises 1.1 and 1.2 (``from ex1_2_plucker import
plux`` works: your folder is on the path), but not physics.reference.jcalc / forward_kinematics.

Plugged in: ``physics.reference.pose(X0[i])`` gives body i's world rotation and position; compare
with ``physics.body_poses(model, q)``, the fast kernel:

    import physics
    from physics.reference import pose
    from edubiped.biped import build
    model = build(); q = model.neutral_configuration()
    R, p = pose(forward_kinematics(model, q, np.zeros(model.nv))[4][8])
    print(p, physics.body_poses(model, q)[1][8])          # the left foot, twice

Grade it:  edubiped grade 2.1 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import numpy as np

from physics import FREE  # noqa: F401  (joint types: physics.FREE, physics.REVOLUTE)


def jcalc(model, i, q):
    """(XJ (6, 6), S (6, n_dof)) of body i's joint at configuration q (see the module docstring)."""
    raise NotImplementedError("Exercise 2.1: write jcalc(model, i, q) for the revolute and free joints")


def forward_kinematics(model, q, qd):
    """(Xup, S, v, c, X0) of every body, in body coordinates (see the module docstring)."""
    raise NotImplementedError("Exercise 2.1: write forward_kinematics(model, q, qd)")
