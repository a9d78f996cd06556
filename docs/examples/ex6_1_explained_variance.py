"""Exercise 6.1: explained variance, is the critic learning? (docs/training.md, Healthy numbers;
edubiped/rl/ppo.py ``explained_variance``; the ``explained_variance`` column of metrics.csv).

After each rollout the trainer compares the critic's predictions V(s_t) with the value targets R_t
it will fit:

    EV = 1 - Var(R - V) / Var(R)

1 is a perfect critic, 0 is no better than predicting the mean return, below 0 is worse than that.
Var is a variance about the mean: Var(x) = Σ (x_i - mean(x))² / m. The divisor m cancels out of the
ratio, so Bessel's correction (m = n - 1, torch's ``Tensor.var()``) and m = n give the same EV, as
long as both variances use the same one; what matters is that both are centred (Var(R - V) is not
the mean squared error: a critic off by a constant still explains all the variance). When the
targets do not vary (Var(R) = 0), EV is undefined: return float("nan").

Task: write ``explained_variance(predictions, targets)``: predictions V and targets R are 1-D
torch tensors of the same length (≥ 2); returns a Python float.

Plugged in: read it in a run's metrics.csv (``edubiped plot RUN`` draws it in losses.png): it
should rise toward 0.5-0.9 as training goes.

Grade it:  edubiped grade 6.1 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""


def explained_variance(predictions, targets):
    """1 - Var(R - V) / Var(R) as a float; nan when Var(R) = 0 (module docstring)."""
    raise NotImplementedError("Exercise 6.1: write explained_variance = 1 - Var(R - V) / Var(R)")
