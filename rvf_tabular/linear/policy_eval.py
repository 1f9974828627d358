"""Searching and scoring the linear learners on CartPole: RMSVE with divergence by magnitude,
best-by-grid selection and paired comparisons. Used by ``experiments.cartpole`` (fully observed) and
``experiments.cartpole_po`` (partially observed). The grid each method is searched on is its
``cartpole`` protocol's in the learner registry (the paper's appendix "Policy Evaluation"), or its own.

* ``GroundTruth``: Monte Carlo values of on-policy states and what the learner observes of them.
* ``score_configs(spec, stream, features, configs, truth, ...)``: every config on every sample in one
  batch; RMSVE of V at checkpoints, and for a learner that predicts along paths (``path_values``:
  RTD's V^beta) along the trajectories that lead to the ground-truth states; a sample whose
  prediction on a ground-truth state leaves ``[-bound, bound]`` (``core.errors.value_bound``) is diverged.
* ``best_config``: the config with the lowest mean final RMSVE among those with no diverged sample.
* ``paired_comparison`` and ``verdict``: ``"RTD vs TD(0): -0.016 +- 0.003, better"``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.special import expit

from ..core import stats
from ..core.errors import divergence_bound
from ..learners import method, run
from .metrics import rmsve_along_paths

__all__ = ["PROTOCOL", "GroundTruth", "Evaluation", "score_configs", "best_config", "paired_comparison", "verdict"]

PROTOCOL = "cartpole"

#: the bound of the one divergence rule on the learners' weights over CartPole's features (weights of
#: 1e6 are a blow-up that overflows a few hundred transitions later); predictions are held to ``bound``
WEIGHT_BOUND = 1e6

@dataclass(frozen=True)
class GroundTruth:
    """``values (N,)`` Monte Carlo values of the true on-policy states; ``observed (N, 4)`` what the
    learner sees at them; ``history (N, L, 4)`` the observed trajectory windows ending there (for
    V^beta), with ``history_valid (N, L)`` and ``ages (N,)`` as in ``OnPolicyStates``."""

    values: np.ndarray
    observed: np.ndarray
    history: np.ndarray
    history_valid: np.ndarray
    ages: np.ndarray


@dataclass
class Evaluation:
    """Scores of ``configs`` (C settings) on ``n`` samples.

    ``rmsve (C, n, K)`` of V after ``checkpoints[k]`` transitions; ``diverged_at (C, n)`` the
    transition count at which a sample was found diverged (-1 if never; such a sample's numbers
    are not to be averaged); for RTD ``vbeta_checkpoints``, ``rmsve_vbeta (C, n, Kb)``,
    ``truncated_weight (C, n)`` (weight V^beta puts on a cut window, final) and ``beta_final
    (C, n, N)`` (beta on the ground-truth states at the end); None for the other methods.
    """

    method: str     # the method spec
    configs: list
    checkpoints: np.ndarray
    rmsve: np.ndarray
    diverged_at: np.ndarray
    vbeta_checkpoints: np.ndarray | None = None
    rmsve_vbeta: np.ndarray | None = None
    truncated_weight: np.ndarray | None = None
    beta_final: np.ndarray | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> np.ndarray:
        """``(C, n)`` True for samples that did not diverge."""
        return self.diverged_at < 0


def score_configs(spec: str, stream, features, configs: list, truth: GroundTruth, *, gamma: float,
                  checkpoints, bound: float, vbeta_checkpoints=None, bootstrap: str = "v",
                  step_scale: float = 1.0) -> Evaluation:
    """Run every config of ``configs`` on every sample of ``stream`` as one batch and score it.

    Row ``c n + i`` is config ``c`` on sample ``i`` (all configs share the streams); the settings the
    method's ``cartpole`` protocol fixes apply to every row (RTD: ``lam = 0``, RTD(0), as in the
    paper's appendix), and ``bootstrap`` to a learner that has that setting, unless the spec fixes them
    (``rtd:bootstrap=vbeta``: its value). Step sizes are used as
    ``alpha * step_scale`` (and ``alpha_beta * step_scale``). A row is diverged at the first
    checkpoint where the learner found its weights non-finite or huge, where ``|V|`` on a ground-truth
    state exceeds ``bound``, or (a path learner) where its RMSVE along paths exceeds ``bound`` or is
    non-finite.
    """
    t0 = time.perf_counter()
    m = method(spec)
    n = stream.shape[0]
    C = len(configs)
    ck = np.asarray(checkpoints, dtype=np.int64)
    rows = np.tile(np.arange(n), C)
    per_row = {k: np.repeat(np.asarray([c[k] for c in configs], dtype=np.float64), n) for k in configs[0]}
    for k in ("alpha", "alpha_beta"):
        if k in per_row:
            per_row[k] = per_row[k] * float(step_scale)
    fixed = dict(m.protocol(PROTOCOL).fixed)
    if "bootstrap" in m.learner.defaults:
        fixed["bootstrap"] = bootstrap
    fixed = {k: v for k, v in fixed.items() if k not in m.fixed}   # a spec's own settings win
    with divergence_bound(WEIGHT_BOUND):
        out = run(spec, stream, features, gamma=gamma, checkpoints=ck, rows=rows, on_divergence="mark",
                  **{**fixed, **per_row})
    X = features(truth.observed)
    with np.errstate(over="ignore", invalid="ignore"):
        pred = np.einsum("bkf,nf->bkn", out.weights, X)
        err = np.sqrt(np.mean((pred - truth.values) ** 2, axis=-1))            # (R, K)
        bad = ~(np.abs(pred) <= bound).all(axis=-1)                             # (R, K)
    div = _first_bad(bad, ck, out.diverged_at)
    res = Evaluation(spec, list(configs), ck, err.reshape(C, n, -1), div.reshape(C, n))
    if m.learner.path_values is not None:
        vb_ck = ck if vbeta_checkpoints is None else np.asarray(vbeta_checkpoints, dtype=np.int64)
        idx = np.searchsorted(ck, vb_ck)
        if np.any(idx >= ck.size) or np.any(ck[np.minimum(idx, ck.size - 1)] != vb_ck):
            raise ValueError(f"vbeta_checkpoints must be a subset of checkpoints, got {vbeta_checkpoints!r}")
        with np.errstate(over="ignore", invalid="ignore"):
            eb, trunc = rmsve_along_paths(m.learner.path_values, out.pick(idx), features, truth.history,
                                          truth.history_valid, truth.ages, truth.values)
            bad_b = np.zeros_like(bad)
            bad_b[:, idx] = ~(eb <= bound)
            beta = expit(np.einsum("bf,nf->bn", out.omegas[:, -1], X)) if out.omegas is not None else None
        div = _first_bad(bad | bad_b, ck, div)
        res.diverged_at = div.reshape(C, n)
        res.vbeta_checkpoints = vb_ck
        res.rmsve_vbeta = eb.reshape(C, n, -1)
        res.truncated_weight = trunc[:, -1].reshape(C, n)
        res.beta_final = None if beta is None else beta.reshape(C, n, -1)
    res.seconds = time.perf_counter() - t0
    return res


def _first_bad(bad, ck, diverged_at):
    """Transition count of each row's first bad checkpoint, or the learner's own mark if earlier."""
    first = np.where(bad.any(axis=1), ck[np.argmax(bad, axis=1)], -1)
    old = np.asarray(diverged_at, dtype=np.int64)
    return np.where((old >= 0) & ((first < 0) | (old <= first)), old, first)


def best_config(ev: Evaluation, score: str = "rmsve"):
    """Index of the config with the lowest mean final ``score`` (``"rmsve"`` or ``"rmsve_vbeta"``)
    among the configs with no diverged sample, and the per-config means (None where any diverged).
    Returns ``(None, means)`` when every config diverged somewhere."""
    final = getattr(ev, score)[:, :, -1]
    means = [float(f.mean()) if ok.all() else None for f, ok in zip(final, ev.ok)]
    cand = [i for i, m in enumerate(means) if m is not None]
    return (min(cand, key=lambda i: means[i]) if cand else None), means


def paired_comparison(x: np.ndarray, y: np.ndarray, ok: np.ndarray) -> dict:
    """Mean and standard error over samples of ``x - y`` (paired: same samples, same ground truth),
    on the samples ``ok`` where neither diverged (``stats.paired_difference``); ``stderr``, ``samples``."""
    x, y = np.asarray(x, dtype=np.float64)[ok], np.asarray(y, dtype=np.float64)[ok]
    if x.size < 2:
        return {"mean": None, "stderr": None, "samples": int(x.size)}
    d = stats.paired_difference(x, y)
    return {"mean": d["mean"], "stderr": d["se"], "samples": d["n"]}


def verdict(name_x: str, name_y: str, diff: dict, digits: int = 3) -> str:
    """``"X vs Y: mean +- se, better"``: better (worse) when the mean is below (above) 0 by more than
    2 standard errors, else ``no clear difference``."""
    m, s = diff["mean"], diff["stderr"]
    if m is None:
        return f"{name_x} vs {name_y}: not enough samples that did not diverge ({diff['samples']})"
    word = "better" if m + 2 * s < 0 else "worse" if m - 2 * s > 0 else "no clear difference"
    return f"{name_x} vs {name_y}: {m:+.{digits}f} +- {s:.{digits}f}, {word}"
