"""Exercise 2.5: a stable-PD drive (docs/physics.md §8 Stable PD drives; Tan, Liu, Turk 2011).

An explicit PD drive τ = kp (q̄ - q) - kd q̇ goes unstable with stiff gains and a large time step.
Stable PD evaluates the spring at the *end* of the step, with the end-of-step velocity
q̇⁺ = q̇ + dt q̈:

    τ = kp (q̄ - q - dt q̇⁺) - kd q̇⁺ = [kp (q̄ - q - dt q̇) - kd q̇] - dt (kd + dt kp) q̈

so the bracket, at the current q̇, is the torque, and dt (kd + dt kp) is added to the diagonal of
the mass matrix M̃ (solving M̃ q̈ = τ - C then applies the implicit part). A drive whose bracket
exceeds max_torque in size (max_torque > 0) is saturated: the torque is ±max_torque and it adds
nothing to M̃. max_torque = 0 means no bound.

Task: write ``stable_pd_torque(kp, kd, q, qd, q_target, dt, max_torque)`` -> (τ, implicit term).
kp (N m/rad), kd (N m s/rad), q, q_target (rad), qd (rad/s), dt (s), max_torque (N m): numbers or
NumPy arrays of one entry per drive (all the same shape); returns two arrays of that shape: τ (N m)
and the term added to M̃'s diagonal (kg m²).

Plugged in: one hinge of inertia 0.25 kg m², a stiff drive kp = 10⁵ N m/rad, kd = 100 N m s/rad,
dt = 10 ms, at 0 and asked for 0.5 rad, with your drive:

    q, qd = 0.0, 0.0
    for step in range(50):
        tau, implicit = stable_pd_torque(1e5, 100.0, q, qd, 0.5, 0.01, 0.0)
        qd = qd + 0.01 * tau / (0.25 + implicit)           # M̃ q̈ = τ
        q = q + 0.01 * qd
    print(q)     # 0.5; with tau = 1e5 * (0.5 - q) - 100 * qd and implicit = 0 instead: -7e+80

Grade it:  edubiped grade 2.5 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import numpy as np


def stable_pd_torque(kp, kd, q, qd, q_target, dt, max_torque):
    """(τ, implicit diagonal term) of stable PD drives (module docstring)."""
    raise NotImplementedError("Exercise 2.5: write stable_pd_torque(kp, kd, q, qd, q_target, dt, max_torque)")
