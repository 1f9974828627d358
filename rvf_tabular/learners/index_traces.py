"""One-hot index kernels of the linear-trace learners (PTD, ETD(lambda), TD(lambda) with a state-dependent
lambda): with one-hot features ``x_t = 1_{col(s_t)}``, the dot products ``w.x_t`` and ``w.x_{t+1}`` are the
weights of one column each and the trace's ``m_t x_t`` touches one entry, by state index instead of
feature vectors, with the floats of the general path (``traces.trace_td_step_into``, run by
``driver.drive_steps``; tested against ``run(..., kernels=False)``).

The features may be a one-hot table indexed by state or a stream's per-visit features that are one-hot
of the state at every visit (the suite's tabular tasks: ``inputs.visit_columns``).

Why the floats are the general path's: a dot product with a one-hot vector is its one nonzero product,
exactly (the weights are never -0.0: a ``w0`` holding -0.0 runs on the general path); the trace
``e <- decay e + m x`` adds ``m * 0 = +0`` to every other entry (traces are never negative), which
leaves it as it was; the weight update is the general path's dense ``w + (alpha delta) e`` (on a row
that does not learn at a step, ``alpha delta = 0``, which adds +0 to its weights: unchanged). Where a
dense dot product would give NaN (``0 * inf`` once a weight overflowed), that row is already non-finite
here, and stays so, so the divergence rule (the driver's, ``_check``) freezes it at the same snapshot
with the same ``diverged_at``.
"""
from __future__ import annotations

import numpy as np

from ..core.checks import PER_STATE_UPPER, check_rate, state_table
from ..core.errors import DivergenceMonitor, restore_point
from .inputs import index_reason, initial_weights
from .output import LearnerOutput
from .registry import Kernel
from .traces import stacked_coefficients

__all__ = ["trace_index", "trace_index_kernel"]

_BLOCK = 256   # steps read ahead at a time (time first)


def _time_first(a, lo, hi):
    return np.ascontiguousarray(a[:, lo:hi].T)


class _Rows:
    """The state of every row: weights ``w`` and trace ``e``, ``(B, F + 2)``: column ``F``, that of a
    zero feature vector, is read from ``w`` and stays 0 there (its trace entry is never written);
    column ``F + 1`` takes the trace's writes at such visits (padding) and is never read. And what the
    driver's bookkeeping needs: the episode snapshots ``W (B, E + 1, F)``, the episodes finished, the
    rows alive."""

    def __init__(self, name, w, W, on_divergence):
        B, F = w.shape
        self.F = F
        self.wx, self.e, self.tmp = np.zeros((B, F + 2)), np.zeros((B, F + 2)), np.empty((B, F + 2))
        self.wx[:, :F] = w
        self.w = self.wx[:, :F]
        self.wf, self.ef = self.wx.reshape(-1), self.e.reshape(-1)
        self.W, self.done = W, np.zeros(B, dtype=np.int64)
        self.monitor = DivergenceMonitor(name, B, on_divergence)
        self.alive, self.all_alive = np.ones(B, dtype=bool), True


def _step(st, at, at_next, r, d, alpha, decay, m, starts, idle):
    """One step of every row by index (``at``: the flat positions of ``s_t``'s column in ``w`` and in
    ``e``, ``(2, B)``; ``at_next``: ``s_{t+1}``'s in ``w``): ``e <- decay e``, ``e[col(s_t)] += m_t``
    (``m_t = 1`` for None; ``e = 0`` first where an episode starts);
    ``delta = r + discount w[col(s_{t+1})] - w[col(s_t)]``; ``w <- w + alpha delta e``, with
    ``alpha delta = 0`` on the rows ``idle`` (None: none), which leaves their weights as they were
    (the trace is finite and >= 0, the weights never -0.0)."""
    if starts is not None:
        st.e[starts] = 0.0
    st.e *= decay[:, None]
    st.ef[at[1]] += 1.0 if m is None else m
    c = st.wf[at_next]
    c *= d
    c += r
    c -= st.wf[at[0]]
    c *= alpha
    if idle is not None:
        c[idle] = 0.0
    st.wx += np.multiply(st.e, c[:, None], out=st.tmp)


