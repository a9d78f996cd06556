"""Small models the physics tests share: a random tree and its random states (the graders' own,
``edubiped.grading.models``, so the tests and the graders exercise the same trees)."""
import numpy as np

from edubiped.grading.models import random_inertia, random_state  # noqa: F401  (the tests import them from here)
from edubiped.grading.models import random_tree as _random_tree


def random_tree(seed, n_bodies=6, gravity=(0.0, 0.0, -9.81)):
    """A floating base with n_bodies random bodies of 1-3 random axes each, random parents."""
    return _random_tree(np.random.default_rng(seed), n_bodies, gravity)
