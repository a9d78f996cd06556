"""Exercise 5.1: compute_gae against edubiped.rl.ppo.compute_gae, and its λ = 0 and λ = 1 limits."""
import numpy as np
import pytest
import torch

from edubiped.grading.check import check, close
from edubiped.rl.ppo import compute_gae

EXERCISE = "5.1"


def _rollout(rng, T=12, N=3, p_end=0.2, p_terminated=0.5):
    # float32, as in a real rollout (the package's GAE then computes in float32: hence the tolerance)
    rewards, values, next_values = (torch.tensor(rng.normal(size=(T, N)), dtype=torch.float32) for _ in range(3))
    segment_ends = torch.tensor(rng.random((T, N)) < p_end)
    segment_ends[-1] = True  # the rollout's last step ends every segment
    terminated = segment_ends & torch.tensor(rng.random((T, N)) < p_terminated)
    return rewards, values, next_values, terminated, segment_ends


def _pair(got):
    check(isinstance(got, (tuple, list)) and len(got) == 2,
          f"compute_gae must return (advantages, returns), got {type(got).__name__}")
    return got


def _check(student, rollout, gamma, lambd, what, expected=None):
    expected = compute_gae(*rollout, gamma, lambd) if expected is None else expected
    advantages, returns = _pair(student.compute_gae(*rollout, gamma, lambd))
    close(advantages, expected[0], f"advantages, {what} (γ = {gamma}, λ = {lambd})", atol=1e-5, rtol=1e-5)
    close(returns, expected[1], f"returns, {what} (γ = {gamma}, λ = {lambd})", atol=1e-5, rtol=1e-5)


@pytest.mark.points(3)
def test_random(student, rng):
    """random rollouts with terminations and truncations, against the package's compute_gae"""
    for n in range(4):
        gamma, lambd = float(rng.uniform(0.9, 1.0)), float(rng.uniform(0.8, 1.0))
        _check(student, _rollout(rng), gamma, lambd, f"random rollout {n + 1} of 4 (T 12, N 3)")


@pytest.mark.points(1)
def test_lambda_zero(student, rng):
    """λ = 0: the advantage is the one-step TD error δ_t"""
    rewards, values, next_values, terminated, ends = rollout = _rollout(rng)
    delta = rewards + 0.99 * next_values * (~terminated).float() - values
    _check(student, rollout, 0.99, 0.0, "λ = 0 (A = δ)", (delta, delta + values))


@pytest.mark.points(1)
def test_lambda_one(student, rng):
    """λ = 1, one segment: A_t = Σ γ^l r_(t+l) + γ^(T-t) V(s_T) - V(s_t)"""
    T, gamma = 10, 0.9
    rewards, values, next_values, terminated, ends = _rollout(rng, T=T, N=2, p_end=0.0, p_terminated=0.0)
    next_values[:-1] = values[1:]  # one episode: the state after step t is the state of step t + 1
    expected = torch.zeros_like(rewards)
    for t in range(T):
        discounts = torch.tensor([gamma ** l for l in range(T - t)], dtype=rewards.dtype)[:, None]
        expected[t] = (discounts * rewards[t:]).sum(0) + gamma ** (T - t) * next_values[-1] - values[t]
    _check(student, (rewards, values, next_values, terminated, ends), gamma, 1.0,
           "one segment of 10 steps, truncated at its end (Monte Carlo)", (expected, expected + values))


@pytest.mark.points(1)
def test_segment_end_stops(student):
    """an advantage never flows back across a segment end (the off-by-one to avoid)"""
    rewards = torch.tensor([[0.0], [0.0], [10.0]], dtype=torch.float32)
    zeros = torch.zeros_like(rewards)
    ends = torch.tensor([[False], [True], [True]])
    _check(student, (rewards, zeros, zeros, torch.zeros_like(ends), ends), 0.9, 0.95,
           "rewards (0, 0, 10), a segment end at step 1: steps 0 and 1 must not see the 10")


@pytest.mark.points(1)
def test_termination_zeroes_bootstrap(student):
    """a termination drops γ V(s_(t+1)); a truncation keeps it"""
    rewards, values = torch.ones(1, 2, dtype=torch.float32), torch.zeros(1, 2, dtype=torch.float32)
    next_values = torch.full((1, 2), 5.0, dtype=torch.float32)
    terminated, ends = torch.tensor([[True, False]]), torch.tensor([[True, True]])
    expected = torch.tensor([[1.0, 1.0 + 0.9 * 5.0]], dtype=torch.float32)
    _check(student, (rewards, values, next_values, terminated, ends), 0.9, 0.95,
           "r = 1, V(s_(t+1)) = 5: agent 0 terminated, agent 1 truncated", (expected, expected))
    np.testing.assert_allclose(compute_gae(rewards, values, next_values, terminated, ends, 0.9, 0.95)[0], expected)
