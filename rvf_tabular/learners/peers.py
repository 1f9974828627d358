r"""The RVF's peers as step functions: Preferential TD, Emphatic TD(lambda), TD(lambda) with a
state-dependent lambda, LSTD(lambda).

Each learner is a small step function over arrays with a leading batch axis (seeds x hyper-parameter
rows, in lock-step, per-row step size) and a stream-step factory that the one stream driver
(``rvf_tabular.learners.run_stream``) runs over a ``sampling.TransitionStream``; the driver owns the
checkpoints and the divergence rule (``rvf_tabular.core.errors``). They are registered in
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

The first three are one update, ``td.trace_td_step`` (``e_t = decay_t e_{t-1} + m_t x_t``), with a
*trace rule* each for the decay and the emphasis ``m_t``; so rows of different trace learners can
run in one lock-step batch (``stacked_trace``), every row computing what its learner computes alone.

PTD with gamma = 1 has the RVF paper's trace, Eq. (trace), exactly; the two differ in the TD error:
PTD's ``delta`` is TD(0)'s, RTD's is measured from ``V^beta(s_t)`` (``rvf_tabular.learners.rtd``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .td import _numbers, trace_td_step

__all__ = ["ptd_coefficients", "ptd_step", "etd_emphasis", "etd_step", "lstd_accumulate", "state_table",
           "TraceRule", "ptd_trace", "etd_trace", "td_lambda_sd_trace", "trace_stream", "stacked_trace", "lstd_lambda_stream",
           "PER_STATE_UPPER"]

#: the largest value each per-state parameter may take (None: no upper limit)
PER_STATE_UPPER = {"beta": 1.0, "lam": 1.0, "interest": None}


# ---- step functions ---------------------------------------------------------------------------------
def ptd_coefficients(beta, gamma):
    """PTD's trace coefficients: the decay ``gamma (1 - beta_t)`` and the emphasis ``beta_t``."""
    return gamma * (1.0 - beta), beta


def ptd_step(w, e, x, r, discount, x_next, alpha, beta, gamma, active):
    """Preferential TD, backward view (Anand & Precup 2021, the PTD algorithm box):

    ``e_t = beta_t x_t + gamma (1 - beta_t) e_{t-1}``;  ``delta_t = r + discount w.x' - w.x``;
    ``w <- w + alpha delta_t e_t`` on active rows. ``beta``, ``gamma``, ``alpha``: ``(B,)``.
    Returns ``(w, e)``. (``td.trace_td_step`` with ``ptd_coefficients``.)
    """
    decay, m = ptd_coefficients(beta, gamma)
    return trace_td_step(w, e, x, r, discount, x_next, alpha, decay, m, active)


def etd_emphasis(F, lam, interest, gamma):
    """ETD(lambda)'s follow-on trace and emphasis (Sutton, Mahmood & White 2016, rho = 1):
    ``F_t = gamma F_{t-1} + i(S_t)``, ``M_t = lambda_t i(S_t) + (1 - lambda_t) F_t``. Returns ``(F, M)``."""
    F = gamma * F + interest
    return F, lam * interest + (1.0 - lam) * F


def etd_step(w, e, F, x, r, discount, x_next, alpha, lam, interest, gamma, active):
    """On-policy emphatic TD(lambda) (Sutton, Mahmood & White 2016, ETD(lambda) with rho = 1):

    ``F_t = gamma F_{t-1} + i(S_t)`` (follow-on trace), ``M_t = lambda_t i(S_t) + (1 - lambda_t) F_t``
    (emphasis, ``etd_emphasis``), ``e_t = gamma lambda_t e_{t-1} + M_t x_t``,
    ``w <- w + alpha delta_t e_t`` (``td.trace_td_step``). ``F`` (B,) enters as ``F_{t-1}`` (0 at an
    episode start). Returns ``(w, e, F, M)``.
    """
    F, M = etd_emphasis(F, lam, interest, gamma)
    w, e = trace_td_step(w, e, x, r, discount, x_next, alpha, gamma * lam, M, active)
    return w, e, F, M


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
    """What a peer's step carries: the weights ``theta``, its trace ``e`` (LSTD: ``z``), LSTD's
    statistics ``A`` and ``b``, and ``record`` (per-step values the driver keeps in ``extras``, e.g.
    ETD's emphasis)."""

    theta: np.ndarray
    e: np.ndarray
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    record: dict = field(default_factory=dict)


def _rows(B):
    return np.arange(B)


@dataclass(frozen=True)
class TraceRule:
    """How a linear-trace learner (``td.trace_td_step``) sets its trace's decay and emphasis
    ``m_t`` at each step, for ``B`` rows: the decay from a ``(B, n_states + 1)`` table read at
    ``s_t``; the emphasis from such a table too (``emphasis``; neither it nor ``ahead``: ``m_t = 1``),
    or computed for every step before the loop, ``ahead(states, restart) -> (T, B)`` (time first)
    from the rows' ``(B, T)`` states and the steps where a recursion restarts (episode starts and
    padding). A rule function that records per-step values names them in its ``records`` attribute
    (ETD's ``emphasis``)."""

    decay: np.ndarray
    emphasis: np.ndarray | None = None
    ahead: object = None


# A trace rule of a learner: ``rule(hyper, B, gamma) -> TraceRule`` (``hyper`` as the step driver gets it).
def ptd_trace(hyper, B, gamma) -> TraceRule:
    """PTD's trace rule (``ptd_coefficients``) from the ``(B, n_states + 1)`` table ``hyper["beta"]``."""
    decay, m = ptd_coefficients(hyper["beta"], gamma)
    return TraceRule(decay=decay, emphasis=m)


