"""Exercise 2.6: one contact impulse with Coulomb friction (docs/physics.md §9 Contacts and joint
limits; physics/reference.py ``contact_impulse``; E. Catto's projected Gauss-Seidel).

A contact is three constraint rows J (3, nv) on the end-of-step velocity q̇: the normal (row 0, world
z) and two tangents (rows 1, 2, x and y). Projected Gauss-Seidel visits each contact in turn and
updates its impulses λ = (λ_n, λ_x, λ_y) (N s) and q̇ so that the normal row is not approaching
faster than b_n and the tangents stick, within the friction cone. Each row r moves q̇ by
Y_r = (M̃⁻¹ J_rᵀ)ᵀ per unit impulse, A_r = J_r · Y_r is its effective inverse mass:

    λ_n⁺ = max(0, λ_n + (b_n - J_n q̇) / A_n),            q̇ += Y_n (λ_n⁺ - λ_n)     (push, never pull)
    λ_t' = λ_t - (J_t q̇) / A_t   for t = x, y, both from the same q̇ (after the normal update)
    λ_t⁺ = λ_t' · min(1, μ λ_n⁺ / |λ_t'|)                  (project onto the disc |λ_t| ≤ μ λ_n⁺)
    q̇ += Y_x (λ_x⁺ - λ_x) + Y_y (λ_y⁺ - λ_y)

Arguments: lam (3,) the warm-start impulses (N s); J, Y (3, nv); A (3,); b_n the normal row's target
velocity (m/s); qd (nv,) (rad/s, m/s); mu the friction coefficient. Returns (new lam (3,), new qd
(nv,)), new arrays (do not change the inputs). When |λ_t'| is 0, λ_t⁺ is 0.

Check yourself: a 1 kg point sliding at 3 m/s along x while sinking at 1 m/s, its DoFs (z, x, y):

    lam, qd = contact_impulse(np.zeros(3), np.eye(3), np.eye(3), np.ones(3), 0.0, np.array([-1.0, 3.0, 0.0]), 0.5)
    print(lam, qd)      # [ 1.  -0.5  0. ] [0.  2.5 0. ]: stopped in z, friction saturated at μ λ_n

Plugged in: ``physics.reference.pgs_sweep`` calls ``contact_impulse`` for every contact of a sub-step.

Grade it:  edubiped grade 2.6 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import numpy as np


def contact_impulse(lam, J, Y, A, b_n, qd, mu):
    """(new lam (3,), new qd (nv,)): one contact's projected Gauss-Seidel update (module docstring)."""
    raise NotImplementedError("Exercise 2.6: write contact_impulse(lam, J, Y, A, b_n, qd, mu)")
