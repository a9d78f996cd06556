"""Exercise 2.2: inverse dynamics with the recursive Newton-Euler algorithm (docs/physics.md §3;
RBDA Table 5.1; spatial_v2 ``ID``).

Given the motion (q, q̇, q̈), RNEA finds the generalised forces τ = H(q) q̈ + C(q, q̇, f_ext) that
cause it, in two sweeps over the tree, in body coordinates:

    root to leaves:  a_i = Xup_i a_λ(i) + S_i q̈_i + c_i          a_λ(root) = a_0 = -a_g = (0; -g)
                     f_i = I_i a_i + v_i ×* (I_i v_i) - X0_i⁻ᵀ f_ext_i
    leaves to root:  τ_i = S_iᵀ f_i,   f_λ(i) += Xup_iᵀ f_i

Symbols: Xup, S, v, c, X0 from forward kinematics (Exercise 2.1); I_i = model.tree.inertia[i] (6, 6),
the spatial inertia about body i's origin (kg, kg m, kg m²); a_g = (0, 0, 0, *model.tree.gravity)
(m/s²): gravity enters as an upward acceleration of the base; ×* is the force cross product
(crf, Exercise 1.1). f_ext (NB, 6) or None: external spatial forces in world coordinates about the
world origin (N m, N); X0_i⁻ᵀ takes them into body i's coordinates (force_transform, Exercise 1.2,
of X0_i is X0_i⁻ᵀ). q (nq,), qd, qdd (nv,); returns τ (nv,) (N m for joints; for the free root its
(moment; force) in its own coordinates).

You may use ``physics.reference.forward_kinematics``, ``crf``, ``plux_inverse`` (or your own
exercises), but not physics.reference.rnea or physics.rnea.

Check yourself: the book's pendulum, hanging at rest, needs only its weight held up:

    from physics.reference import example_pendulum
    model = example_pendulum()
    print(rnea(model, model.neutral_configuration(), np.zeros(7), np.zeros(7)))   # τ[5] = 11 kg · 9.81

Grade it:  edubiped grade 2.2 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import numpy as np


def rnea(model, q, qd, qdd, f_ext=None):
    """τ = H(q) q̈ + C(q, q̇, f_ext) (nv,), by the recursive Newton-Euler algorithm (module docstring)."""
    raise NotImplementedError("Exercise 2.2: write rnea(model, q, qd, qdd, f_ext=None)")
