"""Exercise 6.1: explained_variance against edubiped.rl.ppo.explained_variance, and its landmarks."""
import math

import numpy as np
import pytest
import torch

from edubiped.grading.check import check, close
from edubiped.rl.ppo import explained_variance

EXERCISE = "6.1"


@pytest.mark.points(2)
def test_random(student, rng):
    """random critics, good and bad, against the package's explained_variance"""
    for n, noise in enumerate((0.1, 0.5, 1.0, 2.0)):
        targets = torch.tensor(rng.normal(size=200) * 3)
        predictions = targets + torch.tensor(rng.normal(size=200) * 3 * noise)
        got = student.explained_variance(predictions, targets)
        close(got, explained_variance(predictions, targets),
              f"explained variance of a critic with noise {noise} × the targets' spread (200 samples)", atol=1e-7)


@pytest.mark.points(1)
def test_landmarks(student, rng):
    """a perfect critic scores 1, the mean return 0"""
    targets = torch.tensor(rng.normal(size=50))
    close(student.explained_variance(targets.clone(), targets), 1.0, "explained variance of V = R (perfect)")
    close(student.explained_variance(torch.full_like(targets, float(targets.mean())), targets), 0.0,
          "explained variance of V = mean(R) (a constant)", atol=1e-7)
    close(student.explained_variance(targets + 5.0, targets), 1.0,
          "explained variance of V = R + 5 (a constant offset does not count)", atol=1e-7)


@pytest.mark.points(1)
def test_constant_targets(student):
    """constant targets give nan, not a division error"""
    got = student.explained_variance(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([2.0, 2.0, 2.0]))
    check(isinstance(got, float) and math.isnan(got) or (np.ndim(got) == 0 and np.isnan(float(got))),
          f"explained_variance with constant targets (2, 2, 2) must return nan, got {got!r}")
