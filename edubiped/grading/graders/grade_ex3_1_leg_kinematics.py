"""Exercise 3.1: foot_pose on the biped against physics.body_poses, the package's fast kinematics."""
import numpy as np
import pytest

import physics
from edubiped.grading.check import check, close
from edubiped.grading.models import biped, rotation_matrix
from physics.model import Model
from physics.reference import plux

EXERCISE = "3.1"
# Load physics.body_poses' compiled kernels now, at collection, so a test's time limit is the student's.
physics.body_poses(biped(), biped().neutral_configuration())


def _random_angles(model, rng):
    q = model.neutral_configuration()
    t = model.tree
    for j in range(6, model.nv):
        q[t.q_index[t.dof_body[j]]] = rng.uniform(t.lower[j], t.upper[j])
    return q


def _pose(student, model, q, foot, what):
    got = student.foot_pose(model, q, foot)
    check(isinstance(got, (tuple, list)) and len(got) == 2, f"foot_pose must return (R, p), got {type(got).__name__}")
    R, p = physics.body_poses(model, q)
    i = model.body_index(foot)
    close(got[1], p[i], f"p of {foot}, {what}", atol=1e-9)
    close(got[0], R[i], f"R of {foot}, {what}", atol=1e-9)


@pytest.mark.points(1)
def test_neutral(student):
    """the neutral pose: the left ankle at (0, 0.09, 0.076) m, the foot aligned with the world"""
    model = biped()
    _pose(student, model, model.neutral_configuration(), "foot_left", "the neutral pose")


@pytest.mark.points(2)
def test_random_angles(student, rng):
    """random joint angles within their limits, both feet"""
    model = biped()
    for n in range(5):
        q = _random_angles(model, rng)
        for foot in ("foot_left", "foot_right"):
            _pose(student, model, q, foot, f"random joint angles {n + 1} of 5, q[7:] = {np.round(q[7:], 2)}")


def _tilted(model, rng):
    """The biped with every joint but the pelvis' free one mounted turned by a random rotation (E_tree,
    and X_tree with it): the biped's own mounts are all the identity, where E and Eᵀ are one."""
    t = model.tree
    E = np.array([E if t.parent[i] < 0 else rotation_matrix(rng) @ E for i, E in enumerate(t.E_tree)])
    X = np.array([plux(E_i, r_i) for E_i, r_i in zip(E, t.r_tree)])
    return Model(model.body_names, model.dof_names, t._replace(E_tree=E, X_tree=X), model.neutral_configuration())


@pytest.mark.points(1)
def test_tilted_mounts(student, rng):
    """every joint mounted at a random rotation: E_tree, the parent-to-joint rotation, used the right way round"""
    model = _tilted(biped(), rng)
    for n in range(3):
        q = _random_angles(model, rng)
        for foot in ("foot_left", "foot_right"):
            _pose(student, model, q, foot, f"mounts turned at random, joint angles {n + 1} of 3")


@pytest.mark.points(2)
def test_random_root(student, rng):
    """random pelvis positions and orientations as well"""
    model = biped()
    for n in range(5):
        q = _random_angles(model, rng)
        q[0:3] = rng.normal(size=3)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
        for foot in ("foot_left", "foot_right"):
            _pose(student, model, q, foot, f"random pelvis pose and angles {n + 1} of 5, q[:7] = {np.round(q[:7], 2)}")
