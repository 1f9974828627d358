"""Summaries of runs over seeds: final error and area under the curve with intervals, diverged seeds
counted and never averaged; what a learned emphasis became on a task."""
from __future__ import annotations

import numpy as np

from ..core import stats
from ..core.rvf import sigmoid

__all__ = ["summarize", "learned_beta_summary"]


def summarize(err: np.ndarray, diverged_at: np.ndarray) -> dict:
    """Mean and standard error over the seeds that did not diverge, of the final error and of the area
    under the curve (mean error over episodes 1..E), with a 95% Student-t interval; diverged seeds are
    counted, never averaged. Statistics from ``rvf_tabular.core.stats`` (Student-t interval)."""
    ok = diverged_at < 0
    n = int(ok.sum())
    res = dict(seeds=n, diverged=int((~ok).sum()))
    for key, vals in (("final", err[ok, -1]), ("auc", err[ok, 1:].mean(axis=1))):
        s = stats.summary(vals)
        res[f"{key}_mean"], res[f"{key}_se"] = s["mean"], s["se"]
        ci = stats.confidence_interval(vals) if n > 1 else None
        res[f"{key}_ci95"] = None if ci is None else list(ci)
    res["final_median"] = float(np.median(err[ok, -1])) if n else None
    res["final_max"] = float(np.max(err[ok, -1])) if n else None
    res["curve_mean"], res["curve_se"] = stats.mean_and_se(err[ok]) if n else (None, None)
    return res


def learned_beta_summary(task, streams, out) -> dict:
    """What a learned emphasis became (an output with per-step ``extras["beta"]`` and ``omega``, RTD's):
    mean beta on visits of fully observed states (not at an episode start, where beta := 1) and of
    noisy states of ``task``, per seed averaged over the last 10% of the steps (seeds that diverged
    left out); and ``sigmoid(omega_d)`` per beta feature at the end, mean over seeds."""
    ok = out.diverged_at < 0
    beta = out.extras["beta"][ok]
    streams = streams.select(np.flatnonzero(ok))
    B, K = beta.shape
    late = np.zeros_like(streams.valid)
    for b in range(B):  # the last tenth of each seed's valid steps
        kb = int(streams.valid[b].sum())
        late[b, kb - max(1, kb // 10): kb] = True
    noisy = np.append(task.noisy, False)[streams.states]
    base = streams.valid & late & ~streams.starts
    res = {}
    for name, mask in (("fully_observed", base & ~noisy), ("noisy", base & noisy)):
        per_seed = np.array([beta[b][mask[b]].mean() if mask[b].any() else np.nan for b in range(B)])
        per_seed = per_seed[np.isfinite(per_seed)]
        s = stats.summary(per_seed)
        res[name] = dict(mean=s["mean"], se=s["se"])
    om = out.extras["omega"][ok, -1]
    res["sigmoid_omega"] = sigmoid(om).mean(axis=0)  # sigmoid(omega_d) per beta feature, mean over seeds
    return res
