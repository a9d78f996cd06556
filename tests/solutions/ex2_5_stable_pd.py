"""Instructor solution of Exercise 2.5 (stable PD), written out in full."""
import numpy as np


def stable_pd_torque(kp, kd, q, qd, q_target, dt, max_torque):
    kp, kd, q, qd, q_target, max_torque = (np.asarray(x, dtype=float) for x in (kp, kd, q, qd, q_target, max_torque))
    tau = kp * (q_target - q - dt * qd) - kd * qd
    saturated = (max_torque > 0.0) & (np.abs(tau) > max_torque)
    tau = np.where(saturated, np.sign(tau) * max_torque, tau)
    implicit = np.where(saturated, 0.0, dt * (kd + dt * kp))
    return tau, implicit
