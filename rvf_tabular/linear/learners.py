"""Online linear learners over a ``TransitionStream``, every sample in lock-step.

One driver, ``run_stream_learner``, loops over the stream's time axis and applies one step function
per transition to all rows at once: ``td0_step``, ``td_lambda_step`` (online TD(lambda),
accumulating traces) and ``true_online_td_lambda_step`` from ``rvf_tabular.td``, and
``rtd0_linear_step`` (RTD(0), Algorithm 1). Traces restart at every episode start, as in the
tabular drivers; a terminal next state has zero features. Features are computed chunk by chunk from
the raw states, so a stream of 40 x 5000 CartPole states never needs all its feature vectors at once.

Rows are independent: step sizes and lambda may differ per row (a hyper-parameter grid is one batch).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DivergenceError
from ..td import check_rate, td0_step, td_lambda_step, true_online_td_lambda_step
from .rtd_linear import BOOTSTRAPS, rtd0_linear_step
from .stream import TransitionStream

__all__ = ["METHODS", "StreamOutput", "run_stream_learner"]

METHODS = {
    "td0": "TD(0)",
    "td_lambda": "online TD(lambda)",
    "true_online_td_lambda": "true online TD(lambda)",
    "rtd": "RTD(0) (RVF)",
}


@dataclass
class StreamOutput:
    """Weights after ``checkpoints[k]`` transitions: ``weights (B, K, F)`` (theta), ``omegas`` (RTD's
    emphasis weights, else None); ``diverged_at (B,)`` the transition count at which a row was found
    non-finite (-1 if never; only with ``on_divergence="mark"``, such a row is frozen at its last
    finite checkpoint and must be left out of averages)."""

    method: str
    checkpoints: np.ndarray
    weights: np.ndarray
    omegas: np.ndarray | None
    diverged_at: np.ndarray


def _checkpoints(checkpoints, T):
    c = np.asarray(checkpoints)
    if c.ndim != 1 or c.size == 0 or not np.issubdtype(c.dtype, np.integer) or c.min() < 0 or c.max() > T \
            or np.any(np.diff(c) <= 0):
        raise ValueError(f"checkpoints must be increasing integers in [0, {T}], got {checkpoints!r}")
    return c.astype(np.int64)


def run_stream_learner(method: str, stream: TransitionStream, features, *, gamma: float, alpha,
                       lam=None, alpha_beta=None, checkpoints, w0=0.0, omega0=0.0, bootstrap="v",
                       rows=None, max_weight: float = 1e6, on_divergence: str = "raise") -> StreamOutput:
    """Run ``method`` over the rows of a batch of streams; return the weights at ``checkpoints``.

    Args:
        method: one of ``METHODS``.
        features: callable ``(..., d) -> (..., F)`` with ``n_features``.
        gamma: discount in [0, 1].
        alpha: step size of theta (scalar or per row); ``lam`` (TD(lambda) variants) in [0, 1];
            ``alpha_beta`` (RTD): step size of omega.
        checkpoints: increasing transition counts in ``[0, T]`` at which to record the weights.
        w0, omega0: initial theta and omega (scalar or ``(F,)``); omega0 = 0 gives beta = 0.5.
        bootstrap: RTD's target, ``"v"`` (default) or ``"vbeta"`` (``rtd0_linear_step``).
        rows: optional ``(R,)`` stream sample of each learner row (default: one row per sample), so
            a grid of hyper-parameters runs on shared streams without copying them.
        max_weight: a row diverges when its weights are non-finite or exceed this in absolute value
            (the true values here are at most ``1 / (1 - gamma)``; weights of 1e6 mean a blow-up
            that would overflow a few hundred transitions later). Checked at every checkpoint.
        on_divergence: ``"raise"`` a ``DivergenceError`` naming method, sample and episode, or
            ``"mark"`` the row (``diverged_at``) and freeze it at its last good checkpoint.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    if not isinstance(stream, TransitionStream):
        raise TypeError(f"stream must be a TransitionStream, got {type(stream).__name__}")
    if on_divergence not in ("raise", "mark"):
        raise ValueError(f"on_divergence must be 'raise' or 'mark', got {on_divergence!r}")
    if bootstrap not in BOOTSTRAPS:
        raise ValueError(f"bootstrap must be one of {list(BOOTSTRAPS)}, got {bootstrap!r}")
    gamma = float(gamma)
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
    n_samples, T = stream.shape
    rows = np.arange(n_samples) if rows is None else np.asarray(rows, dtype=np.int64)
    if rows.ndim != 1 or rows.size == 0 or rows.min() < 0 or rows.max() >= n_samples:
        raise ValueError(f"rows must be a non-empty 1-d array of sample indices in [0, {n_samples}), got {rows!r}")
    B = rows.size
    F = int(features.n_features)
    chunk = int(max(1, min(250, 2**22 // max(1, B * F))))  # feature chunks of at most ~32 MB
    ck = _checkpoints(checkpoints, T)
    alpha = check_rate("alpha", alpha, B)
    needs_lam = method in ("td_lambda", "true_online_td_lambda")
    if needs_lam:
        if lam is None:
            raise ValueError(f"lam is required for {method}")
        decay = gamma * check_rate("lam", lam, B, upper=1.0)
    if method == "rtd":
        if alpha_beta is None:
            raise ValueError("alpha_beta is required for rtd")
        alpha_b = check_rate("alpha_beta", alpha_beta, B)
    theta = np.broadcast_to(np.asarray(w0, dtype=np.float64), (B, F)).copy()
    omega = np.broadcast_to(np.asarray(omega0, dtype=np.float64), (B, F)).copy() if method == "rtd" else None
    z, z2 = np.zeros((B, F)), np.zeros((B, F))
    v_old, vbeta = np.zeros(B), np.zeros(B)
    W = np.empty((B, ck.size, F))
    Om = np.empty((B, ck.size, F)) if method == "rtd" else None
    alive = np.ones(B, dtype=bool)
    diverged_at = np.full(B, -1, dtype=np.int64)
    k = 0

    def record(t_done):
        nonlocal k
        while k < ck.size and ck[k] == t_done:
            bad = ~(np.abs(theta) <= max_weight).all(axis=1)   # also catches NaN
            if omega is not None:
                bad |= ~np.isfinite(omega).all(axis=1)
            bad &= alive
            if bad.any():
                b = int(np.flatnonzero(bad)[0])
                if on_divergence == "raise":
                    episode = int(stream.episode_index()[rows[b], max(t_done - 1, 0)])
                    raise DivergenceError(METHODS[method], int(rows[b]), episode,
                                          f"weights non-finite or above {max_weight:g} after {t_done} "
                                          "transitions; try a smaller learning rate")
                diverged_at[bad] = t_done
                alive[bad] = False
                last = W[:, k - 1] if k > 0 else np.broadcast_to(np.asarray(w0, dtype=np.float64), (B, F))
                theta[bad] = last[bad]
                if omega is not None:
                    last_o = Om[:, k - 1] if k > 0 else np.broadcast_to(np.asarray(omega0, dtype=np.float64), (B, F))
                    omega[bad] = last_o[bad]
            W[:, k] = theta
            if Om is not None:
                Om[:, k] = omega
            k += 1

    record(0)
    with np.errstate(over="ignore", invalid="ignore"):
        for t0 in range(0, T, chunk):
            t1 = min(T, t0 + chunk)
            X = features(stream.states[:, t0:t1])
            Xn = np.where(stream.terminated[:, t0:t1, None], 0.0, features(stream.next_states[:, t0:t1]))
            if B != n_samples or np.any(rows != np.arange(n_samples)):
                X, Xn = X[rows], Xn[rows]
            R = stream.rewards[rows, t0:t1]
            D = gamma * ~stream.terminated[rows, t0:t1]
            S = stream.starts[rows, t0:t1]
            A = stream.valid[rows, t0:t1] & alive[:, None]
            for j in range(t1 - t0):
                x, xn, r, d, s, a = X[:, j], Xn[:, j], R[:, j], D[:, j], S[:, j], A[:, j]
                if method == "td0":
                    theta = td0_step(theta, x, r, d, xn, alpha, a)
                elif method == "td_lambda":
                    z = np.where(s[:, None], 0.0, z)
                    theta, z = td_lambda_step(theta, z, x, r, d, xn, alpha, decay, a)
                elif method == "true_online_td_lambda":
                    z = np.where(s[:, None], 0.0, z)
                    v_old = np.where(s, 0.0, v_old)
                    theta, z, v_old = true_online_td_lambda_step(theta, z, v_old, x, r, d, xn, alpha, decay, a)
                else:
                    theta, omega, z, z2, vbeta, _ = rtd0_linear_step(
                        theta, omega, z, z2, vbeta, x, r, d, xn, alpha, alpha_b, s, a, bootstrap)
                record(t0 + j + 1)
                if not alive.all():
                    A[~alive] = False
    return StreamOutput(method, ck, W, Om, diverged_at)
