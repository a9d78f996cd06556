"""Exercise 2.2: rnea against physics.reference.rnea, with external forces, and τ(q̈) - τ(0) = H q̈."""
import numpy as np
import pytest

from edubiped.grading.check import close
from edubiped.grading.models import models, random_state
from physics import reference

EXERCISE = "2.2"


@pytest.mark.points(1)
def test_hanging_pendulum(student):
    """the pendulum hanging at rest: the root holds up 11 kg"""
    model = reference.example_pendulum()
    q, zero = model.neutral_configuration(), np.zeros(model.nv)
    close(student.rnea(model, q, zero, zero), reference.rnea(model, q, zero, zero),
          "rnea(pendulum at rest, q̈ = 0): gravity only", atol=1e-6)


@pytest.mark.points(3)
def test_random(student, rng):
    """rnea matches physics.reference.rnea at random q, q̇, q̈ on random trees"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        qdd = rng.normal(size=model.nv)
        close(student.rnea(model, q, qd, qdd), reference.rnea(model, q, qd, qdd), f"τ at random q, q̇, q̈, {name}",
              atol=1e-7)


@pytest.mark.points(2)
def test_external_forces(student, rng):
    """rnea with random external forces f_ext (world coordinates)"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        qdd, f_ext = rng.normal(size=model.nv), rng.normal(size=(model.n_bodies, 6))
        close(student.rnea(model, q, qd, qdd, f_ext), reference.rnea(model, q, qd, qdd, f_ext),
              f"τ with random f_ext, {name}", atol=1e-7)


@pytest.mark.points(1)
def test_linear_in_acceleration(student, rng):
    """τ(q̈) - τ(0) = H(q) q̈ (H from CRBA)"""
    for name, model in models(rng, count=2):
        q, qd = random_state(model, rng)
        qdd = rng.normal(size=model.nv)
        difference = np.asarray(student.rnea(model, q, qd, qdd), dtype=float) - np.asarray(
            student.rnea(model, q, qd, np.zeros(model.nv)), dtype=float)
        close(difference, reference.crba(model, q) @ qdd, f"rnea(q̈) - rnea(0) against H q̈, {name}", atol=1e-7)
