"""Searching and scoring the linear learners on CartPole: the paper's grids, RMSVE with divergence by
magnitude, best-by-grid selection and paired comparisons. Used by ``experiments.cartpole`` (fully
observed) and ``experiments.cartpole_po`` (partially observed).

* ``PAPER_GRIDS`` / ``grid(method)``: the grid each method is searched on (appendix "Policy Evaluation").
* ``GroundTruth``: Monte Carlo values of on-policy states and what the learner observes of them.
* ``score_configs(method, stream, features, configs, truth, ...)``: every config on every sample in one
  batch; RMSVE of V at checkpoints (and of V^beta for RTD); a sample whose prediction on a
  ground-truth state leaves ``[-bound, bound]`` (``rvf_tabular.core.errors.value_bound``) is diverged.
* ``best_config``: the config with the lowest mean final RMSVE among those with no diverged sample.
* ``paired_difference`` and ``verdict``: ``"RVF vs TD(0): -0.016 +- 0.003, better"``.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
from scipy.special import expit

from ..core.errors import divergence_bound
from ..learners.registry import get_learner, learner_names, run_stream
from .metrics import rmsve_vbeta

__all__ = ["PAPER_GRIDS", "grid", "GroundTruth", "Evaluation", "score_configs", "best_config",
           "paired_difference", "verdict", "Progress"]

#: the bound of the one divergence rule on the learners' weights over CartPole's features (weights of
#: 1e6 are a blow-up that overflows a few hundred transitions later); predictions are held to ``bound``
WEIGHT_BOUND = 1e6

PAPER_GRIDS = {"alpha": (1e-4, 5e-4, 1e-3, 5e-3, 1e-2, 5e-2),
               "alpha_beta": (1e-4, 1e-3, 5e-3, 1e-2),
               "lam": (0.1, 0.4, 0.7, 0.9)}


def grid(method: str, grids: dict = PAPER_GRIDS) -> list[dict]:
    """The hyper-parameter settings searched for ``method``: alpha for TD(0); alpha x lambda for the
    TD(lambda) variants; alpha x alpha_beta for RTD(0)."""
    if method == "td0":
        return [{"alpha": a} for a in grids["alpha"]]
    if method in ("td_lambda", "true_online_td_lambda"):
        return [{"alpha": a, "lam": l} for a, l in itertools.product(grids["alpha"], grids["lam"])]
    if method == "rtd":
        return [{"alpha": a, "alpha_beta": b} for a, b in itertools.product(grids["alpha"], grids["alpha_beta"])]
    if method not in learner_names("stream"):
        raise ValueError(f"method must be one of {learner_names('stream')}, got {method!r}")
    keys = [k for k in get_learner(method).defaults if k in grids]     # a learner registered by a user
    return [dict(zip(keys, v)) for v in itertools.product(*(grids[k] for k in keys))]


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

    method: str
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


def score_configs(method: str, stream, features, configs: list, truth: GroundTruth, *, gamma: float,
             checkpoints, bound: float, vbeta_checkpoints=None, bootstrap: str = "v",
             step_scale: float = 1.0) -> Evaluation:
    """Run every config of ``configs`` on every sample of ``stream`` as one batch and score it.

    Row ``c n + i`` is config ``c`` on sample ``i`` (all configs share the streams). Step sizes are
    used as ``alpha * step_scale`` (and ``alpha_beta * step_scale``). A row is diverged at the first
    checkpoint where the learner found its weights non-finite or huge, where ``|V|`` on a ground-truth
    state exceeds ``bound``, or (RTD) where V^beta's RMSVE exceeds ``bound`` or is non-finite.
    """
    t0 = time.perf_counter()
    n = stream.shape[0]
    C = len(configs)
    ck = np.asarray(checkpoints, dtype=np.int64)
    rows = np.tile(np.arange(n), C)
    per_row = {k: np.repeat(np.asarray([c[k] for c in configs], dtype=np.float64), n) for k in configs[0]}
    for k in ("alpha", "alpha_beta"):
        if k in per_row:
            per_row[k] = per_row[k] * float(step_scale)
    if method == "rtd":
        per_row.setdefault("lam", 0.0)   # CartPole's RTD is RTD(0) (the paper's appendix)
    with divergence_bound(WEIGHT_BOUND):
        out = run_stream(method, stream, features, gamma=gamma, checkpoints=ck, rows=rows,
                         bootstrap=bootstrap, on_divergence="mark", **per_row)
    X = features(truth.observed)
    with np.errstate(over="ignore", invalid="ignore"):
        pred = np.einsum("bkf,nf->bkn", out.weights, X)
        err = np.sqrt(np.mean((pred - truth.values) ** 2, axis=-1))            # (R, K)
        bad = ~(np.abs(pred) <= bound).all(axis=-1)                             # (R, K)
    div = _first_bad(bad, ck, out.diverged_at)
    res = Evaluation(method, list(configs), ck, err.reshape(C, n, -1), div.reshape(C, n))
    if method == "rtd":
        vb_ck = ck if vbeta_checkpoints is None else np.asarray(vbeta_checkpoints, dtype=np.int64)
        idx = np.searchsorted(ck, vb_ck)
        if np.any(idx >= ck.size) or np.any(ck[np.minimum(idx, ck.size - 1)] != vb_ck):
            raise ValueError(f"vbeta_checkpoints must be a subset of checkpoints, got {vbeta_checkpoints!r}")
        with np.errstate(over="ignore", invalid="ignore"):
            eb, trunc = rmsve_vbeta(out.weights[:, idx], out.omegas[:, idx], features, truth.history,
                                    truth.history_valid, truth.ages, truth.values)
            bad_b = np.zeros_like(bad)
            bad_b[:, idx] = ~(eb <= bound)
            beta = expit(np.einsum("bf,nf->bn", out.omegas[:, -1], X))
        div = _first_bad(bad | bad_b, ck, div)
        res.diverged_at = div.reshape(C, n)
        res.vbeta_checkpoints = vb_ck
        res.rmsve_vbeta = eb.reshape(C, n, -1)
        res.truncated_weight = trunc[:, -1].reshape(C, n)
        res.beta_final = beta.reshape(C, n, -1)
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


def paired_difference(x: np.ndarray, y: np.ndarray, ok: np.ndarray) -> dict:
    """Mean and standard error over samples of ``x - y`` (paired: same samples, same ground truth),
    on the samples ``ok`` where neither diverged."""
    from ..core.stats import paired_difference as paired

    x, y = np.asarray(x, dtype=np.float64)[ok], np.asarray(y, dtype=np.float64)[ok]
    if x.size < 2:
        return {"mean": None, "stderr": None, "samples": int(x.size)}
    d = paired(x, y)
    return {"mean": d["mean"], "stderr": d["se"], "samples": d["n"]}


def verdict(name_x: str, name_y: str, diff: dict, digits: int = 3) -> str:
    """``"X vs Y: mean +- se, better"``: better (worse) when the mean is below (above) 0 by more than
    2 standard errors, else ``no clear difference``."""
    m, s = diff["mean"], diff["stderr"]
    if m is None:
        return f"{name_x} vs {name_y}: not enough samples that did not diverge ({diff['samples']})"
    word = "better" if m + 2 * s < 0 else "worse" if m - 2 * s > 0 else "no clear difference"
    return f"{name_x} vs {name_y}: {m:+.{digits}f} +- {s:.{digits}f}, {word}"


class Progress:
    """``progress(done, total)`` callback logging ``label: done/total, elapsed s, ETA s`` via ``log``,
    at most every ``every`` seconds (and always at the end)."""

    def __init__(self, label: str, log, every: float = 0.0):
        self.label, self.log, self.every = label, log, float(every)
        self.t0 = time.perf_counter()
        self.last = -np.inf

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter() - self.t0
        if done < total and now - self.last < self.every:
            return
        self.last = now
        eta = now * (total - done) / done if done else float("nan")
        self.log(f"{self.label}: {done}/{total} ({100.0 * done / total:.0f}%), elapsed {now:.1f} s, "
                 f"ETA {eta:.1f} s")
