"""Exercise 2.5: stable_pd_torque against physics.reference.stable_pd_torque, saturation and stability."""
import numpy as np
import pytest

from edubiped.grading.check import check, close
from physics import reference

EXERCISE = "2.5"


def _pair(got, what):
    check(isinstance(got, (tuple, list)) and len(got) == 2,
          f"{what}: stable_pd_torque must return (tau, implicit), got {type(got).__name__}")
    return got


@pytest.mark.points(1)
def test_example(student):
    """two drives, the second saturated: τ = (10, 20) N m, implicit = (0.11, 0) kg m²"""
    args = (100.0, 10.0, 0.0, 0.0, np.array([0.1, 0.5]), 0.01, 20.0)
    tau, implicit = _pair(student.stable_pd_torque(*args), "kp 100, kd 10, targets (0.1, 0.5), dt 0.01, max 20")
    expected = reference.stable_pd_torque(*args)
    close(tau, expected[0], "τ for kp 100, kd 10, q 0, q̇ 0, targets (0.1, 0.5) rad, dt 0.01 s, max 20 N m")
    close(implicit, expected[1], "implicit term for the same drives")


@pytest.mark.points(2)
def test_random(student, rng):
    """random gains, states, targets and bounds (some saturated, some unbounded)"""
    n = 12
    kp, kd = rng.uniform(10, 500, n), rng.uniform(0, 50, n)
    q, qd, target = rng.normal(size=n), rng.normal(size=n) * 3, rng.normal(size=n)
    max_torque = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(5, 200, n))
    expected = reference.stable_pd_torque(kp, kd, q, qd, target, 0.005, max_torque)
    tau, implicit = _pair(student.stable_pd_torque(kp, kd, q, qd, target, 0.005, max_torque), "random drives")
    close(tau, expected[0], f"τ of 12 random drives (max_torque = {np.round(max_torque, 1)})")
    close(implicit, expected[1], "the implicit terms of 12 random drives")


@pytest.mark.points(1)
def test_unbounded(student):
    """max_torque = 0 means no bound, however large the torque"""
    tau, implicit = _pair(student.stable_pd_torque(1e4, 0.0, np.array([0.0]), np.array([0.0]), np.array([1.0]),
                                                   0.01, np.array([0.0])), "max_torque 0")
    close(tau, [1e4], "τ of kp 10⁴ toward 1 rad with max_torque = 0 (no bound)")
    close(implicit, [1.0], "implicit term dt (kd + dt kp) = 0.01 (0 + 0.01 · 10⁴)")


@pytest.mark.points(1)
def test_stiff_drive_is_stable(student):
    """a stiff drive (kp 10⁵) on a 0.25 kg m² hinge at dt = 10 ms settles at its target"""
    q, qd = 0.0, 0.0
    for _ in range(50):
        tau, implicit = _pair(student.stable_pd_torque(1e5, 100.0, q, qd, 0.5, 0.01, 0.0), "stiff drive")
        qd = qd + 0.01 * float(np.squeeze(tau)) / (0.25 + float(np.squeeze(implicit)))
        q = q + 0.01 * qd
    close(q, 0.5, "the hinge angle after 0.5 s of M̃ q̈ = τ, M̃ = 0.25 + implicit", atol=1e-3)


def plot(student, path):
    """(``edubiped grade --plot``) The step response of one drive (kp 100 N m/rad, kd 2 N m s/rad,
    ±20 N m) turning a 0.25 kg m² hinge from 0 to 0.5 rad, stepped 1.5 s at 10 ms with M̃ q̈ = τ
    (M̃ = 0.25 + implicit) with your stable_pd_torque and with the reference's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt, steps = 0.01, 150

    def response(drive):
        q, qd, rows = 0.0, 0.0, [(0.0, 0.0)]
        for _ in range(steps):
            tau, implicit = drive(100.0, 2.0, np.array([q]), np.array([qd]), np.array([0.5]), dt, np.array([20.0]))
            tau, implicit = float(np.ravel(tau)[0]), float(np.ravel(implicit)[0])
            qd = qd + dt * tau / (0.25 + implicit)
            q = q + dt * qd
            rows.append((q, tau))
            if not np.isfinite(q) or abs(q) > 1e3:
                break
        return np.array(rows)

    theirs, mine = response(reference.stable_pd_torque), response(student.stable_pd_torque)
    figure, (angle, torque) = plt.subplots(1, 2, figsize=(10, 4))
    for axes, column, label in ((angle, 0, "hinge angle (rad)"), (torque, 1, "drive torque (N m)")):
        axes.plot(np.arange(len(theirs)) * dt, theirs[:, column], label="reference stable_pd_torque", lw=2.5, alpha=0.6)
        axes.plot(np.arange(len(mine)) * dt, mine[:, column], "--", label="your stable_pd_torque")
        axes.set_xlabel("time (s)")
        axes.set_ylabel(label)
        axes.grid(alpha=0.3)
    angle.axhline(0.5, color="grey", lw=0.8)
    angle.legend()
    figure.suptitle("Exercise 2.5: a step of 0.5 rad, kp 100, kd 2, max 20 N m, 10 ms steps")
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return "the step response with your drive and the reference's: angle and torque"
