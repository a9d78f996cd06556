"""Exercise 2.1: jcalc and forward_kinematics against physics.reference on the pendulum and random trees."""
import pytest

from edubiped.grading.check import GradeFailure, check, close
from edubiped.grading.models import models, random_state
from physics import reference

EXERCISE = "2.1"


@pytest.mark.points(2)
def test_jcalc(student, rng):
    """jcalc: XJ and S of every joint (free and revolute) at random configurations"""
    for name, model in models(rng):
        q, _ = random_state(model, rng)
        for i in range(model.n_bodies):
            XJ, S = reference.jcalc(model, i, q)
            got = student.jcalc(model, i, q)
            check(isinstance(got, tuple) and len(got) == 2, f"jcalc must return (XJ, S), got {type(got).__name__}")
            kind = "free" if i == 0 else "revolute"
            close(got[0], XJ, f"jcalc XJ of body {i} ({kind} joint), {name}")
            close(got[1], S, f"jcalc S of body {i} ({kind} joint), {name}")


def _fk(student, model, q, qd):
    got = student.forward_kinematics(model, q, qd)
    check(isinstance(got, tuple) and len(got) == 5,
          f"forward_kinematics must return (Xup, S, v, c, X0), got {type(got).__name__}")
    return got


@pytest.mark.points(2)
def test_transforms(student, rng):
    """Xup and X0 of every body (the world poses) on random trees"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        expected, got = reference.forward_kinematics(model, q, qd), _fk(student, model, q, qd)
        close(got[0], expected[0], f"Xup, {name}")
        close(got[4], expected[4], f"X0, {name}")


@pytest.mark.points(2)
def test_velocities(student, rng):
    """the body velocities v on random trees"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        close(_fk(student, model, q, qd)[2], reference.forward_kinematics(model, q, qd)[2],
              f"v at a random q, q̇, {name}")


@pytest.mark.points(1)
def test_velocity_products(student, rng):
    """the velocity-product accelerations c = v × vJ, and the S list"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        expected, got = reference.forward_kinematics(model, q, qd), _fk(student, model, q, qd)
        close(got[3], expected[3], f"c at a random q, q̇, {name}")
        if len(got[1]) != model.n_bodies:
            raise GradeFailure(f"S must be a list of {model.n_bodies} matrices, one per body, got {len(got[1])}")
        for i, S in enumerate(expected[1]):
            close(got[1][i], S, f"S[{i}], {name}")
