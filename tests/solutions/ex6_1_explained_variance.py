"""Instructor solution of Exercise 6.1 (explained variance), written out in full."""


def explained_variance(predictions, targets):
    n = len(targets)
    mean = sum(float(x) for x in targets) / n
    variance = sum((float(x) - mean) ** 2 for x in targets) / (n - 1)
    if variance <= 0.0:
        return float("nan")
    residuals = [float(r) - float(v) for r, v in zip(targets, predictions)]
    residual_mean = sum(residuals) / n
    residual_variance = sum((x - residual_mean) ** 2 for x in residuals) / (n - 1)
    return 1.0 - residual_variance / variance