def _check(st, last, valid, E):
    """The driver's divergence rule (``driver._check_episodes``): a bad row goes back to the snapshot
    before its first bad episode snapshot (or its current episode's start), ``diverged_at`` that
    episode, and learns no more; policy "raise" raises there."""
    mon = st.monitor
    bad = mon.bad_rows(st.w) & mon.alive
    for b in np.flatnonzero(bad):
        cur = int(st.done[b] - last[b]) if valid[b] else E - 1
        j = restore_point(mon.bad_rows(st.W[b, 1:cur + 1]))
        if mon.policy == "raise":
            raise mon.step_error(int(b), j - 1)
        mon.diverged_at[b] = j - 1
        st.w[b] = st.W[b, j - 1]
        st.W[b, j:] = st.W[b, j - 1]
    st.alive &= ~bad
    st.all_alive = bool(st.alive.all())


def trace_index(name, stream, cols, coefficients, alpha, w, W, gamma, on_divergence, check_every) -> LearnerOutput:
    """A linear-trace learner (``coefficients``: ``traces.TraceCoefficients`` of its rule on ``stream``'s
    rows) by state index, ``cols`` the column of each state: one ``_step`` per transition over every
    row, the weights snapshot at each episode's end and the driver's divergence rule every
    ``check_every`` transitions and at the end (``_check``)."""
    B, F = w.shape
    T, E = stream.shape[1], W.shape[1] - 1
    st = _Rows(name, w, W, on_divergence)
    D = stream.discounts if stream.discounts is not None else gamma * ~stream.terminated
    base = np.arange(B) * (F + 2)
    write = np.where(cols == F, F + 1, cols)            # the trace's column of each state
    with np.errstate(over="ignore", invalid="ignore"):
        for lo in range(0, T, _BLOCK):
            hi = min(T, lo + _BLOCK)
            S = stream.states[:, lo:hi].T
            at = np.stack([cols[S] + base, write[S] + base], axis=1)          # (n, 2, B)
            at_next = cols[stream.next_states[:, lo:hi].T] + base
            R, Dk, valid = _time_first(stream.rewards, lo, hi), _time_first(D, lo, hi), _time_first(stream.valid, lo, hi)
            last = valid & _time_first(stream.terminated, lo, hi)
            full = valid.all(axis=1).tolist()
            ends = {int(j): np.flatnonzero(last[j]) for j in np.flatnonzero(last.any(axis=1))}
            for j in range(hi - lo):
                t = lo + j
                decay, m, starts = coefficients.at(t)
                idle = None if full[j] and st.all_alive else ~(valid[j] & st.alive)
                _step(st, at[j], at_next[j], R[j], Dk[j], alpha, decay, m, starts, idle)
                ending = ends.get(j)
                if ending is not None:
                    W[ending, st.done[ending] + 1] = st.w[ending]
                    st.done[ending] += 1
                if (t + 1) % check_every == 0 or t + 1 == T:
                    _check(st, last[j], valid[j], E)
    return LearnerOutput(W, st.monitor.diverged_at)


def trace_index_kernel(rule, per_state) -> Kernel:
    """The one-hot index kernel of the linear-trace learner with trace rule ``rule`` (``traces``) and
    per-state parameters ``per_state`` (tables ``(B, n_states + 1)``, as the step path gets them). It
    reads shared rows (``inp.rows``) by their state indices: the features are never gathered, and the
    columns are those of the data (``visit_columns``, kept per stream)."""
    def run(inp) -> LearnerOutput:
        B, F = inp.n_rows, inp.n_columns
        stream = inp.stream if inp.rows is None else inp.stream.select(inp.rows, features=False)
        hyper = dict(inp.hyper, alpha=check_rate("alpha", inp.hyper["alpha"], B))
        for k in per_state:
            if hyper.get(k) is not None:
                hyper[k] = state_table(k, hyper[k], B, stream.n_states, upper=PER_STATE_UPPER.get(k, 1.0))
        coefficients, alpha, kept = stacked_coefficients([(rule, hyper, B)], B, inp.gamma, stream.states,
                                                         stream.starts, stream.valid, records=True)
        w, W = initial_weights(inp.w0, B, stream.n_episodes, F)
        out = trace_index(inp.method, stream, inp.columns, coefficients, alpha, w, W, inp.gamma,
                          inp.on_divergence, inp.check_every)
        for k, v in kept.items():        # the rule's records, as the driver keeps them: 0 on padding
            out.extras[k] = np.where(stream.valid, v.T, 0.0)
        return out
    return Kernel("one-hot index", index_reason, run, rows=True)
