"""Returns as small pure functions. One axis convention: time is the LAST axis; any leading axes are
batch axes (streams, seeds, envs); a caller holding time-first arrays passes their transposes.

Two vocabularies, each for its kind of data:

* rlax's, for ``lambda_returns`` and ``discounted_returns``: for a trajectory
  ``s_0 -r_1-> s_1 -r_2-> ... ``, index ``t`` of ``r_t``, ``discount_t`` and ``v_t`` refers to the
  transition out of ``s_t``: ``r_t`` is the reward it yields, ``discount_t`` its discount (``gamma``,
  or 0 where ``s_{t+1}`` is terminal) and ``v_t`` the value estimate of ``s_{t+1}`` used to bootstrap;
  they bootstrap on the last ``v_t`` (``v_t[..., -1]``) at the end of the window.
* streams of environment steps with time limits, for ``gae`` and ``n_step_returns`` (the deep
  trainers'): ``rewards``, ``values`` (V(s_t)), ``next_values`` (V(s'_t), s'_t the true next
  observation, the final one where an episode ended), boolean ``terminated`` / ``truncated`` and a
  scalar ``gamma``; ``truncation`` (``TRUNCATIONS``) says what a time-limit cut does.
"""
from __future__ import annotations

import numpy as np

__all__ = ["lambda_returns", "n_step_returns", "discounted_returns", "gae", "TRUNCATIONS", "real_array"]


def real_array(name: str, x) -> np.ndarray:
    """``x`` as a float64 array; a one-line TypeError naming ``name`` for complex or non-numeric entries
    (a complex value would otherwise lose its imaginary part)."""
    arr = np.asarray(x)
    if arr.dtype.kind == "O":
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must hold real numbers, got entries that are not") from None
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def _check(r_t, discount_t, v_t):
    """Broadcast the three inputs; all must be real (TypeError otherwise), ``r_t`` must have a
    non-empty time axis, ``r_t`` and ``discount_t`` must be finite and ``discount_t`` in [0, 1].
    ``v_t`` may be non-finite on purpose: a batched learner calls this with every row, and a diverged
    row's values (reported by its divergence monitor, not here) must not stop the other rows; its
    returns come out non-finite."""
    r_t, discount_t, v_t = (real_array(n, x) for n, x in (("r_t", r_t), ("discount_t", discount_t), ("v_t", v_t)))
    if r_t.ndim == 0 or r_t.shape[-1] == 0:
        raise ValueError(f"r_t must have a non-empty time axis (last axis), got shape {r_t.shape}")
    try:
        r_t, discount_t, v_t = np.broadcast_arrays(r_t, discount_t, v_t)
    except ValueError:
        raise ValueError(f"r_t {r_t.shape}, discount_t {discount_t.shape} and v_t {v_t.shape} must "
                         "broadcast to one shape") from None
    if not np.all(np.isfinite(r_t)):
        raise ValueError("r_t must be finite, got NaN or inf rewards")
    if not np.all(np.isfinite(discount_t)) or discount_t.min() < 0.0 or discount_t.max() > 1.0:
        raise ValueError(f"discount_t must be in [0, 1], got range [{discount_t.min()}, {discount_t.max()}]")
    return r_t, discount_t, v_t


def _check_lambda(lambda_, shape):
    lam = real_array("lambda_", lambda_)
    if np.any(lam < 0.0) or np.any(lam > 1.0) or not np.all(np.isfinite(lam)):
        raise ValueError(f"lambda_ must be in [0, 1], got {lambda_!r}")
    return np.broadcast_to(lam, shape)


