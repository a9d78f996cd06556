"""Exercise 4.1: height and limb against edubiped.envs.rewards' own terms on random reward states."""
import numpy as np
import pytest

from edubiped.envs.rewards import TERMS, RewardState
from edubiped.grading.check import check, close

EXERCISE = "4.1"


def _state(rng, n=16):
    return RewardState(
        average_velocity=rng.normal(size=(n, 2)), target_velocity=rng.uniform(0, 2, n),
        yaw_rate=rng.normal(size=n) * 0.5, turn_rate=rng.uniform(-0.7, 0.7, n),
        pelvis_up=rng.uniform(-1, 1, n), torso_up=rng.uniform(-1, 1, n), pelvis_forward=rng.uniform(-1, 1, n),
        pelvis_height=rng.uniform(0.0, 1.2, n), pelvis_lateral=rng.normal(size=n),
        pelvis_speed=rng.uniform(0, 1, n),
        feet_contact=rng.random((n, 2)) < 0.5, touchdown_alternates=rng.random(n) < 0.5,
        hip_pitch_velocity=rng.normal(size=(n, 2)) * 4, actions=rng.uniform(-1, 1, (n, 14)),
        previous_actions=rng.uniform(-1, 1, (n, 14)),
        time_alive=rng.uniform(0, 10, n), clock_phase=rng.uniform(0, 1, n), terminated=rng.random(n) < 0.2,
        height_threshold=float(rng.uniform(0.6, 0.9)), episode_seconds=10.0,
        touchdown_air_time=rng.uniform(0, 1, (n, 2)) * (rng.random((n, 2)) < 0.3), swing_seconds=0.4,
        gait_period=float(rng.choice([0.0, 1.0])))


def _compare(student, name, rng):
    reference = TERMS[name].py_func
    s = _state(rng)
    for k in range(len(s.target_velocity)):
        got = getattr(student, name)(s, k)
        check(np.ndim(got) == 0, f"{name}(s, {k}) must return one number, got shape {np.shape(got)}")
        close(got, reference(s, k), f"{name}(s, k={k}) with pelvis_height {s.pelvis_height[k]:.3f} m, threshold "
              f"{s.height_threshold:.3f} m, hip rates {np.round(s.hip_pitch_velocity[k], 3)} rad/s")


@pytest.mark.points(2)
def test_height(student, rng):
    """height matches rewards.height on random states (above and below the threshold)"""
    _compare(student, "height", rng)


@pytest.mark.points(2)
def test_limb(student, rng):
    """limb matches rewards.limb on random states (under and at its 0.5 cap)"""
    _compare(student, "limb", rng)


@pytest.mark.points(1)
def test_penalties(student, rng):
    """both are penalties: ≤ 0, and 0 for a tall pelvis and legs in anti-phase"""
    s = _state(rng)
    s = s._replace(pelvis_height=np.full(16, 2.0), hip_pitch_velocity=np.array([[1.5, -1.5]] * 16))
    for k in range(3):
        close(student.height(s, k), 0.0, "height with the pelvis at 2 m, above the threshold")
        close(student.limb(s, k), 0.0, "limb with hip rates (1.5, -1.5) rad/s, in anti-phase")
    s = _state(rng)
    for k in range(16):
        check(float(student.height(s, k)) <= 0 and float(student.limb(s, k)) <= 0,
              f"a penalty must be ≤ 0: height {student.height(s, k)!r}, limb {student.limb(s, k)!r} for agent {k}")
