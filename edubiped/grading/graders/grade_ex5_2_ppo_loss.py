"""Exercise 5.2: the clipped losses against edubiped.rl.ppo.ppo_losses, and their gradients.

A loss is what ``loss.backward()`` trains with: besides its value, its gradient w.r.t. the inputs
that carry one (log_probs, values) must be autograd's of the formula (a loss computed in NumPy, a
``2 * loss.detach() - loss`` with the right value and the reversed gradient, or a branch fed a
detached input all lose points on every seed: test_gradients uses fixed minibatches). The student's
loss is computed in the sandbox, with its gradients (``student.differentiated``: the inputs with
``requires_grad`` are leaves there); the numbers come back and are compared here with autograd of
the package's formula."""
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
    loss, grads = student.differentiated("clipped_surrogate_loss", new, old, advantages, 0.2)
    loss = _scalar(loss, "clipped_surrogate_loss")
    check(loss.requires_grad, "the loss does not depend on log_probs through torch operations: loss.backward() "
          "cannot train the policy (use torch.exp, torch.clamp, torch.min, not NumPy or .item())")
    check(grads[0] is not None, "clipped_surrogate_loss's gradient does not reach log_probs (a .detach() or a copy "
          "in between?)")
    expected = torch.tensor([0.0, 0.0, -1.1 / 4, -0.5 / 4], dtype=torch.float64)
    close(grads[0], expected, "d L_clip / d log π for ρ = (1.5, 0.5, 1.1, 0.5), Â = (1, -1, 1, 1), ε = 0.2")


@pytest.mark.points(2)
def test_value_loss(student, rng):
    """the clipped value loss matches ppo_losses' on random minibatches"""
    for n, epsilon in enumerate((0.2, 0.5)):
        new, old, advantages, values, old_values, returns = _batch(rng)
        _, expected = _package(new, old, advantages, values, old_values, returns, epsilon)
        got = _scalar(student.clipped_value_loss(values, old_values, returns, epsilon), "clipped_value_loss")
        close(got.detach(), expected, f"L_V of random minibatch {n + 1} of 2 (64 samples, ε = {epsilon})")


def _gradient(loss, grad, name, wrt):
    """The sandbox's d loss / d leaf, or GradeFailure when the loss is not connected to the leaf by
    torch operations."""
    check(loss.requires_grad, f"{name} does not depend on {wrt} through torch operations: loss.backward() cannot "
          f"train it (use torch operations on the tensors given, not NumPy, .item(), .detach() or torch.tensor(...))")
    check(grad is not None, f"{name}'s gradient does not reach {wrt} (a .detach() or a copy in between?)")
    return grad


@pytest.mark.points(2)
def test_gradients(student):
    """the gradients of L_clip w.r.t. log π and of L_V w.r.t. V are autograd's of the formulas (fixed minibatches)"""
    rng = np.random.default_rng(52)  # the same minibatches on every seed: a wrong gradient always shows
    for n, epsilon in enumerate((0.2, 0.5)):
        new, old, advantages, values, old_values, returns = _batch(rng)
        what = f"fixed minibatch {n + 1} of 2 (64 samples, ε = {epsilon})"
        leaves = {}
        for key, tensor in (("new", new), ("values", values)):
            leaves[key, "package"] = tensor.clone().requires_grad_(True)
            leaves[key, "student"] = tensor.clone().requires_grad_(True)
        policy, value = _package(leaves["new", "package"], old, advantages, leaves["values", "package"], old_values,
                                 returns, epsilon)
        expected_policy, = torch.autograd.grad(policy, leaves["new", "package"])
        expected_value, = torch.autograd.grad(value, leaves["values", "package"])
        for name, symbol, wrt, args, expected, expected_grad in (
                ("clipped_surrogate_loss", "L_clip", ("log_probs", "log π"),
                 (leaves["new", "student"], old, advantages), policy, expected_policy),
                ("clipped_value_loss", "L_V", ("values", "V"), (leaves["values", "student"], old_values, returns),
                 value, expected_value)):
            got, grads = student.differentiated(name, *args, epsilon)
            got = _scalar(got, name)
            close(got.detach(), expected.detach(), f"{symbol} of {what}")
            close(_gradient(got, grads[0], name, wrt[0]), expected_grad,
                  f"d {symbol} / d {wrt[1]} of {what} (autograd of the formula: a wrong sign, a missing branch or a "
                  "detached input shows here)", atol=1e-10, rtol=1e-6)
