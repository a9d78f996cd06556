"""Exercise 1.1: crm and crf against physics.reference, and the identities they obey."""
import numpy as np
import pytest

from edubiped.grading.check import check, close
from physics import reference

EXERCISE = "1.1"


@pytest.mark.points(1)
def test_crm_example(student):
    """crm: a spin about z turns a velocity along x toward y"""
    v = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    got = student.crm(v)
    close(np.asarray(got, dtype=float) @ [0.0, 0.0, 0.0, 1.0, 0.0, 0.0], [0, 0, 0, 0, 1, 0],
          "crm((0, 0, 1, 0, 0, 0)) @ (0, 0, 0, 1, 0, 0)")


@pytest.mark.points(2)
def test_crm_random(student, rng):
    """crm matches physics.reference.crm on random motion vectors"""
    for n in range(10):
        v = rng.normal(size=6)
        close(student.crm(v), reference.crm(v), f"crm(v), random v {n + 1} of 10 = {np.round(v, 3)}")


@pytest.mark.points(2)
def test_crf_random(student, rng):
    """crf matches physics.reference.crf on random motion vectors"""
    for n in range(10):
        v = rng.normal(size=6)
        close(student.crf(v), reference.crf(v), f"crf(v), random v {n + 1} of 10 = {np.round(v, 3)}")


@pytest.mark.points(1)
def test_identities(student, rng):
    """v × v = 0 and m · (v ×* f) = -(v × m) · f (power is frame-free)"""
    for n in range(5):
        v, m, f = rng.normal(size=(3, 6))
        close(np.asarray(student.crm(v), dtype=float) @ v, np.zeros(6), f"crm(v) @ v for v = {np.round(v, 3)}")
        left = m @ np.asarray(student.crf(v), dtype=float) @ f
        right = -(np.asarray(student.crm(v), dtype=float) @ m) @ f
        check(abs(left - right) <= 1e-8 * (1 + abs(right)),
              f"m · (crf(v) f) = {left:.6g} but -(crm(v) m) · f = {right:.6g}, for v = {np.round(v, 3)}: "
              "crf must be -crm(v)ᵀ")
