"""Exercise 2.3: crba against physics.reference.crba; symmetric, positive definite, and RNEA's columns."""
import numpy as np
import pytest

from edubiped.grading.check import check, close
from edubiped.grading.models import models, random_state
from physics import reference

EXERCISE = "2.3"


@pytest.mark.points(1)
def test_pendulum(student):
    """the pendulum: H[5, 5] = 11 kg, H[6, 6] = 0.251 kg m²"""
    model = reference.example_pendulum()
    q = model.neutral_configuration()
    close(student.crba(model, q), reference.crba(model, q), "H of the pendulum at its neutral configuration")


@pytest.mark.points(3)
def test_random(student, rng):
    """crba matches physics.reference.crba at random configurations of random trees"""
    for name, model in models(rng):
        q, _ = random_state(model, rng)
        close(student.crba(model, q), reference.crba(model, q), f"H at a random q, {name}")


@pytest.mark.points(1)
def test_symmetric_positive_definite(student, rng):
    """H is symmetric and positive definite"""
    for name, model in models(rng, count=2):
        q, _ = random_state(model, rng)
        H = np.asarray(student.crba(model, q), dtype=float)
        check(H.shape == (model.nv, model.nv), f"H must be ({model.nv}, {model.nv}), got {H.shape}, {name}")
        close(H, H.T, f"H - Hᵀ should be 0 (H symmetric), {name}")
        smallest = np.linalg.eigvalsh(H).min()
        check(smallest > 0, f"H is not positive definite: smallest eigenvalue {smallest:.3g}, {name}")


@pytest.mark.points(1)
def test_columns_from_rnea(student, rng):
    """column j of H is rnea(q, 0, e_j) - rnea(q, 0, 0)"""
    model = next(m for n, (_, m) in enumerate(models(rng, count=1)) if n == 1)
    q, _ = random_state(model, rng)
    zero = np.zeros(model.nv)
    H = np.asarray(student.crba(model, q), dtype=float)
    for j in range(model.nv):
        column = reference.rnea(model, q, zero, np.eye(model.nv)[j]) - reference.rnea(model, q, zero, zero)
        close(H[:, j], column, f"column {j} of H on a random tree against RNEA's")
