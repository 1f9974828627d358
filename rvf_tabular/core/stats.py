"""Statistics used by every experiment: mean and standard error, paired differences, Welch's test.

One definition each, on ``scipy.stats``: the standard error is the sample standard deviation with
Bessel's correction over sqrt(n) (``scipy.stats.sem``); confidence intervals use Student's t;
Welch's unequal-variance t-test is ``scipy.stats.ttest_ind(equal_var=False)``. The aggregate
statistics over tasks of Agarwal et al. (NeurIPS 2021, "Deep reinforcement learning at the edge of the
statistical precipice") are NumPy only: the interquartile mean, the probability of improvement, the
performance profile, and their stratified bootstrap intervals (seeds resampled within each task). Inputs are 1-d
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

from .checks import check_int, check_scalar, numbers

__all__ = ["summary", "standard_error", "confidence_interval", "paired_difference", "welch_test", "t_critical",
           "mean_and_se", "iqm", "balanced_iqm", "stratified_bootstrap_indices", "percentile_interval", "iqm_ci",
           "probability_of_improvement", "probability_of_improvement_ci", "performance_profile",
           "performance_profile_band"]


def _level(level) -> float:
    """The level of an interval: a number in (0, 1)."""
    return check_scalar("level", level, 0.0, 1.0, open_interval=True)


def _finite(a: np.ndarray, name: str) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must hold finite numbers (exclude diverged runs first), got {a[~np.isfinite(a)][:3]}")
    return a


def _sample(x, name: str) -> np.ndarray:
    """A 1-d sample of finite real numbers (strings, booleans and complex numbers refused)."""
    a = numbers(name, x)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-d sample, got shape {a.shape}")
    return _finite(a, name)


def mean_and_se(x, axis: int = 0):
    """Mean and standard error of ``x`` along ``axis`` (the seeds), for curves: ``(mean, se)`` arrays.

    se = s / sqrt(n) with the Bessel-corrected s (``scipy.stats.sem``'s formula); ``se`` is None for n < 2 and
    both are None for n = 0. Every entry must be finite (diverged runs are left out by the caller).
    """
    a = numbers("x", x)
    if a.ndim == 0:
        raise ValueError(f"x must have an axis of samples, got a scalar {float(a)!r}")
    axis = check_int("axis", axis, -a.ndim, a.ndim - 1)
    _finite(a, "x")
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
    level = _level(level)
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
    dof = check_scalar("dof", dof, 0.0, open_interval=True)
    return _t_quantile(1.0 - _level(level) / 2.0, dof)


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


# ------------------------------------------------------------------ aggregates over tasks x seeds
def _tasks(samples, name: str) -> list[np.ndarray]:
    """A list of per-task 1-d samples of finite numbers, each with at least one value."""
    if isinstance(samples, np.ndarray) or not hasattr(samples, "__len__") or len(samples) == 0:
        raise ValueError(f"{name} must be a non-empty list of per-task samples (one 1-d array per task)")
    out = [_sample(x, f"{name}[{i}]") for i, x in enumerate(samples)]
    for i, x in enumerate(out):
        if x.size == 0:
            raise ValueError(f"{name}[{i}] must hold at least one run, got an empty sample")
    return out


def _iqm_last_axis(a: np.ndarray) -> np.ndarray:
    """``iqm`` along the last axis of ``a`` (every row the same length)."""
    n = a.shape[-1]
    k = n // 4
    return np.sort(a, axis=-1)[..., k:n - k].mean(axis=-1)


def iqm(x) -> float:
    """Interquartile mean of a sample: the mean of what remains after cutting floor(n/4) values off each
    end of the sorted sample (the 25% trimmed mean, ``scipy.stats.trim_mean(x, 0.25)``, as in Agarwal et
    al.): IQM = 1/(n - 2k) * sum_{i=k+1}^{n-k} x_(i), k = floor(n/4). Below four values it is the mean."""
    a = _sample(x, "x")
    if a.size == 0:
        raise ValueError("x must hold at least one value")
    return float(_iqm_last_axis(a))


def _balanced_iqm_last_axis(tasks: list[np.ndarray]) -> np.ndarray:
    """``balanced_iqm`` along the last axes of per-task (..., n_t) arrays (the same leading axes)."""
    sizes = [x.shape[-1] for x in tasks]
    values = np.concatenate(tasks, axis=-1)
    if len(set(sizes)) == 1:              # equal counts: the pooled IQM's own operations, so the same bits
        return _iqm_last_axis(values)
    return _weighted_iqm(values, sizes)


def _weighted_iqm(values: np.ndarray, sizes: list[int]) -> np.ndarray:
    """The interquartile mean of ``values (..., N)`` (the tasks' runs side by side, ``sizes`` runs each)
    in which every task weighs the same, as an exact weighted trim: in units of 1/L (L the least common
    multiple of the counts) a run of task t weighs c_t = L / n_t, the T tasks weigh m = T L, k =
    floor(m/4) is cut off each end of the sorted runs, and a run whose cumulative weight is U_i keeps
    ``clip(min(U_i, m - k) - max(U_i - c_i, k), 0)`` (a boundary run the part of its weight inside).
    This is the IQM of the m values of the runs each repeated L / n_t times, without the repeats.
    The weights are int64 while m fits, Python integers beyond (any counts)."""
    L = math.lcm(*sizes)
    m = L * len(sizes)
    k = m // 4
    dt = np.int64 if m < 2**62 else object
    counts = np.concatenate([np.full(n, L // n, dtype=dt) for n in sizes])
    order = np.argsort(values, axis=-1, kind="stable")
    v, c = np.take_along_axis(values, order, axis=-1), counts[order]
    upper = np.cumsum(c, axis=-1)
    kept = np.clip(np.minimum(upper, m - k) - np.maximum(upper - c, k), 0, None)
    return (v * kept.astype(np.float64)).sum(axis=-1) / float(m - 2 * k)


def balanced_iqm(samples) -> float:
    """IQM over tasks with every task weighing the same: a weighted interquartile mean in which a run
    of task t weighs 1/n_t, with a quarter of the total weight cut off each end of the sorted runs
    (fractional weights at the boundaries). It is ``iqm`` of the runs repeated up to the least common
    multiple L of the run counts (a run of task t counted L/n_t times, T*L values), computed without
    repeating them, so any run counts work (``_weighted_iqm``). With the same number of runs on every
    task (Agarwal et al.'s setting, a runs x tasks score matrix) it is ``iqm`` of the pooled runs, to
    the bit; without it, a pooled IQM would weigh a task by its number of runs, and two methods with
    other run counts per task would be scored on other mixtures of tasks. ``samples``: a list of
    per-task 1-d score arrays."""
    return float(_balanced_iqm_last_axis(_tasks(samples, "samples")))


def stratified_bootstrap_indices(sizes, n_resamples: int, seed: int) -> list[np.ndarray]:
    """The resamples of a stratified bootstrap: for task t with n_t runs, an (n_resamples, n_t) array of
    run indices drawn uniformly with replacement from 0..n_t-1, independently per task (each resample
    keeps every task's number of runs; runs are never moved between tasks). One Generator,
    ``numpy.random.default_rng(seed)``, draws the tasks in order, so a rerun is bit-identical."""
    if isinstance(sizes, (str, bytes)) or not hasattr(sizes, "__len__") or len(sizes) == 0:
        raise ValueError(f"sizes must be a non-empty list of run counts >= 1, got {sizes!r:.60}")
    sizes = [check_int(f"sizes[{i}]", n, 1) for i, n in enumerate(sizes)]
    n_resamples = check_int("n_resamples", n_resamples, 1)
    rng = np.random.default_rng(check_int("seed", seed, 0))
    return [rng.integers(0, n, size=(n_resamples, n)) for n in sizes]


def percentile_interval(distribution, level: float = 0.95) -> tuple[float, float]:
    """The percentile bootstrap interval: the (1 - level)/2 and (1 + level)/2 quantiles of the bootstrap
    distribution, with linear interpolation between order statistics (``numpy.quantile``'s default:
    the q-quantile of sorted d_1..d_B is d_(j) + f (d_(j+1) - d_(j)) with j + f = 1 + q (B - 1))."""
    level = _level(level)
    d = _sample(distribution, "distribution")
    if d.size == 0:
        raise ValueError("distribution must hold at least one value")
    lo, hi = np.quantile(d, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def _check_indices(indices, tasks, name: str) -> list[np.ndarray]:
    if isinstance(indices, np.ndarray) or not isinstance(indices, (list, tuple)) or len(indices) != len(tasks):
        got = len(indices) if isinstance(indices, (list, tuple)) else type(indices).__name__
        raise ValueError(f"{name} must be a list of one index array per task ({len(tasks)}), got {got}")
    out = []
    for t, (ix, x) in enumerate(zip(indices, tasks)):
        ix = np.asarray(ix)
        if ix.ndim != 2 or ix.shape[0] < 1 or ix.shape[1] != x.size or not np.issubdtype(ix.dtype, np.integer) \
                or ix.min() < 0 or ix.max() >= x.size:
            raise ValueError(f"{name}[{t}] must be a (n_resamples, {x.size}) integer array of run indices in "
                             f"[0, {x.size}), n_resamples >= 1, got {ix.dtype} of shape {ix.shape}")
        out.append(ix)
    if len({ix.shape[0] for ix in out}) != 1:
        raise ValueError(f"{name} must have the same number of resamples for every task")
    return out


def iqm_ci(samples, level: float = 0.95, n_resamples: int = 10000, seed: int = 0, indices=None) -> dict:
    """IQM of all runs of all tasks, each task weighing the same (``balanced_iqm``: the pooled IQM when
    every task has as many runs), with its stratified bootstrap percentile interval.

    ``samples`` is a list of per-task 1-d score arrays (task t has n_t runs, N = sum_t n_t). Each
    bootstrap resample b redraws, within every task, n_t of its runs with replacement
    (``stratified_bootstrap_indices(sizes, n_resamples, seed)``, or the given ``indices``: one (B, n_t)
    index array per task) and takes their ``balanced_iqm``; the interval
    is ``percentile_interval`` of those B values. Returns {"iqm", "ci": [lo, hi], "n" (N), "tasks",
    "n_resamples", "level"}.
    """
    tasks = _tasks(samples, "samples")
    level, n_resamples, seed = _level(level), check_int("n_resamples", n_resamples, 1), check_int("seed", seed, 0)
    if indices is None:
        indices = stratified_bootstrap_indices([x.size for x in tasks], n_resamples, seed)
    indices = _check_indices(indices, tasks, "indices")
    dist = _balanced_iqm_last_axis([x[ix] for x, ix in zip(tasks, indices)])
    return {"iqm": balanced_iqm(tasks), "ci": list(percentile_interval(dist, level)),
            "n": int(sum(x.size for x in tasks)), "tasks": len(tasks), "n_resamples": int(dist.size),
            "level": level}


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 over all pairs, along the last axes: x (..., n_x), y (..., n_y) -> (...)."""
    gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return gt + 0.5 * eq


def probability_of_improvement(x_samples, y_samples) -> float:
    """Probability of improvement of X over Y (Agarwal et al.): the average over the T tasks of
    P(X_t > Y_t) = 1/(n_x n_y) sum_i sum_j [S(x_ti, y_tj)], S(a, b) = 1 if a > b, 1/2 if a = b, 0
    otherwise (the Mann-Whitney U statistic of task t over n_x n_y). Each argument is a list of per-task
    1-d score arrays, in the same task order; a task's runs of X and of Y may differ in number."""
    xs, ys = _tasks(x_samples, "x_samples"), _tasks(y_samples, "y_samples")
    if len(xs) != len(ys):
        raise ValueError(f"x_samples and y_samples must cover the same tasks, got {len(xs)} and {len(ys)}")
    return float(np.mean([_improvement(x, y) for x, y in zip(xs, ys)]))


def probability_of_improvement_ci(x_samples, y_samples, level: float = 0.95, n_resamples: int = 10000,
                                  seed: int = 0, indices=None) -> dict:
    """``probability_of_improvement`` with its stratified bootstrap percentile interval: in each resample
    the runs of X and the runs of Y are redrawn with replacement within every task, independently
    (one ``stratified_bootstrap_indices`` call over the sizes of X's tasks then Y's tasks, or the given
    ``indices`` = (X's per-task index arrays, Y's)). Returns {"p", "ci": [lo, hi], "tasks",
    "n_resamples", "level"}."""
    xs, ys = _tasks(x_samples, "x_samples"), _tasks(y_samples, "y_samples")
    if len(xs) != len(ys):
        raise ValueError(f"x_samples and y_samples must cover the same tasks, got {len(xs)} and {len(ys)}")
    level, n_resamples, seed = _level(level), check_int("n_resamples", n_resamples, 1), check_int("seed", seed, 0)
    if indices is not None and (not isinstance(indices, (list, tuple)) or len(indices) != 2):
        raise ValueError("indices must be a pair (X's per-task index arrays, Y's)")
    if indices is None:
        both = stratified_bootstrap_indices([x.size for x in xs] + [y.size for y in ys], n_resamples, seed)
        indices = (both[:len(xs)], both[len(xs):])
    ix, iy = _check_indices(indices[0], xs, "indices[0]"), _check_indices(indices[1], ys, "indices[1]")
    if ix[0].shape[0] != iy[0].shape[0]:
        raise ValueError("indices must have the same number of resamples for X and Y")
    dist = np.mean([_improvement(x[a], y[b]) for x, y, a, b in zip(xs, ys, ix, iy)], axis=0)
    return {"p": probability_of_improvement(xs, ys), "ci": list(percentile_interval(dist, level)),
            "tasks": len(xs), "n_resamples": int(dist.size), "level": level}


def _profile(tasks: list[np.ndarray], taus: np.ndarray) -> np.ndarray:
    """Mean over tasks of the fraction of a task's runs above each tau; tasks as (..., n_t) arrays."""
    return np.mean([(x[..., None, :] > taus[:, None]).mean(axis=-1) for x in tasks], axis=0)


def _taus(taus) -> np.ndarray:
    t = numbers("taus", taus)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError("taus must be a non-empty 1-d array of finite thresholds")
    return t


def performance_profile(samples, taus) -> np.ndarray:
    """Performance profile (Agarwal et al.'s run-score distribution): for each threshold tau,
    F(tau) = 1/T sum_t 1/n_t #{i : x_ti > tau}, the fraction of runs scoring above tau, each task
    weighing the same (the fraction of all runs when every task has the same number of runs)."""
    return _profile(_tasks(samples, "samples"), _taus(taus))


def performance_profile_band(samples, taus, level: float = 0.95, n_resamples: int = 2000,
                             seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise stratified bootstrap percentile band of ``performance_profile``: (lower, upper) arrays,
    one value per tau (runs redrawn within every task as in ``iqm_ci``)."""
    level = _level(level)
    tasks, t = _tasks(samples, "samples"), _taus(taus)
    indices = stratified_bootstrap_indices([x.size for x in tasks], n_resamples, seed)
    dist = _profile([x[ix] for x, ix in zip(tasks, indices)], t)        # (n_resamples, len(taus))
    lo, hi = np.quantile(dist, [(1 - level) / 2, (1 + level) / 2], axis=0)
    return lo, hi