def etd_trace(hyper, B, gamma) -> TraceRule:
    """ETD(lambda)'s trace rule: the decay ``gamma lambda(S_t)``; the emphasis by ``etd_emphasis``
    for every step ahead (``etd_emphasis_ahead``: the follow-on trace restarts at 0 with each
    episode); per-state ``lam`` and ``interest``; records the emphasis ``M_t``."""
    lam, interest, g = hyper["lam"], hyper["interest"], np.full(B, gamma)

    def ahead(states, restart):
        return etd_emphasis_ahead(_read(lam, states), _read(interest, states), restart, g)
    return TraceRule(decay=g[:, None] * lam, ahead=ahead)


etd_trace.records = ("emphasis",)


def etd_emphasis_ahead(lam_s, int_s, restart, gamma):
    """``etd_emphasis`` at every step at once: ``lam_s``, ``int_s``, ``restart`` ``(T, B)`` (time
    first), ``gamma`` ``(B,)``; the follow-on trace starts at 0 where ``restart``. The recursion runs
    over the position within an episode, each of its steps over every episode of every row, so it
    takes as many vector steps as the longest episode has, with the floats of the step-by-step
    ``F_t = gamma F_{t-1} + i_t``. Returns the emphasis ``M`` ``(T, B)``."""
    T, B = lam_s.shape
    t = np.arange(T)[:, None]
    pos = (t - np.maximum.accumulate(np.where(restart, t, 0), axis=0)).reshape(-1)
    order = np.argsort(pos, kind="stable")
    bounds = np.searchsorted(pos[order], np.arange(int(pos.max()) + 2))
    F = np.empty(T * B)
    i_flat, g_flat = int_s.reshape(-1), np.broadcast_to(gamma, (T, B)).reshape(-1)
    for p in range(int(pos.max()) + 1):
        idx = order[bounds[p]: bounds[p + 1]]
        F[idx] = g_flat[idx] * (0.0 if p == 0 else F[idx - B]) + i_flat[idx]   # the step before: B back
    F = F.reshape(T, B)
    return lam_s * int_s + (1.0 - lam_s) * F


def td_lambda_sd_trace(hyper, B, gamma) -> TraceRule:
    """TD(lambda)'s trace rule with the decay ``gamma lambda(S_t)`` of each step and emphasis 1."""
    return TraceRule(decay=gamma * hyper["lam"])


def _read(table, states):
    """``table[b, states[b, t]]`` as a ``(T, B)`` array (time first)."""
    return table[np.arange(table.shape[0])[None, :], states.T]


def _trace_step(alpha, coefficients, records):
    """The step of a linear-trace learner: ``coefficients(s, t) -> (decay, emphasis)``, ``records``
    ``{name: (T, B)}`` read at each step; the trace restarts at each episode start, then
    ``td.trace_td_step``."""
    def step(c, x, r, d, xn, start, active, s, t):
        decay, m = coefficients(s, t)
        if start.any():
            c.e[start] = 0.0   # the carry owns its trace: reset in place where an episode begins
        c.theta, c.e = trace_td_step(c.theta, c.e, x, r, d, xn, alpha, decay, m, active)
        if records:
            c.record = {k: v[t] for k, v in records.items()}
        return c
    return step


def trace_stream(rule):
    """The step-driver factory of the linear-trace learner with trace rule ``rule``: ``stacked_trace``
    with one part (what depends only on the states and episode starts, ETD's emphasis, is computed
    once, before the loop; the rule's records are kept)."""
    def factory(hyper, B, gamma, states, starts, valid):
        return stacked_trace([(rule, hyper, B)], records=True)(hyper, B, gamma, states, starts, valid)
    return factory


def stacked_trace(parts, records: bool = False):
    """Several linear-trace learners as one, their rows stacked: ``parts`` is a list of
    ``(rule, hyper, rows)`` in row order (``hyper`` as ``trace_stream``'s factory gets it for those
    rows). Returns a step-driver factory over all the rows; each row computes exactly what its own
    learner computes alone: the tables of all parts read in one lookup, the emphases computed ahead
    (ETD) put in per part, one ``trace_td_step`` for all rows. ``records``: keep the rules' per-step
    records (0 on the rows of rules without them)."""
    def factory(_hyper, B, gamma, states, starts, valid):
        sizes = [int(n) for _, _, n in parts]
        if sum(sizes) != B:
            raise ValueError(f"the parts hold {sum(sizes)} rows, the batch {B}")
        bounds = np.cumsum([0] + sizes)
        cut = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        rules = [rule(h, n, gamma) for rule, h, n in parts]
        width = max(r.decay.shape[1] for r in rules)
        decay, emphasis = np.zeros((B, width)), np.ones((B, width))
        for r, sl in zip(rules, cut):
            decay[sl, : r.decay.shape[1]] = r.decay
            if r.emphasis is not None:
                emphasis[sl, : r.emphasis.shape[1]] = r.emphasis
        restart = (starts | ~valid).T
        ahead, kept = [], {}
        for (rule, _, _), r, sl in zip(parts, rules, cut):
            if r.ahead is not None:
                a = r.ahead(states[sl], restart[:, sl])
                ahead.append((sl, a))
                for k in getattr(rule, "records", ()) if records else ():
                    kept.setdefault(k, np.zeros((states.shape[1], B)))[:, sl] = a
        any_emphasis = bool(ahead) or any(r.emphasis is not None for r in rules)
        r_ = _rows(B)

        def coefficients(s, t):
            emp = emphasis[r_, s] if any_emphasis else None
            for sl, a in ahead:
                emp[sl] = a[t]
            return decay[r_, s], emp

        alpha = np.concatenate([h["alpha"] for _, h, _ in parts])
        return (lambda th, om: Carry(th, np.zeros_like(th))), _trace_step(alpha, coefficients, kept)
    return factory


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
