"""Exercise 2.3: the joint-space inertia matrix with the composite-rigid-body algorithm
(docs/physics.md §4; RBDA Table 6.2; spatial_v2 ``HandC``).

H(q) (nv, nv) maps accelerations to forces, τ = H q̈ + C. CRBA builds it from composite inertias,
in body coordinates:

    Ic_i = I_i;   for i from the leaves (NB-1 down to 1):   Ic_λ(i) += Xup_iᵀ Ic_i Xup_i
    for each body i:   F = Ic_i S_i,   H_ii = S_iᵀ F
        j = i;  while λ(j) >= 0:   F = Xup_jᵀ F,   j = λ(j),   H_ij = Fᵀ S_j,   H_ji = H_ijᵀ

Symbols: Xup, S from forward kinematics (Exercise 2.1, at q̇ = 0); I_i = model.tree.inertia[i];
λ(i) = model.tree.parent[i]; H_ij is the block of rows of body i's DoFs (tree.v_index[i], n_dof[i]
of them) and columns of body j's. F (6, n_dof_i) is the force that accelerates i's subtree per unit
q̈_i, carried up to each ancestor. Units: kg m², kg m, kg. q (nq,); returns H (nv, nv), symmetric
positive definite.

You may use ``physics.reference.forward_kinematics`` (or your own), but not physics.reference.crba,
physics.crba, nor RNEA column by column (that is the check, not the algorithm).

Check yourself: ``crba(example_pendulum(), ...)[5, 5]`` is the total mass, 11 kg, and [6, 6] the
ball's 0.001 + 1 kg · (0.5 m)² = 0.251 kg m².

Grade it:  edubiped grade 2.3 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import numpy as np


def crba(model, q):
    """H(q) (nv, nv), the joint-space inertia matrix, by the composite-rigid-body algorithm."""
    raise NotImplementedError("Exercise 2.3: write crba(model, q)")