def lambda_returns(r_t, discount_t, v_t, lambda_=1.0):
    """lambda-returns, computed backwards in time.

    ``G_t = r_t + discount_t * ((1 - lambda_t) * v_t + lambda_t * G_{t+1})``, with ``G_T = v_{T-1}``
    at the end of the window, so the last return is the one-step return ``r + discount * v``.
    ``lambda_ = 0`` gives one-step TD targets; ``lambda_ = 1`` the discounted return bootstrapped on
    the last ``v_t``. ``lambda_`` may be a scalar or per-step (same shape as ``r_t``). Complex or
    non-numeric inputs, and non-finite ``r_t``, ``discount_t`` or ``lambda_``, are a one-line error;
    a non-finite ``v_t`` (a diverged learner's row) is allowed and gives non-finite returns.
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


TRUNCATIONS = ("bootstrap", "terminate", "cut")


def _check_streams(rewards, values, next_values, terminated, truncated, gamma: float, truncation: str):
    """The inputs of ``gae`` and ``n_step_returns`` as arrays (float64 values, boolean flags), each
    checked: a one-line ValueError naming the argument otherwise. ``truncated`` None is all False."""
    r = np.asarray(rewards, dtype=np.float64)
    if r.ndim == 0 or r.shape[-1] == 0:
        raise ValueError(f"rewards must have a non-empty time axis (last axis), got shape {r.shape}")
    v = np.asarray(values, dtype=np.float64)
    vn = np.asarray(next_values, dtype=np.float64)
    term = np.asarray(terminated)
    trunc = np.zeros(r.shape, dtype=bool) if truncated is None else np.asarray(truncated)
    for name, arr in (("values", v), ("next_values", vn), ("terminated", term), ("truncated", trunc)):
        if arr.shape != r.shape:
            raise ValueError(f"{name} must have the shape of rewards {r.shape}, got {arr.shape}")
    for name, arr in (("terminated", term), ("truncated", trunc)):
        if arr.dtype != bool:
            raise ValueError(f"{name} must be a boolean array, got dtype {arr.dtype}")
    if truncation not in TRUNCATIONS:
        raise ValueError(f"truncation must be one of {list(TRUNCATIONS)}, got {truncation!r}")
    if isinstance(gamma, bool) or not np.isscalar(gamma) or not np.isfinite(gamma) or not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be a number in [0, 1], got {gamma!r}")
    if not np.all(np.isfinite(r)):
        raise ValueError("rewards must be finite, got NaN or inf")
    return r, v, vn, term, trunc


def gae(rewards, values, next_values, terminated, truncated, gamma: float, lam: float,
        truncation: str = "bootstrap") -> np.ndarray:
    """Generalised advantage estimation (Schulman et al. 2016) along streams of steps (time last).

    ``delta_t = r_t + gamma (1 - stop_t) V(s'_t) - V(s_t)``, ``A_t = delta_t + gamma lam (1 - done_t) A_{t+1}``,
    with ``done_t = terminated_t or truncated_t``, ``s'_t`` the true next observation of step ``t``
    (the final observation when the step ended an episode) and ``A_T = 0`` after the last step (its
    bootstrap ``V(s'_T)`` is inside ``delta``). What a truncated step does, ``truncation``:

    * ``"bootstrap"`` (default): ``stop = terminated``: bootstrap from ``V(s'_t)`` and cut the trace;
    * ``"terminate"``: ``stop = done``: truncation treated as termination (CleanRL);
    * ``"cut"``: the "proper time limits" of pytorch-a2c-ppo-acktr: the recursion restarts at a
      truncated (not terminated) step, which gets ``A_t = 0`` (its return is its own value ``V(s_t)``).

    ``rewards``, ``values`` (``V(s_t)``), ``next_values`` (``V(s'_t)``), ``terminated``, ``truncated``
    (None: all False): ``(..., T)``. Returns ``A (..., T)`` in float64; the returns are ``A + values``.
    The first two modes give the same floats as the deep PPO's original per-stream loop.
    """
    r, v, vn, term, trunc = _check_streams(rewards, values, next_values, terminated, truncated, gamma, truncation)
    if isinstance(lam, bool) or not np.isscalar(lam) or not np.isfinite(lam) or not 0.0 <= lam <= 1.0:
        raise ValueError(f"lam must be a number in [0, 1], got {lam!r}")
    done = term | trunc
    stop = done if truncation == "terminate" else term
    delta = r + gamma * np.where(stop, 0.0, vn) - v
    carry = (gamma * lam) * (~done)
    restart = trunc & ~term if truncation == "cut" else None
    if r.ndim == 1:  # one stream: a loop over Python floats is about 10x faster than over array items
        d, c = delta.tolist(), carry.tolist()
        z = restart.tolist() if restart is not None else None
        out = [0.0] * len(d)
        a = 0.0
        for t in range(len(d) - 1, -1, -1):
            a = 0.0 if (z is not None and z[t]) else d[t] + c[t] * a
            out[t] = a
        return np.asarray(out, dtype=np.float64)
    adv = np.empty_like(delta)
    a = np.zeros(r.shape[:-1])
    for t in range(r.shape[-1] - 1, -1, -1):
        a = delta[..., t] + carry[..., t] * a
        if restart is not None:
            a = np.where(restart[..., t], 0.0, a)
        adv[..., t] = a
    return adv


def n_step_returns(rewards, values, next_values, terminated, truncated, gamma: float, n=None,
                   truncation: str = "bootstrap") -> np.ndarray:
    """n-step returns along streams of steps (time last), with episode ends and time limits as in ``gae``.

    ``G_t = r_t + gamma r_{t+1} + ... + gamma^{m-1} r_{t+m-1} + gamma^m V(s'_{t+m-1})``: ``m`` steps
    (at most ``n``, at most to the end of the streams; ``n=None``: always to the end, the return of a
    rollout bootstrapped after its last step, as A2C's) computed backwards,
    ``G_t = r_t + gamma G_{t+1}`` with ``V(s'_t)`` (``next_values``) at the window's last step. An
    episode ends the window: at a terminated step ``G_t = r_t``; at a truncated (not terminated) one,
    per ``truncation``, ``"bootstrap"`` (default) ``G_t = r_t + gamma V(s'_t)``, ``"terminate"``
    ``G_t = r_t``, ``"cut"`` ``G_t = V(s_t)`` (``values``; pytorch-a2c-ppo-acktr's proper time limits).

    Inputs as ``gae``'s, ``(..., T)``; returns ``G (..., T)`` in float64. Algebraically ``n=None`` is
    ``gae`` with lambda = 1 plus ``values``, but not in floating point (the GAE form adds and
    subtracts V(s_t) at every step), and A2C's recorded runs are this recursion's floats.
    """
    r, v, vn, term, trunc = _check_streams(rewards, values, next_values, terminated, truncated, gamma, truncation)
    T = r.shape[-1]
    if n is not None and (isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1):
        raise ValueError(f"n must be a positive integer or None, got {n!r}")
    trunc = trunc & ~term
    if truncation == "bootstrap":
        ended = r + gamma * vn                      # what a truncated step returns
    else:
        ended = v if truncation == "cut" else r

    def back(t, g):
        """One step of the recursion: G_t from G_{t+1} (``g``)."""
        g = r[..., t] + gamma * g
        g = np.where(term[..., t], r[..., t], g)
        return np.where(trunc[..., t], ended[..., t], g)

    out = np.empty_like(r)
    if n is None or n >= T:                         # every window reaches the end: one recursion
        g = vn[..., T - 1]
        for t in range(T - 1, -1, -1):
            out[..., t] = g = back(t, g)
        return out
    for t in range(T):
        m = min(n, T - t)
        g = vn[..., t + m - 1]
        for k in range(m - 1, -1, -1):
            g = back(t + k, g)
        out[..., t] = g
    return out
