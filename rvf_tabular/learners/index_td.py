"""One-hot index kernels of the offline lambda-return and true online TD(lambda): with one-hot features
``V(s) = w[col(s)]``, an update touches the weight of one column (and true online TD's trace) by index
instead of through feature vectors, with the floats of the general path (``td.lambda_return_update``,
``td.true_online_td_lambda_step``; tested against ``run(..., kernels=False)``). True online TD(lambda)
takes a one-hot table or per-visit features one-hot of the state (``LearnerInput.columns``); the
lambda-return an ``Episodes`` batch with a one-hot table.

Learner rows are laid out by ``index.trace_groups`` with no trace sharing: ``(U, A)`` cells, the ``A``
learner rows that read episode row ``u`` side by side (padding cells have step size 0), so a gather of
one state of every row of a run is one contiguous block ``w[u, col, :]``.

Why the floats are the general path's: a dot product with a one-hot vector is the one nonzero term,
exactly; the dense update adds ``c * 0 = +-0`` to every other entry, which leaves it as it was (the
weights are never -0.0); and where a dense step would turn a whole row into NaN (``0 * inf`` once an
entry overflowed), that row is already non-finite here, so the divergence rule freezes it at the same
snapshot with the same ``diverged_at``.
"""
from __future__ import annotations

import numpy as np

from ..core.checks import check_rate
from ..core.errors import DivergenceMonitor, restore_point
from .index import current_episode, stream_steps, trace_groups
from .inputs import index_reason, initial_weights
from .output import LearnerOutput
from .registry import Kernel

__all__ = ["visit_order", "end_aligned", "lambda_return_index", "true_online_index", "LAMBDA_RETURN_INDEX_KERNEL",
           "TRUE_ONLINE_INDEX_KERNEL"]


