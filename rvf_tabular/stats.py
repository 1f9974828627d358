"""Statistics used by every experiment: mean and standard error, paired differences, Welch's test.

One definition each, on ``scipy.stats``: the standard error is the sample standard deviation with
Bessel's correction over sqrt(n) (``scipy.stats.sem``); confidence intervals use Student's t;
Welch's unequal-variance t-test is ``scipy.stats.ttest_ind(equal_var=False)``. Inputs are 1-d
samples of finite numbers (diverged runs are excluded by the caller and reported, never averaged);
a non-finite value is a ValueError.

``scipy.stats`` takes about a second to import, so nothing here imports it at module level, and the
common functions need no ``scipy.stats`` at all: the standard error (``summary``, ``standard_error``,
``mean_and_se``) is ``scipy.stats.sem``'s own formula, ``std(ddof=1) / n ** 0.5`` along the sample
axis moved last, in NumPy, and Student's t quantile (``confidence_interval``, ``t_critical``) is
``scipy.special.stdtrit``, which ``scipy.stats.t.ppf`` calls (the same floats, checked against
``scipy.stats`` in ``tests/test_stats.py``). The paired and Welch tests import ``scipy.stats`` when
called.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["summary", "standard_error", "confidence_interval", "paired_difference", "welch_test", "t_critical",
           "mean_and_se"]


def _sample(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-d sample, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must hold finite numbers (exclude diverged runs first), got {a[~np.isfinite(a)][:3]}")
    return a


def mean_and_se(x, axis: int = 0):
    """Mean and standard error of ``x`` along ``axis`` (the seeds), for curves: ``(mean, se)`` arrays.

    se = s / sqrt(n) with the Bessel-corrected s (``scipy.stats.sem``'s formula); ``se`` is None for n < 2 and
    both are None for n = 0. Every entry must be finite (diverged runs are left out by the caller).
    """
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        raise ValueError(f"x must have an axis of samples, got a scalar {float(a)!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError("x must hold finite numbers (exclude diverged runs first)")
    n = a.shape[axis]
    if n == 0:
        return None, None
    return a.mean(axis=axis), (_sem(a, axis) if n > 1 else None)


def _scipy_stats():
    """``scipy.stats``, imported on first use (it is slow to import)."""
    from scipy import stats

    return stats


def _sem(a: np.ndarray, axis: int = 0):
    """``scipy.stats.sem(a, axis, ddof=1)`` of finite samples (two or more along ``axis``), as scipy
    computes it: the sample axis moved last, ``std(ddof=1) / n ** 0.5``."""
    return np.std(np.moveaxis(a, axis, -1), axis=-1, ddof=1) / a.shape[axis] ** 0.5


def _t_quantile(p: float, dof: float) -> float:
    """Student's t quantile at probability ``p``: ``scipy.special.stdtrit(dof, p)``, the function
    ``scipy.stats.t.ppf(p, dof)`` evaluates (loc 0, scale 1)."""
    from scipy.special import stdtrit

    return float(stdtrit(dof, p))


def standard_error(x) -> float | None:
    """s / sqrt(n) with the Bessel-corrected s; None for fewer than two values."""
    a = _sample(x, "x")
    return float(_sem(a)) if a.size > 1 else None


def summary(x) -> dict:
    """{"mean", "se", "std", "n"} of a sample (se and std None below two values, mean None if empty)."""
    a = _sample(x, "x")
    return {"mean": float(a.mean()) if a.size else None, "se": standard_error(a),
            "std": float(a.std(ddof=1)) if a.size > 1 else None, "n": int(a.size)}


def confidence_interval(x, level: float = 0.95) -> tuple[float, float] | None:
    """Student-t interval mean -+ t_{(1+level)/2, n-1} se; None below two values."""
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    a = _sample(x, "x")
    if a.size < 2:
        return None
    half = _t_quantile(0.5 + level / 2, a.size - 1) * standard_error(a)
    return float(a.mean() - half), float(a.mean() + half)


def paired_difference(a, b) -> dict:
    """Mean and standard error of a_i - b_i over paired samples (same seeds), with the paired t-test p."""
    x, y = _sample(a, "a"), _sample(b, "b")
    if x.shape != y.shape:
        raise ValueError(f"a and b must be paired samples of the same length, got {x.size} and {y.size}")
    d = x - y
    out = summary(d)
    out["p"] = float(_scipy_stats().ttest_rel(x, y).pvalue) if d.size > 1 and d.std() > 0 else None
    return out


def t_critical(dof: float, level: float = 0.05) -> float:
    """The two-sided critical value of Student's t at ``dof`` degrees of freedom and significance ``level``."""
    return _t_quantile(1.0 - level / 2.0, dof)


def welch_test(a, b) -> dict:
    """Welch's t-test of mean(a) != mean(b): {"diff", "t", "dof", "p"} (None where undefined)."""
    x, y = _sample(a, "a"), _sample(b, "b")
    diff = float(x.mean() - y.mean()) if x.size and y.size else None
    if x.size < 2 or y.size < 2 or (x.std() == 0 and y.std() == 0):
        return {"diff": diff, "t": None, "dof": None, "p": None}
    r = _scipy_stats().ttest_ind(x, y, equal_var=False)
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    dof = (vx + vy) ** 2 / (vx ** 2 / (x.size - 1) + vy ** 2 / (y.size - 1))
    return {"diff": diff, "t": float(r.statistic), "dof": float(dof), "p": float(r.pvalue)}
