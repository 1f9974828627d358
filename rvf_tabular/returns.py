"""Returns as small pure functions, with rlax semantics.

Time is the last axis; any leading axes are batch axes. For a trajectory
``s_0 -r_1-> s_1 -r_2-> ... ``, index ``t`` of ``r_t``, ``discount_t`` and ``v_t`` refers to the
transition out of ``s_t``: ``r_t`` is the reward it yields, ``discount_t`` its discount (``gamma``, or
0 where ``s_{t+1}`` is terminal) and ``v_t`` the value estimate of ``s_{t+1}`` used to bootstrap.
All returns bootstrap on the last ``v_t`` (``v_t[..., -1]``) at the end of the window.
"""
from __future__ import annotations

import numpy as np

__all__ = ["lambda_returns", "n_step_returns", "discounted_returns", "gae"]


def _check(r_t, discount_t, v_t):
    r_t, discount_t, v_t = (np.asarray(x, dtype=np.float64) for x in (r_t, discount_t, v_t))
    r_t, discount_t, v_t = np.broadcast_arrays(r_t, discount_t, v_t)
    if r_t.ndim == 0:
        raise ValueError("r_t must have a time axis (at least 1-d)")
    return r_t, discount_t, v_t


def _check_lambda(lambda_, shape):
    lam = np.asarray(lambda_, dtype=np.float64)
    if np.any(lam < 0.0) or np.any(lam > 1.0) or not np.all(np.isfinite(lam)):
        raise ValueError(f"lambda_ must be in [0, 1], got {lambda_!r}")
    return np.broadcast_to(lam, shape)


def lambda_returns(r_t, discount_t, v_t, lambda_=1.0):
    """lambda-returns, computed backwards in time.

    ``G_t = r_t + discount_t * ((1 - lambda_t) * v_t + lambda_t * G_{t+1})``, with ``G_T = v_{T-1}``
    at the end of the window, so the last return is the one-step return ``r + discount * v``.
    ``lambda_ = 0`` gives one-step TD targets; ``lambda_ = 1`` the discounted return bootstrapped on
    the last ``v_t``. ``lambda_`` may be a scalar or per-step (same shape as ``r_t``).
    """
    r_t, discount_t, v_t = _check(r_t, discount_t, v_t)
    lam = _check_lambda(lambda_, r_t.shape)
    out = np.empty_like(r_t)
    g = v_t[..., -1]
    for t in range(r_t.shape[-1] - 1, -1, -1):
        g = r_t[..., t] + discount_t[..., t] * ((1.0 - lam[..., t]) * v_t[..., t] + lam[..., t] * g)
        out[..., t] = g
    return out


def discounted_returns(r_t, discount_t, v_t=0.0):
    """Discounted returns ``G_t = r_t + discount_t * G_{t+1}``, bootstrapping on ``v_t[..., -1]``."""
    r_t, discount_t, v_t = _check(r_t, discount_t, v_t)
    return lambda_returns(r_t, discount_t, v_t, 1.0)


def n_step_returns(r_t, discount_t, v_t, n: int):
    """n-step returns ``G_t = sum_{k<m} (prod_{j<k} d_{t+j}) r_{t+k} + (prod_{j<m} d_{t+j}) v_{t+m-1}``

    with ``m = min(n, T - t)``: near the end of the window the return is truncated and bootstraps on
    the last value.
    """
    r_t, discount_t, v_t = _check(r_t, discount_t, v_t)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    T = r_t.shape[-1]
    out = np.empty_like(r_t)
    for t in range(T):
        m = min(n, T - t)
        g = v_t[..., t + m - 1]
        for k in range(m - 1, -1, -1):
            g = r_t[..., t + k] + discount_t[..., t + k] * g
        out[..., t] = g
    return out


def gae(r_t, discount_t, values, lambda_):
    """Generalised advantage estimates (Schulman et al., 2016).

    ``values`` has one more entry than ``r_t`` on the time axis: ``values[..., t] = V(s_t)`` and the
    last entry bootstraps. ``delta_t = r_t + discount_t V(s_{t+1}) - V(s_t)`` and
    ``A_t = delta_t + discount_t * lambda_ * A_{t+1}`` with ``A_T = 0``.
    """
    r_t = np.asarray(r_t, dtype=np.float64)
    discount_t = np.broadcast_to(np.asarray(discount_t, dtype=np.float64), r_t.shape)
    values = np.asarray(values, dtype=np.float64)
    if values.shape[:-1] != r_t.shape[:-1] or values.shape[-1] != r_t.shape[-1] + 1:
        raise ValueError(f"values must have shape {r_t.shape[:-1] + (r_t.shape[-1] + 1,)}, got {values.shape}")
    lam = _check_lambda(lambda_, r_t.shape)
    delta = r_t + discount_t * values[..., 1:] - values[..., :-1]
    out = np.empty_like(r_t)
    a = np.zeros(r_t.shape[:-1])
    for t in range(r_t.shape[-1] - 1, -1, -1):
        a = delta[..., t] + discount_t[..., t] * lam[..., t] * a
        out[..., t] = a
    return out