class _Grid:
    """Learner rows ``b`` on cells ``(u[b], a[b])`` of a ``(U, A)`` grid (module docstring); ``runs``:
    the episode row of each ``u``."""

    def __init__(self, run, order_by=None):
        runs, slot, _, A = trace_groups(run, None)
        if order_by is not None:                     # runs longest first: a step touches a prefix
            by = np.argsort(-order_by[runs], kind="stable")
            pos = np.empty(runs.size, dtype=np.int64)
            pos[by] = np.arange(runs.size)
            runs, slot = runs[by], pos[slot // A] * A + slot % A
        self.runs, self.A, self.U = runs, A, runs.size
        self.u, self.a = slot // A, slot % A

    def put(self, values, fill=0.0):
        """``(B,)`` row values on the grid ``(U, A)`` (``fill`` on padding cells)."""
        g = np.full((self.U, self.A), fill)
        g[self.u, self.a] = values
        return g

    def weights(self, w, F):
        """``(U, F + 1, A)`` weights, column ``F`` (the terminal state) zero."""
        wx = np.zeros((self.U, F + 1, self.A))
        wx[self.u, :F, self.a] = w
        return wx

    def rows(self, wx, F):
        """The learner rows' weights ``(B, F)`` of ``wx``."""
        return wx[self.u, :F, self.a]


# ---- the offline lambda-return --------------------------------------------------------------------------------
def visit_order(cols_t, lengths):
    """The visits of an episode batch, by visit number.

    ``cols_t (U, L)``: the column of ``s_t``; ``lengths (U,)``. Returns ``(u, c, t, bounds)``: every valid
    ``(u, t)`` with ``c = cols_t[u, t]``, sorted by ``k``, the number of earlier visits of row ``u`` to
    column ``c`` (stable in time), and ``bounds`` such that the visits number ``k`` are
    ``bounds[k]:bounds[k + 1]``. Within one ``k`` each ``(u, c)`` appears once."""
    L = cols_t.shape[1]
    u, t = np.nonzero(np.arange(L) < lengths[:, None])
    c = cols_t[u, t]
    by = np.lexsort((t, c, u))
    key = (u * (int(cols_t.max(initial=0)) + 1) + c)[by]
    n = key.size
    first = np.r_[True, key[1:] != key[:-1]] if n else np.zeros(0, dtype=bool)
    rank = np.arange(n) - np.maximum.accumulate(np.where(first, np.arange(n), 0))
    by_k = np.argsort(rank, kind="stable")
    idx = by[by_k]
    K = int(rank.max()) + 1 if n else 0
    return u[idx], c[idx], t[idx], np.searchsorted(rank[by_k], np.arange(K + 1))


def end_aligned(lengths):
    """An episode batch's steps counted from each row's end, rows longest first.

    ``lengths (U,)``. Returns ``(u, t, off)``: flat entry ``n`` is step ``t[n]`` of row ``u[n]``; the
    entries of ``j`` steps before the end (``t = lengths[u] - 1 - j``) are ``off[j]:off[j + 1]``, the
    rows with ``lengths > j`` in the same order (longest first) for every ``j``, so those of ``j + 1``
    are a prefix of those of ``j``."""
    order = np.argsort(-lengths, kind="stable")
    L = int(lengths[order[0]]) if lengths.size else 0
    m = np.searchsorted(-lengths[order], -np.arange(L), side="left")      # rows with length > j
    off = np.r_[0, np.cumsum(m)]
    j = np.repeat(np.arange(L), m)
    u = order[np.arange(off[-1]) - off[j]]
    return u, lengths[u] - 1 - j, off


def _targets(v_next, r, d, lam_s, off, G, tmp):
    """``G^lambda_t = r_t + discount_t ((1 - lambda) v_{t+1} + lambda G^lambda_{t+1})``, ``G^lambda_T = v_T``
    at each row's last step: ``lambda_returns`` of every row's own episode, backwards over the flat entries
    of ``end_aligned`` (``v_next (N, A)``, ``r, d (N, 1)``; ``lam_s (U, A)`` in the rows' order), one step
    of every row still going at a time; each entry gets ``lambda_returns``' operations in its order.
    Written into ``G (N, A)``; ``tmp``: scratch of at least ``U`` rows."""
    oml = 1.0 - lam_s
    g = v_next
    for a, b in zip(off[:-1].tolist(), off[1:].tolist()):
        m, out = b - a, G[a:b]
        np.multiply(oml[:m], v_next[a:b], out=tmp[:m])
        np.multiply(lam_s[:m], g[:m], out=out)
        np.add(tmp[:m], out, out=out)
        np.multiply(d[a:b], out, out=out)
        np.add(r[a:b], out, out=out)
        g = out
    return G


def _apply_visits(wx, G, u, c, pos, bounds, a_g):
    """``w[c] <- w[c] + alpha (G_t - w[c])`` for every visit ``(u, c, t)`` (``visit_order``) of grid row
    ``u`` (its target ``G[pos]``), visit number ``k = 0, 1, ...`` in turn: a column's updates in the order
    of time, the columns of every row together (they do not depend on each other)."""
    flat = wx.reshape(-1, wx.shape[2])                                   # a view: (U (F + 1), A)
    cell = u * wx.shape[1] + c
    for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
        at = cell[lo:hi]
        wk = flat.take(at, axis=0)                                       # (n, A)
        step = G.take(pos[lo:hi], axis=0)
        np.subtract(step, wk, out=step)
        np.multiply(a_g.take(u[lo:hi], axis=0), step, out=step)
        flat[at] = np.add(wk, step, out=step)


def _episode(wx, states, R, D, lengths, window, lam_g, a_g, buf):
    """One episode of every grid row: the targets from the weights of its start (``_targets``), then the
    updates (``_apply_visits``). ``states (U, L + 1)`` columns, ``R, D (U, L)``; ``window (U,)``: the steps
    each row's recursion runs over (its length, or the longest where an episode may end without a
    terminal transition, as the episode kernel's, ``td.lambda_return_episodes``); ``buf``: ``(V, G, tmp)``
    scratch, reused across episodes, of at least ``window.sum()`` rows (``U`` for ``tmp``)."""
    u, t, off = end_aligned(window)
    n, (V, G, tmp) = u.size, buf
    order = u[: off[1]] if off.size > 1 else u
    flat = wx.reshape(-1, wx.shape[2])
    v_next = flat.take(u * wx.shape[1] + states[u, t + 1], axis=0, out=V[:n], mode="clip")  # unbuffered
    _targets(v_next, R[u, t][:, None], D[u, t][:, None], lam_g[order], off, G[:n], tmp)
    rank = np.empty(window.size, dtype=np.int64)
    rank[order] = np.arange(order.size)
    vu, vc, vt, bounds = visit_order(states[:, :-1], lengths)
    _apply_visits(wx, G[:n], vu, vc, off[window[vu] - 1 - vt] + rank[vu], bounds, a_g)


def lambda_return_index(name, episodes, cols, run, w, W, alpha, lam, on_divergence) -> LearnerOutput:
    """The offline lambda-return (``td.lambda_return_update``) by state index, every learner row ``b``
    reading episode row ``run[b]``: per episode, the targets ``G^lambda_t`` from the weights of its start,
    then the end-of-episode updates ``w[s_t] <- w[s_t] + alpha (G^lambda_t - w[s_t])`` by visit number
    (``_episode``); after each episode the divergence rule (a frozen row gets step size 0). Each row's
    recursion stops at its own episode's end where every episode ends on a terminal transition
    (discount 0: steps past it change none of its returns), else it runs to the longest episode."""
    B, F = w.shape
    grid = _Grid(run)
    wx, a_g, lam_g = grid.weights(w, F), grid.put(alpha), grid.put(lam)
    monitor = DivergenceMonitor(name, B, on_divergence)
    lengths = episodes.lengths[grid.runs]
    last = np.maximum(lengths - 1, 0)[..., None]
    terminal = np.take_along_axis(episodes.discounts[grid.runs], last, axis=2)[..., 0] == 0.0
    windows = np.where(terminal.all(axis=0), lengths, lengths.max(axis=0, initial=0))      # (U, E)
    n = int(windows.sum(axis=0).max(initial=0))
    buf = np.empty((n, grid.A)), np.empty((n, grid.A)), np.empty((grid.U, grid.A))
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(episodes.shape[1]):
            L = int(lengths[:, e].max())
            if L > 0:
                _episode(wx, cols[episodes.states[grid.runs, e, :L + 1]], episodes.rewards[grid.runs, e, :L],
                         episodes.discounts[grid.runs, e, :L], lengths[:, e], windows[:, e], lam_g, a_g, buf)
            w = grid.rows(wx, F)
            monitor.check(e, w, W[:, e])
            frozen = ~monitor.alive
            wx[grid.u[frozen], :F, grid.a[frozen]] = w[frozen]
            a_g[grid.u[frozen], grid.a[frozen]] = 0.0
            W[:, e + 1] = w
    return LearnerOutput(W, monitor.diverged_at)


def _lambda_return_accepts(inp):
    if inp.one_hot is None:
        return "its features are not a one-hot table"
    return None if inp.checkpoints is None else "it records per episode (checkpoints=None)"


def _lambda_return_run(inp) -> LearnerOutput:
    ep, B = inp.episodes, inp.n_rows
    w, W = initial_weights(inp.w0, B, ep.shape[1], inp.features.shape[1])
    run = np.arange(B) if inp.rows is None else inp.rows
    return lambda_return_index(inp.method, ep, inp.one_hot, run, w, W, check_rate("alpha", inp.hyper["alpha"], B),
                               check_rate("lam", inp.hyper["lam"], B, upper=1.0), inp.on_divergence)


#: the offline lambda-return on one-hot features: end-of-episode updates by visit number
LAMBDA_RETURN_INDEX_KERNEL = Kernel("one-hot visits", _lambda_return_accepts, _lambda_return_run, rows=True,
                                    layouts=("episodes",))


# ---- true online TD(lambda) -----------------------------------------------------------------------------------
class _Dutch:
    """The state of true online TD(lambda) on the grid: weights ``w`` and dutch trace ``z``
    ``(U, F + 1, A)`` (and their views ``wf``, ``zf`` ``(U (F + 1), A)``: entry ``(u, c)`` of ``w`` is row
    ``u (F + 1) + c`` of ``wf``), ``v_old (U, A)``, the step size ``alpha`` (0 on frozen rows) and
    ``alpha gamma lambda`` per cell, and a buffer for ``c * z``."""

    def __init__(self, grid, w, F, alpha, decay):
        self.w, self.z = grid.weights(w, F), np.zeros((grid.U, F + 1, grid.A))
        self.wf, self.zf = self.w.reshape(-1, grid.A), self.z.reshape(-1, grid.A)
        self.v_old = np.zeros((grid.U, grid.A))
        self.alpha, self.decay = grid.put(alpha), grid.put(decay)
        self.alpha_decay = self.alpha * self.decay
        self.tmp = np.empty_like(self.z)


def _dutch_step(st, m, p, p1, r, d, start):
    """One step of the first ``m`` runs of the grid (``true_online_td_lambda_step`` by index; ``p``, ``p1``:
    the rows of ``s_t``'s and ``s_{t+1}``'s columns in ``st.wf``): at an episode start ``z = 0, v_old = 0``;
    ``v = w[s], v' = w[s'], delta = r + discount v' - v``; ``z <- gamma lambda z``,
    ``z[s] += 1 - alpha gamma lambda z_prev[s]``; ``w <- w + alpha (delta + v - v_old) z``,
    ``w[s] -= alpha (v - v_old)``; ``v_old <- v'``."""
    w, z, v_old = st.w[:m], st.z[:m], st.v_old[:m]
    if start is not None:
        z[start] = 0.0
        v_old[start] = 0.0
    v, v_next = st.wf.take(p, axis=0), st.wf.take(p1, axis=0)
    delta = r[:, None] + d[:, None] * v_next - v
    coef = 1.0 - st.alpha_decay[:m] * st.zf.take(p, axis=0)
    z *= st.decay[:m, None, :]
    st.zf[p] += coef                              # one row per run: p holds no row twice
    alpha = st.alpha[:m]
    tmp = np.multiply((alpha * (delta + v - v_old))[:, None, :], z, out=st.tmp[:m])
    w += tmp
    st.wf[p] -= alpha * (v - v_old)
    v_old[...] = v_next


def _freeze(monitor, st, grid, W, F, cur):
    """The driver's divergence rule (``driver._check_episodes``) on the grid: a bad row goes back to its
    first bad episode snapshot's predecessor among ``1 .. cur[u]`` (or its current episode's start),
    ``diverged_at`` that episode, and learns no more (step size 0; its trace and ``v_old`` cleared,
    which it no longer uses)."""
    w = grid.rows(st.w, F)
    for b in np.flatnonzero(monitor.bad_rows(w) & monitor.alive):
        cur_b = int(cur[grid.u[b]])
        j = restore_point(monitor.bad_rows(W[b, 1:cur_b + 1]))
        if monitor.policy == "raise":
            raise monitor.step_error(int(b), j - 1)
        monitor.diverged_at[b] = j - 1
        W[b, j:] = W[b, j - 1]
        u, a = grid.u[b], grid.a[b]
        st.w[u, :F, a] = W[b, j - 1]
        st.w[u, F, a] = 0.0                          # the terminal column, which a NaN step may have hit
        st.alpha[u, a] = st.alpha_decay[u, a] = 0.0
        st.z[u, :, a] = 0.0
        st.v_old[u, a] = 0.0


def true_online_index(name, stream, cols, run, w, W, alpha, decay, gamma, on_divergence, check_every) -> LearnerOutput:
    """True online TD(lambda) (``td.true_online_td_lambda_step``) by state index, every learner row ``b``
    reading stream row ``run[b]``; runs longest first, so step ``k`` updates only the runs whose stream
    is longer than ``k`` (``_dutch_step``). Snapshots at each episode's end, and the driver's divergence
    rule every ``check_every`` transitions and at the end (``_freeze``). ``cols``: the column of each
    state (``LearnerInput.columns``)."""
    B, F = w.shape
    length = stream.valid.sum(axis=1)
    grid = _Grid(run, order_by=length)
    st = _Dutch(grid, w, F, alpha, decay)
    S, S1, R, D, first, last, ended = stream_steps(stream, grid.runs, cols, gamma)
    S, S1 = (c + np.arange(grid.U) * (F + 1) for c in (S, S1))              # rows of st.wf
    length = length[grid.runs]
    K, E = int(length[0]) if grid.U else 0, W.shape[1] - 1
    live = np.searchsorted(-length, -np.arange(K), side="right")           # runs with length > k
    cells = np.full((grid.U, grid.A), -1)
    cells[grid.u, grid.a] = np.arange(B)
    monitor = DivergenceMonitor(name, B, on_divergence)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(K):
            m = int(live[k])
            starts = first[k, :m]
            _dutch_step(st, m, S[k, :m], S1[k, :m], R[k, :m], D[k, :m], starts if starts.any() else None)
            ends = np.flatnonzero(last[k, :m])
            if ends.size:
                b = cells[ends].reshape(-1)
                b = b[b >= 0]
                W[b, ended[k, grid.u[b]] + 1] = st.w[grid.u[b], :F, grid.a[b]]
            if (k + 1) % check_every == 0:
                _freeze(monitor, st, grid, W, F, current_episode(ended, length, k, E))
        _freeze(monitor, st, grid, W, F, current_episode(ended, length, R.shape[0] - 1, E))
    return LearnerOutput(W, monitor.diverged_at)


def _true_online_accepts(inp):
    return index_reason(inp, visits_have_a_column=True)


def _true_online_run(inp) -> LearnerOutput:
    stream, B = inp.stream, inp.n_rows
    w, W = initial_weights(inp.w0, B, stream.n_episodes, inp.n_columns)
    run = np.arange(B) if inp.rows is None else inp.rows
    alpha = check_rate("alpha", inp.hyper["alpha"], B)
    decay = inp.gamma * check_rate("lam", inp.hyper["lam"], B, upper=1.0)
    return true_online_index(inp.method, stream, inp.columns, run, w, W, alpha, decay, inp.gamma,
                             inp.on_divergence, inp.check_every)


#: true online TD(lambda) on one-hot features: index updates of the weights and the dutch trace
TRUE_ONLINE_INDEX_KERNEL = Kernel("one-hot index", _true_online_accepts, _true_online_run, rows=True)
