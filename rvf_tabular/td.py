"""The classic TD learners over linear features, every seed in lock-step.

The value estimate is linear, ``v(s) = w . x(s)``; tabular learning is the special case of one-hot
features of the observation (``TabularMDP.one_hot_features``). Each learner is a step function over
arrays (the update of its algorithm box, batch on the leading axis) plus a driver that loops over the
episodes and time steps of an ``Episodes`` batch.

Shapes: ``B`` batch rows (seeds), ``F`` features. ``alpha``, ``lam`` may be scalars or ``(B,)``
arrays, so that a sweep over step sizes is one batch. Drivers return a ``LearnerOutput`` whose
``weights`` has shape ``(B, E + 1, F)``: the weights before the first episode and after each.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import DivergenceMonitor
from .returns import lambda_returns
from .sampling import Episodes

__all__ = ["LearnerOutput", "td0_step", "td_lambda_step", "true_online_td_lambda_step",
           "td0", "td_lambda", "true_online_td_lambda", "lambda_return", "lambda_return_targets",
           "check_rate"]


@dataclass
class LearnerOutput:
    """What a learner returns: the weight history, divergence marks and method-specific extras."""

    weights: np.ndarray                 # (B, E + 1, F)
    diverged_at: np.ndarray             # (B,) episode index at which a row diverged, -1 if never
    extras: dict = field(default_factory=dict)


def _dot(w, x):
    return np.einsum("bf,bf->b", w, x)


def check_rate(name: str, value, batch: int, upper: float | None = None) -> np.ndarray:
    """Validate a step size / trace parameter (scalar or ``(batch,)``); return it as ``(batch,)``."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != batch):
        raise ValueError(f"{name} must be a scalar or have shape ({batch},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0) or (upper is not None and np.any(arr > upper)):
        allowed = f"[0, {upper}]" if upper is not None else ">= 0"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return np.broadcast_to(arr, (batch,)).copy()


def _setup(episodes: Episodes, phi, w0, alpha, lam=None):
    if not isinstance(episodes, Episodes):
        raise TypeError(f"episodes must be an Episodes batch, got {type(episodes).__name__}")
    phi = np.asarray(phi, dtype=np.float64)
    if phi.ndim != 2 or phi.shape[0] != episodes.n_states + 1:
        raise ValueError(f"phi must have shape (n_states + 1, F) = ({episodes.n_states + 1}, F), got {phi.shape}")
    if np.any(phi[-1] != 0.0):
        raise ValueError("phi's last row (the terminal state) must be all zeros")
    B, E, _ = episodes.shape
    w0 = np.broadcast_to(np.asarray(w0, dtype=np.float64), (B, phi.shape[1])).copy()
    alpha = check_rate("alpha", alpha, B)
    lam = None if lam is None else check_rate("lam", lam, B, upper=1.0)
    W = np.empty((B, E + 1, phi.shape[1]))
    W[:, 0] = w0
    return phi, w0, alpha, lam, W


def td0_step(w, x, r, discount, x_next, alpha, active):
    """Semi-gradient TD(0) (Sutton & Barto, section 9.3).

    ``delta = r + discount * w.x' - w.x``;  ``w <- w + alpha * delta * x`` on active rows.
    """
    delta = r + discount * _dot(w, x_next) - _dot(w, x)
    return w + (alpha * np.where(active, delta, 0.0))[:, None] * x


def td_lambda_step(w, z, x, r, discount, x_next, alpha, decay, active, replacing=False):
    """Online semi-gradient TD(lambda) with eligibility traces (Sutton & Barto, section 12.2).

    accumulating: ``z <- gamma lambda z + x``; replacing (binary features): ``z_i <- 1`` where
    ``x_i = 1``, else ``gamma lambda z_i``. Then ``w <- w + alpha * delta * z``. ``decay`` is
    ``gamma * lambda``. Returns ``(w, z)``.
    """
    z = np.where(x != 0.0, x, decay[:, None] * z) if replacing else decay[:, None] * z + x
    delta = r + discount * _dot(w, x_next) - _dot(w, x)
    return w + (alpha * np.where(active, delta, 0.0))[:, None] * z, z


def true_online_td_lambda_step(w, z, v_old, x, r, discount, x_next, alpha, decay, active):
    """True online TD(lambda) with dutch traces (van Seijen et al. 2016; Sutton & Barto, section 12.5).

    ``v = w.x, v' = w.x', delta = r + discount v' - v``;
    ``z <- gamma lambda z + (1 - alpha gamma lambda z.x) x``;
    ``w <- w + alpha (delta + v - v_old) z - alpha (v - v_old) x``;  ``v_old <- v'``.
    Returns ``(w, z, v_old)``.
    """
    v, v_next = _dot(w, x), _dot(w, x_next)
    delta = r + discount * v_next - v
    z = decay[:, None] * z + (1.0 - alpha * decay * _dot(z, x))[:, None] * x
    a = np.where(active, alpha, 0.0)
    w = w + (a * (delta + v - v_old))[:, None] * z - (a * (v - v_old))[:, None] * x
    return w, z, v_next


def _episode_arrays(episodes: Episodes, phi, e):
    X = phi[episodes.states[:, e]]  # (B, T + 1, F)
    return X, episodes.rewards[:, e], episodes.discounts[:, e], episodes.mask[:, e]


def td0(episodes: Episodes, phi, w0=0.0, *, alpha, on_divergence="raise") -> LearnerOutput:
    """TD(0) over every episode of the batch, online (one update per transition)."""
    phi, w, alpha, _, W = _setup(episodes, phi, w0, alpha)
    monitor = DivergenceMonitor("td0", w.shape[0], on_divergence)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(episodes.shape[1]):
            X, R, D, M = _episode_arrays(episodes, phi, e)
            for t in range(int(episodes.lengths[:, e].max())):
                w = td0_step(w, X[:, t], R[:, t], D[:, t], X[:, t + 1], alpha, M[:, t])
            monitor.check(e, w)
            W[:, e + 1] = w
    return LearnerOutput(W, monitor.diverged_at)


def td_lambda(episodes: Episodes, phi, w0=0.0, *, alpha, lam, gamma, trace="accumulating",
              on_divergence="raise") -> LearnerOutput:
    """Online TD(lambda), accumulating or replacing traces; traces reset at every episode start."""
    if trace not in ("accumulating", "replacing"):
        raise ValueError(f"trace must be 'accumulating' or 'replacing', got {trace!r}")
    phi, w, alpha, lam, W = _setup(episodes, phi, w0, alpha, lam)
    decay = gamma * lam
    monitor = DivergenceMonitor("td_lambda", w.shape[0], on_divergence)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(episodes.shape[1]):
            X, R, D, M = _episode_arrays(episodes, phi, e)
            z = np.zeros_like(w)
            for t in range(int(episodes.lengths[:, e].max())):
                w, z = td_lambda_step(w, z, X[:, t], R[:, t], D[:, t], X[:, t + 1], alpha, decay,
                                      M[:, t], replacing=trace == "replacing")
            monitor.check(e, w)
            W[:, e + 1] = w
    return LearnerOutput(W, monitor.diverged_at)


def true_online_td_lambda(episodes: Episodes, phi, w0=0.0, *, alpha, lam, gamma,
                          on_divergence="raise") -> LearnerOutput:
    """True online TD(lambda); ``z = 0`` and ``v_old = 0`` at every episode start."""
    phi, w, alpha, lam, W = _setup(episodes, phi, w0, alpha, lam)
    decay = gamma * lam
    monitor = DivergenceMonitor("true_online_td_lambda", w.shape[0], on_divergence)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(episodes.shape[1]):
            X, R, D, M = _episode_arrays(episodes, phi, e)
            z, v_old = np.zeros_like(w), np.zeros(w.shape[0])
            for t in range(int(episodes.lengths[:, e].max())):
                w, z, v_old = true_online_td_lambda_step(w, z, v_old, X[:, t], R[:, t], D[:, t],
                                                         X[:, t + 1], alpha, decay, M[:, t])
            monitor.check(e, w)
            W[:, e + 1] = w
    return LearnerOutput(W, monitor.diverged_at)


def lambda_return_targets(w, X, R, D, lam):
    """``G^lambda_t`` for one episode batch with the weights ``w`` held fixed:
    ``lambda_returns(r, discount, w.x_{t+1}, lambda)`` (Sutton & Barto, eq. 12.3)."""
    v_next = np.einsum("btf,bf->bt", X[:, 1:], w)
    return lambda_returns(R, D, v_next, np.asarray(lam, dtype=np.float64).reshape(-1, 1))


def lambda_return(episodes: Episodes, phi, w0=0.0, *, alpha, lam, on_divergence="raise") -> LearnerOutput:
    """The offline lambda-return algorithm (Sutton & Barto, section 12.1, eq. 12.4).

    No change during an episode. At its end, the lambda-returns ``G^lambda_t`` are computed with the
    weights of the episode's start, and the updates ``w <- w + alpha (G^lambda_t - w.x_t) x_t`` are
    applied in order ``t = 0 .. T-1`` (the prediction ``w.x_t`` uses the weights updated so far, as in
    the book; this is what its Figure 12.3 plots).
    """
    phi, w, alpha, lam, W = _setup(episodes, phi, w0, alpha, lam)
    monitor = DivergenceMonitor("lambda_return", w.shape[0], on_divergence)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(episodes.shape[1]):
            X, R, D, M = _episode_arrays(episodes, phi, e)
            G = lambda_return_targets(w, X, R, D, lam)
            for t in range(int(episodes.lengths[:, e].max())):
                err = np.where(M[:, t], G[:, t] - _dot(w, X[:, t]), 0.0)
                w = w + (alpha * err)[:, None] * X[:, t]
            monitor.check(e, w)
            W[:, e + 1] = w
    return LearnerOutput(W, monitor.diverged_at)
