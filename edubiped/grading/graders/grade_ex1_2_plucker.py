"""Exercise 1.2: plux and force_transform against physics.reference, and power invariance."""
import numpy as np
import pytest

from edubiped.grading.check import check, close
from edubiped.grading.models import rotation_matrix
from physics import reference

EXERCISE = "1.2"


@pytest.mark.points(1)
def test_example(student):
    """plux: a spin about A's z moves B's origin, one metre along x, along +y"""
    X = np.asarray(student.plux(np.eye(3), np.array([1.0, 0.0, 0.0])), dtype=float)
    close(X @ [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0, 0, 1, 0, 1, 0],
          "plux(1, (1, 0, 0)) @ (0, 0, 1, 0, 0, 0)")


@pytest.mark.points(3)
def test_plux_random(student, rng):
    """plux matches physics.reference.plux for random rotations and offsets"""
    for n in range(8):
        E, r = rotation_matrix(rng), rng.normal(size=3)
        close(student.plux(E, r), reference.plux(E, r),
              f"plux(E, r), random pose {n + 1} of 8 with r = {np.round(r, 3)}")


@pytest.mark.points(2)
def test_force_transform(student, rng):
    """force_transform(X) is X⁻ᵀ for random Plücker transforms"""
    for n in range(8):
        X = reference.plux(rotation_matrix(rng), rng.normal(size=3))
        close(student.force_transform(X), np.linalg.inv(X).T, f"force_transform(X), random X {n + 1} of 8")


@pytest.mark.points(1)
def test_power(student, rng):
    """the power (X m) · (X* f) equals m · f"""
    for n in range(5):
        E, r = rotation_matrix(rng), rng.normal(size=3)
        m, f = rng.normal(size=(2, 6))
        X = np.asarray(student.plux(E, r), dtype=float)
        X_star = np.asarray(student.force_transform(X), dtype=float)
        got, expected = (X @ m) @ (X_star @ f), m @ f
        check(abs(got - expected) <= 1e-8 * (1 + abs(expected)),
              f"(X m) · (X* f) = {got:.6g} but m · f = {expected:.6g} (random pose {n + 1} of 5)")
