r"""The RVF's peers as step functions: Preferential TD, Emphatic TD(lambda), TD(lambda) with a
state-dependent lambda, LSTD(lambda).

Each learner is a small step function over arrays with a leading batch axis (seeds x hyper-parameter
rows, in lock-step, per-row step size) and a stream-step factory that the one stream driver
(``rvf_tabular.learners.run_stream``) runs over a ``sampling.TransitionStream``; the driver owns the
checkpoints and the divergence rule (``rvf_tabular.errors``). They are registered in
``rvf_tabular.learners`` as ``ptd``, ``etd``, ``td_lambda_sd`` and ``lstd_lambda``. A per-state
parameter (``beta``, ``lam``, ``interest``) is a scalar, an ``(n_states,)`` array or a
``(B, n_states)`` array (one row per batch row); it is read at the state ``s_t`` of each step, so
these learners need streams of state indices (tabular, or a task's noisy observations).

Recursions (``x_t`` the features at step t, ``delta_t = r_{t+1} + gamma_{t+1} w.x_{t+1} - w.x_t``,
``gamma_{t+1} = 0`` into the terminal state, traces reset at every episode start):

* PTD (Anand & Precup 2021, backward view):  ``e_t = beta_t x_t + gamma (1 - beta_t) e_{t-1}``,
  ``w <- w + alpha delta_t e_t``;
* ETD(lambda) on-policy (Sutton, Mahmood & White 2016: their follow-on, emphasis and trace equations, rho = 1):
  ``F_t = gamma F_{t-1} + i_t``, ``M_t = lambda_t i_t + (1 - lambda_t) F_t``,
  ``e_t = gamma lambda_t e_{t-1} + M_t x_t``, ``w <- w + alpha delta_t e_t``;
* TD(lambda) with a state-dependent lambda: ``e_t = gamma lambda_t e_{t-1} + x_t``
  (``td.td_lambda_step`` with a per-step decay);
* LSTD(lambda) (Boyan 2002): ``A = sum_t e_t (x_t - gamma_{t+1} x_{t+1})^T``, ``b = sum_t e_t r_{t+1}``,
  ``w = A^+ b`` after each episode.

PTD with gamma = 1 has the RVF paper's trace, Eq. (trace), exactly; the two differ in the TD error:
PTD's ``delta`` is TD(0)'s, RTD's is measured from ``V^beta(s_t)`` (``rvf_tabular.rtd``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .td import _numbers, dot, td_lambda_step

__all__ = ["ptd_step", "etd_step", "lstd_accumulate", "state_table", "ptd_stream", "etd_stream",
           "td_lambda_sd_stream", "lstd_lambda_stream", "PER_STATE_UPPER"]

#: the largest value each per-state parameter may take (None: no upper limit)
PER_STATE_UPPER = {"beta": 1.0, "lam": 1.0, "interest": None}


def _dot(w, x):
    return dot(w, x)


# ---- step functions ---------------------------------------------------------------------------------
def ptd_step(w, e, x, r, discount, x_next, alpha, beta, gamma, active):
    """Preferential TD, backward view (Anand & Precup 2021, the PTD algorithm box):

    ``e_t = beta_t x_t + gamma (1 - beta_t) e_{t-1}``;  ``delta_t = r + discount w.x' - w.x``;
    ``w <- w + alpha delta_t e_t`` on active rows. ``beta``, ``gamma``, ``alpha``: ``(B,)``.
    Returns ``(w, e)``.
    """
    e = beta[:, None] * x + (gamma * (1.0 - beta))[:, None] * e
    delta = r + discount * _dot(w, x_next) - _dot(w, x)
    return np.where(active[:, None], w + (alpha * delta)[:, None] * e, w), e


def etd_step(w, e, F, x, r, discount, x_next, alpha, lam, interest, gamma, active):
    """On-policy emphatic TD(lambda) (Sutton, Mahmood & White 2016, ETD(lambda) with rho = 1):

    ``F_t = gamma F_{t-1} + i(S_t)`` (follow-on trace), ``M_t = lambda_t i(S_t) + (1 - lambda_t) F_t``
    (emphasis), ``e_t = gamma lambda_t e_{t-1} + M_t x_t``, ``w <- w + alpha delta_t e_t``.
    ``F`` (B,) enters as ``F_{t-1}`` (0 at an episode start). Returns ``(w, e, F, M)``.
    """
    F = gamma * F + interest
    M = lam * interest + (1.0 - lam) * F
    e = (gamma * lam)[:, None] * e + M[:, None] * x
    delta = r + discount * _dot(w, x_next) - _dot(w, x)
    return np.where(active[:, None], w + (alpha * delta)[:, None] * e, w), e, F, M


def lstd_accumulate(A, b, z, x, r, discount, x_next, decay, active):
    """LSTD(lambda) statistics (Boyan 2002): ``z_t = gamma lambda_t z_{t-1} + x_t``,
    ``A <- A + z_t (x_t - discount x_{t+1})^T``, ``b <- b + z_t r_{t+1}`` on active rows.
    ``A (B, F, F)``, ``b, z (B, F)``, ``decay = gamma lambda_t (B,)``. Returns ``(A, b, z)``."""
    z = decay[:, None] * z + x
    zm = np.where(active[:, None], z, 0.0)
    A = A + np.einsum("bf,bg->bfg", zm, x - discount[:, None] * x_next)
    return A, b + zm * r[:, None], z


def state_table(name: str, value, batch: int, n_states: int, upper: float | None = 1.0) -> np.ndarray:
    """A per-state parameter as a ``(batch, n_states + 1)`` table (last column, the terminal / padding
    state, 0). ``value``: scalar, ``(n_states,)``, ``(batch, n_states)`` or ``(batch, 1)`` (one constant
    per row), finite, >= 0, <= ``upper``."""
    arr = _numbers(name, value)
    if arr.shape not in ((), (n_states,), (batch, n_states), (batch, 1)):
        raise ValueError(f"{name} must be a scalar, shape ({n_states},), ({batch}, {n_states}) or ({batch}, 1), "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (upper is not None and np.any(arr > upper)):
        allowed = f"[0, {upper:g}]" if upper is not None else ">= 0"
        raise ValueError(f"{name} must hold values in {allowed}, got {np.asarray(value).tolist()!r}")
    out = np.zeros((batch, n_states + 1))
    out[:, :n_states] = np.broadcast_to(arr, (batch, n_states))
    return out


# ---- stream-step factories (the protocol of ``rvf_tabular.learners``) --------------------------------
@dataclass
class Carry:
    """What a peer's step carries: the weights ``theta``, its traces, and ``record`` (per-step values
    the driver keeps in ``extras``, e.g. ETD's emphasis)."""

    theta: np.ndarray
    e: np.ndarray
    F: np.ndarray | None = None
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    record: dict = field(default_factory=dict)


