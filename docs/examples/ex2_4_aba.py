"""Exercise 2.4: forward dynamics with the articulated-body algorithm (docs/physics.md §5;
RBDA Table 7.1; spatial_v2 ``FDab``).

Given the state (q, q̇) and the forces τ, ABA finds the accelerations q̈ = H⁻¹ (τ - C) in O(NB),
in three sweeps, in body coordinates:

    1 (root to leaves)  IA_i = I_i,   pA_i = v_i ×* (I_i v_i) - X0_i⁻ᵀ f_ext_i
    2 (leaves to root)  U_i = IA_i S_i,   D_i = S_iᵀ U_i,   u_i = τ_i - S_iᵀ pA_i
                        if λ(i) >= 0:   Ia = IA_i - U_i D_i⁻¹ U_iᵀ
                                        pa = pA_i + Ia c_i + U_i D_i⁻¹ u_i
                                        IA_λ(i) += Xup_iᵀ Ia Xup_i,   pA_λ(i) += Xup_iᵀ pa
    3 (root to leaves)  a' = Xup_i a_λ(i) + c_i        (a_λ(root) = -a_g = (0; -g))
                        q̈_i = D_i⁻¹ (u_i - U_iᵀ a'),   a_i = a' + S_i q̈_i

Symbols: Xup, S, v, c, X0 from forward kinematics (Exercise 2.1); I_i = model.tree.inertia[i];
IA, pA: articulated-body inertia (6, 6) and bias force (6,); D_i is the book's d_i as an
n_dof x n_dof matrix (6x6 for the free root). q (nq,), qd, tau (nv,) (N m; N for the root's linear
part), f_ext (NB, 6) world coordinates about the world origin, or None; returns q̈ (nv,) (rad/s²,
m/s²; the root's in its own coordinates).

You may use ``physics.reference.forward_kinematics``, ``crf``, ``plux_inverse`` (or your own), but
not physics.reference.aba / crba, physics.aba / crba (solving H q̈ = τ - C is the check, not ABA).

Plugged in: with your ABA you can step a model. Drop the book's pendulum for half a second with
semi-implicit Euler (no ground here) and compare with the reference:

    from physics.reference import example_pendulum, integrate_positions, forward_kinematics as fk
    model = example_pendulum()
    q, qd, dt = model.neutral_configuration(), np.zeros(model.nv), 0.005
    qd[6] = 2.0                                             # the hinge swings at 2 rad/s
    for _ in range(100):
        qd = qd + dt * aba(model, q, qd, np.zeros(model.nv))
        q = integrate_positions(model, q, qd, fk(model, q, qd)[4], dt)
    print(np.round(q[:3], 3), round(q[7], 3))               # [-0.007 0. -0.26] 1.0: fell 1.26 m, hinge 1 rad

Grade it:  edubiped grade 2.4 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import numpy as np


def aba(model, q, qd, tau, f_ext=None):
    """q̈ (nv,) = H⁻¹ (τ - C), by the articulated-body algorithm (module docstring)."""
    raise NotImplementedError("Exercise 2.4: write aba(model, q, qd, tau, f_ext=None)")


if __name__ == "__main__":
    from physics.reference import example_pendulum

    model = example_pendulum()                              # released at rest: free fall, hinge still
    print(aba(model, model.neutral_configuration(), np.zeros(7), np.zeros(7)))   # [0 0 0 0 0 -9.81 0]
