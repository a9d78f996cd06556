"""Exercise 5.1: generalised advantage estimation (docs/ppo.md, The algorithm, step 2; Schulman et
al. 2016, eq. 16; edubiped/rl/ppo.py ``compute_gae``).

A rollout holds T steps of N agents. With d_t = 1 where the episode *terminated* at step t (no
future reward) and e_t = 1 where the segment ends at t (a termination, a time-limit truncation, a
time-horizon cut or the last step of the rollout: the next stored step belongs to another segment):

    δ_t = r_t + γ V(s_{t+1}) (1 - d_t) - V(s_t)          (the TD error)
    A_t = δ_t + γ λ (1 - e_t) A_{t+1}                    (backwards from t = T-1, A_T = 0)
    R_t = A_t + V(s_t)                                   (the value target)

Symbols and shapes, all torch tensors of shape (T, N): rewards r, values V(s_t), next_values
V(s_{t+1}) (the value of the state after step t in the same episode, even across a truncation),
terminated d and segment_ends e (bool); gamma γ and lambd λ are floats in [0, 1]. Returns
(advantages A, returns R), float tensors (T, N). λ = 0 gives the one-step TD error; λ = 1 the
discounted return minus the value, Monte Carlo to the segment's end.

Plugged in: ``edubiped.rl.ppo.compute_gae`` is this function; to train with yours, assign it
before training in the same Python process (``import edubiped.rl.ppo as ppo; ppo.compute_gae =
compute_gae``; the rollout looks it up in that module) and run a short training from Python.

Grade it:  edubiped grade 5.1 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import torch  # noqa: F401


def compute_gae(rewards, values, next_values, terminated, segment_ends, gamma, lambd):
    """(advantages, returns), tensors (T, N), by GAE (module docstring)."""
    raise NotImplementedError("Exercise 5.1: write compute_gae: δ_t, then A_t backwards, then R_t = A_t + V(s_t)")
