"""Exercise 5.2: the PPO clipped losses (docs/ppo.md, The algorithm, step 3; Schulman et al. 2017,
eq. 7; edubiped/rl/ppo.py ``ppo_losses``; "37 implementation details of PPO" #9).

For a minibatch of B samples with the new and old log-probabilities of the actions taken and their
advantages Â, the ratio ρ = π_θ(a|s) / π_θold(a|s) = exp(log π_θ - log π_θold), and

    L_clip = -mean( min(ρ Â, clip(ρ, 1 - ε, 1 + ε) Â) )                        (policy loss)
    L_V    = ½ mean( max((V - R)², (V_old + clip(V - V_old, -ε, ε) - R)²) )     (clipped value loss)

The min makes the objective pessimistic: a step that already moved ρ outside [1 - ε, 1 + ε] in the
direction the advantage asks for gets no more gradient. The value loss is clipped the same way
around the old values.

Task: write ``clipped_surrogate_loss(log_probs, old_log_probs, advantages, clip_epsilon)`` and
``clipped_value_loss(values, old_values, returns, clip_epsilon)``. Inputs: torch float tensors of
shape (B,) (log_probs and values carry gradients); clip_epsilon ε a float (0.2). Each returns a
scalar tensor, made of torch operations so that ``loss.backward()`` works. No advantage
normalisation here (the package does it before, per minibatch).

Plugged in: ``ppo_losses`` computes the same two terms (with ``normalize_advantage=False``); its
update minimises L_clip + c_V L_V - β H.

Grade it:  edubiped grade 5.2 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import torch  # noqa: F401


def clipped_surrogate_loss(log_probs, old_log_probs, advantages, clip_epsilon):
    """L_clip = -mean(min(ρ Â, clip(ρ, 1 - ε, 1 + ε) Â)), a scalar tensor (module docstring)."""
    raise NotImplementedError("Exercise 5.2: write the clipped surrogate loss L_clip")


def clipped_value_loss(values, old_values, returns, clip_epsilon):
    """L_V = ½ mean(max((V - R)², (V_old + clip(V - V_old, -ε, ε) - R)²)), a scalar tensor."""
    raise NotImplementedError("Exercise 5.2: write the clipped value loss L_V")
