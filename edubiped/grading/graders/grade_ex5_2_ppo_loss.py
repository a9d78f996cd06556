"""Exercise 5.2: the clipped losses against edubiped.rl.ppo.ppo_losses, and the clipped gradient."""
import numpy as np
import pytest
import torch

from edubiped.grading.check import check, close
from edubiped.rl.ppo import ppo_losses

EXERCISE = "5.2"


class _Given:
    """A stand-in policy for ppo_losses whose log-probabilities and values are given tensors."""

    def __init__(self, log_probs, values):
        self.log_probs, self.values = log_probs, values

    def distribution(self, obs):
        return self

    def log_prob(self, actions):
        return self.log_probs[:, None]  # ppo_losses sums over the action dimension

    def entropy(self):
        return torch.zeros_like(self.log_probs)[:, None]

    def value(self, obs):
        return self.values


def _batch(rng, B=64, spread=0.4):
    old = torch.tensor(rng.normal(size=B) - 1.0)
    new = old + torch.tensor(rng.normal(size=B) * spread)  # ratios from about 0.5 to 2: many clipped
    advantages, returns = torch.tensor(rng.normal(size=B)), torch.tensor(rng.normal(size=B))
    old_values = returns + torch.tensor(rng.normal(size=B) * 0.5)
    values = old_values + torch.tensor(rng.normal(size=B) * 0.4)
    return new, old, advantages, values, old_values, returns


def _package(new, old, advantages, values, old_values, returns, epsilon):
    terms = ppo_losses(_Given(new, values), None, None, old, advantages, returns, old_values, epsilon,
                       clip_value_loss=True, normalize_advantage=False)
    return terms["policy_loss"], terms["value_loss"]


def _scalar(got, name):
    check(hasattr(got, "backward") and got.numel() == 1,
          f"{name} must return a scalar torch tensor, got {type(got).__name__} {getattr(got, 'shape', '')}")
    return got


@pytest.mark.points(3)
def test_policy_loss(student, rng):
    """the clipped surrogate loss matches ppo_losses' on random minibatches"""
    for n, epsilon in enumerate((0.2, 0.1, 0.3)):
        new, old, advantages, values, old_values, returns = _batch(rng)
        expected, _ = _package(new, old, advantages, values, old_values, returns, epsilon)
        got = _scalar(student.clipped_surrogate_loss(new, old, advantages, epsilon), "clipped_surrogate_loss")
        close(got.detach(), expected, f"L_clip of random minibatch {n + 1} of 3 (64 samples, ε = {epsilon})")


@pytest.mark.points(1)
def test_inside_clip_range(student, rng):
    """with every ratio inside [1 - ε, 1 + ε] the loss is -mean(ρ Â)"""
    old = torch.tensor(rng.normal(size=32))
    new = old + torch.tensor(rng.uniform(-0.05, 0.05, 32))
    advantages = torch.tensor(rng.normal(size=32))
    got = _scalar(student.clipped_surrogate_loss(new, old, advantages, 0.2), "clipped_surrogate_loss")
    close(got.detach(), -(torch.exp(new - old) * advantages).mean(), "L_clip with ratios within 5% of 1 (ε = 0.2)")


@pytest.mark.points(1)
def test_clipped_gradient(student):
    """no gradient through a sample already past 1 + ε with Â > 0 (or past 1 - ε with Â < 0)"""
    old = torch.zeros(4, dtype=torch.float64)
    new = torch.tensor([np.log(1.5), np.log(0.5), np.log(1.1), np.log(0.5)], requires_grad=True)
    advantages = torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=torch.float64)
    loss = _scalar(student.clipped_surrogate_loss(new, old, advantages, 0.2), "clipped_surrogate_loss")
    check(loss.requires_grad, "the loss does not depend on log_probs through torch operations: loss.backward() "
          "cannot train the policy (use torch.exp, torch.clamp, torch.min, not NumPy or .item())")
    loss.backward()
    expected = torch.tensor([0.0, 0.0, -1.1 / 4, -0.5 / 4], dtype=torch.float64)
    close(new.grad, expected, "d L_clip / d log π for ρ = (1.5, 0.5, 1.1, 0.5), Â = (1, -1, 1, 1), ε = 0.2")


@pytest.mark.points(2)
def test_value_loss(student, rng):
    """the clipped value loss matches ppo_losses' on random minibatches"""
    for n, epsilon in enumerate((0.2, 0.5)):
        new, old, advantages, values, old_values, returns = _batch(rng)
        _, expected = _package(new, old, advantages, values, old_values, returns, epsilon)
        got = _scalar(student.clipped_value_loss(values, old_values, returns, epsilon), "clipped_value_loss")
        close(got.detach(), expected, f"L_V of random minibatch {n + 1} of 2 (64 samples, ε = {epsilon})")
