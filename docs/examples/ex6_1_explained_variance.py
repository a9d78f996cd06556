"""Exercise 6.1: explained variance, is the critic learning? (docs/training.md, Healthy numbers;
edubiped/rl/ppo.py ``explained_variance``; the ``explained_variance`` column of metrics.csv).

After each rollout the trainer compares the critic's predictions V(s_t) with the value targets R_t
it will fit:

    EV = 1 - Var(R - V) / Var(R)

1 is a perfect critic, 0 is no better than predicting the mean return, below 0 is worse than that.
Var is the sample variance with Bessel's correction (divide by n - 1, torch's ``Tensor.var()``).
When the targets do not vary (Var(R) = 0), EV is undefined: return float("nan").

Task: write ``explained_variance(predictions, targets)``: predictions V and targets R are 1-D
torch tensors of the same length (≥ 2); returns a Python float.

Plugged in: read it in a run's metrics.csv (``edubiped plot RUN`` draws it in losses.png): it
should rise toward 0.5-0.9 as training goes.

Grade it:  edubiped grade 6.1
"""


def explained_variance(predictions, targets):
    """1 - Var(R - V) / Var(R) as a float; nan when Var(R) = 0 (module docstring)."""
    raise NotImplementedError("Exercise 6.1: write explained_variance = 1 - Var(R - V) / Var(R)")
