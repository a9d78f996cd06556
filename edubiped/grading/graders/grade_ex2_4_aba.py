"""Exercise 2.4: aba against physics.reference.aba, and against CRBA and RNEA (H q̈ + C = τ)."""
import numpy as np
import pytest

from edubiped.grading.check import close
from edubiped.grading.models import models, random_state
from physics import reference

EXERCISE = "2.4"


@pytest.mark.points(1)
def test_free_fall(student):
    """the pendulum released at rest falls at g, its hinge still"""
    model = reference.example_pendulum()
    q, zero = model.neutral_configuration(), np.zeros(model.nv)
    close(student.aba(model, q, zero, zero), reference.aba(model, q, zero, zero), "q̈ of the pendulum released at rest")


@pytest.mark.points(3)
def test_random(student, rng):
    """aba matches physics.reference.aba at random q, q̇, τ on random trees"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv)
        close(student.aba(model, q, qd, tau), reference.aba(model, q, qd, tau), f"q̈ at random q, q̇, τ, {name}",
              atol=1e-7)


@pytest.mark.points(2)
def test_inverts_rnea(student, rng):
    """H q̈ + C = τ: ABA's q̈, put into CRBA and RNEA, gives back τ"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv)
        qdd = np.asarray(student.aba(model, q, qd, tau), dtype=float)
        close(reference.crba(model, q) @ qdd + reference.rnea(model, q, qd, np.zeros(model.nv)), tau,
              f"H q̈ + C against τ, {name}", atol=1e-7)


@pytest.mark.points(1)
def test_external_forces(student, rng):
    """aba with random external forces f_ext (world coordinates)"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        tau, f_ext = rng.normal(size=model.nv), rng.normal(size=(model.n_bodies, 6))
        close(student.aba(model, q, qd, tau, f_ext), reference.aba(model, q, qd, tau, f_ext),
              f"q̈ with random f_ext, {name}", atol=1e-7)