def _rows(B):
    return np.arange(B)


def ptd_stream(hyper, B, gamma):
    """PTD (``ptd_step``); ``hyper["beta"]`` a ``(B, n_states + 1)`` table."""
    alpha, beta, g, r_ = hyper["alpha"], hyper["beta"], np.full(B, gamma), _rows(B)

    def step(c, x, r, d, xn, start, active, s):
        e = np.where(start[:, None], 0.0, c.e)
        c.theta, c.e = ptd_step(c.theta, e, x, r, d, xn, alpha, beta[r_, s], g, active)
        return c
    return (lambda th, om: Carry(th, np.zeros_like(th))), step


def etd_stream(hyper, B, gamma):
    """ETD(lambda) (``etd_step``) with per-state ``lam`` and ``interest``; records the emphasis ``M_t``."""
    alpha, lam, interest, g, r_ = hyper["alpha"], hyper["lam"], hyper["interest"], np.full(B, gamma), _rows(B)

    def step(c, x, r, d, xn, start, active, s):
        e, F = np.where(start[:, None], 0.0, c.e), np.where(start, 0.0, c.F)
        c.theta, c.e, c.F, M = etd_step(c.theta, e, F, x, r, d, xn, alpha, lam[r_, s], interest[r_, s], g, active)
        c.record = {"emphasis": M}
        return c
    return (lambda th, om: Carry(th, np.zeros_like(th), F=np.zeros(B))), step


def td_lambda_sd_stream(hyper, B, gamma):
    """TD(lambda) with the decay ``gamma lambda(S_t)`` of each step (``td.td_lambda_step``), accumulating traces."""
    alpha, decay, r_ = hyper["alpha"], gamma * hyper["lam"], _rows(B)

    def step(c, x, r, d, xn, start, active, s):
        z = np.where(start[:, None], 0.0, c.e)
        c.theta, c.e = td_lambda_step(c.theta, z, x, r, d, xn, alpha, decay[r_, s], active)
        return c
    return (lambda th, om: Carry(th, np.zeros_like(th))), step


def lstd_lambda_stream(hyper, B, gamma):
    """LSTD(lambda) (``lstd_accumulate``): after each episode ``w = A^+ b`` (minimum-norm least-squares
    solution, ``numpy.linalg.pinv``) of the statistics of all episodes so far; ``w0`` before any."""
    decay, r_ = gamma * hyper["lam"], _rows(B)

    def init(th, om):
        F = th.shape[1]
        return Carry(th, np.zeros((B, F)), A=np.zeros((B, F, F)), b=np.zeros((B, F)))

    def step(c, x, r, d, xn, start, active, s, end):
        z = np.where(start[:, None], 0.0, c.e)
        c.A, c.b, c.e = lstd_accumulate(c.A, c.b, z, x, r, d, xn, decay[r_, s], active)
        rows = np.flatnonzero(end & active)
        if rows.size:
            c.theta = c.theta.copy()
            c.theta[rows] = np.einsum("bfg,bg->bf", np.linalg.pinv(c.A[rows]), c.b[rows])
        return c
    return init, step
