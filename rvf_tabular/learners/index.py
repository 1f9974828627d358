"""The one-hot index kernel of TD(0) and TD(lambda): with one-hot features ``V(s) = w[col(s)]``, so an
update touches one weight (TD(0)) or the trace's block, by state index instead of feature vectors, with
the step path's floats (``td.td0_step``, ``td.td_lambda_step``; tested). A grid of step sizes and
lambdas on shared episodes (``rows``) runs as one batch, rows that share an episode and a lambda
sharing one trace (``trace_groups``).

The features are a one-hot table or a stream's per-visit features one-hot of the state
(``LearnerInput.columns``; two states may share a column); column ``F`` (the zero vector) holds the
terminal value 0, so a zero feature vector at a visited state is declined, as is a ``w0`` holding
-0.0 (``inputs.index_reason``). Why the floats are the general path's: ``index_traces``' module
docstring. Snapshots and the divergence rule are the driver's (``_freeze``), every ``check_every``
transitions and at the end."""
from __future__ import annotations

import numpy as np

from ..core.checks import check_rate
from ..core.errors import DivergenceMonitor, restore_point
from ..processes.sampling import TransitionStream
from .inputs import index_reason, initial_weights
from .output import LearnerOutput
from .registry import Kernel

__all__ = ["trace_groups", "stream_steps", "current_episode",
           "run_online_index", "index_kernel"]

def trace_groups(run, decay):
    """Lay learner rows out on a grid ``(U, L, A)`` of episode rows x trace groups x rows per group.

    A trace depends on the episode and on ``gamma * lambda`` only, not on the step size, so learner
    rows that read the same episode row (``run``) with the same ``decay`` share one trace: the grid
    of an S&B-style parameter study (every lambda x every alpha on every run) has ``U`` runs, ``L``
    lambdas and ``A`` alphas. ``decay`` None (TD(0)) puts every row of a run in one group. Returns
    ``(runs (U,), slot (B,), L, A)``: row ``b`` sits at flat position ``slot[b]`` of ``U * L * A``;
    positions no row uses are padding (step size 0, so they learn nothing and are never reported).
    """
    runs, u = np.unique(run, return_inverse=True)
    d = np.zeros(run.size) if decay is None else decay
    pairs, g = np.unique(np.column_stack([u, d]), axis=0, return_inverse=True)   # sorted by run, then decay
    g = g.reshape(-1)
    first_group = np.searchsorted(pairs[:, 0], np.arange(runs.size))
    lpos = np.arange(pairs.shape[0]) - first_group[pairs[:, 0].astype(np.int64)]
    order = np.argsort(g, kind="stable")
    starts = np.searchsorted(g[order], np.arange(pairs.shape[0]))
    apos = np.empty(run.size, dtype=np.int64)
    apos[order] = np.arange(run.size) - starts[g[order]]
    L, A = int(lpos.max()) + 1, int(apos.max()) + 1
    return runs, (u * L + lpos[g]) * A + apos, L, A


def stream_steps(stream, runs, cols, gamma):
    """Time-first ``(T, U)`` arrays of the runs' streams, as the general path reads them: the columns of
    ``s_t`` and ``s_{t+1}``, rewards, discounts (stored, else ``gamma`` unless terminal), starts, ends (a
    valid terminated transition) and the episodes each run has ended before step ``t`` (the driver's
    count: the snapshot after an episode that ends at step ``t`` is number ``ended[t] + 1``)."""
    t = lambda a: np.ascontiguousarray(a[runs].T)  # noqa: E731
    D = stream.discounts if stream.discounts is not None else gamma * ~stream.terminated
    last = t(stream.last)
    return (cols[t(stream.states)], cols[t(stream.next_states)], t(stream.rewards), t(D), t(stream.starts), last,
            np.cumsum(last, axis=0) - last)


def current_episode(ended, length, k, E):
    """The driver's current episode of each run at a check after step ``k`` (``driver._check_episodes``):
    the episodes it has ended before ``k`` (``ended (T, U)``) if step ``k`` is one of its ``length``
    transitions, else the last, ``E - 1``."""
    return np.where(k < length, ended[min(k, ended.shape[0] - 1)], E - 1)


def run_online_index(name, streams: TransitionStream, rows, cols, w, W, alpha, decay, trace, gamma, on_divergence,
                     check_every=16, cache_floats=45_000):
    """TD(0) / TD(lambda) for one-hot features, by state index: ``V(s) = w[col(s)]`` (the kernel beside
    the step path, ``driver.drive_steps``, which runs every other feature table).

    Same updates and the same floats as the feature-vector steps (``td0_step``, ``td_lambda_step``):
    ``delta = r + discount w[s'] - w[s]``; TD(0): ``w[s] += alpha delta``; TD(lambda):
    ``z <- gamma lambda z``, then ``z[s] += 1`` (accumulating) or ``z[s] = 1`` (replacing), and
    ``w <- w + alpha delta z``. Learner row ``b`` reads episode row ``rows[b]``, so a grid of step
    sizes and lambdas runs on shared episodes without copying them. ``trace`` is None for TD(0).
    Snapshots at each episode's end, and the driver's divergence rule every ``check_every``
    transitions and at the end (``_freeze``).

    Rows are laid out by ``trace_groups``: rows sharing an episode row and a lambda share one trace,
    so the trace costs one update per lambda, not per (lambda, alpha). Episode rows are processed
    longest stream first, in blocks small enough (``cache_floats`` weights) to stay in cache (one
    block where a divergence raises: the first learner row to diverge is the general path's); rows
    are independent, so this changes no number, and step ``k`` touches only the episode rows whose
    stream is longer than ``k``, so finished ones cost nothing.
    """
    run = np.arange(streams.shape[0]) if rows is None else rows
    B, F = w.shape
    E1 = W.shape[1]
    runs, slot, L, A = trace_groups(run, decay)
    G = L * A
    length = streams.valid.sum(axis=1)[runs]
    by_len = np.argsort(-length, kind="stable")               # processing order of the episode rows
    runs, length = runs[by_len], length[by_len]
    U = runs.size
    pos = np.empty(U, dtype=np.int64)
    pos[by_len] = np.arange(U)
    cell = pos[slot // G] * G + slot % G                       # learner row -> (sorted run, group) cell
    grid = _Grid(U, L, A, F, E1, cell, w, alpha, decay)
    steps = stream_steps(streams, runs, cols, gamma)
    live = np.searchsorted(-length, -np.arange(int(length[0]) if U else 0), side="right")   # runs with length > k
    diverged = np.full(U * G, -1, dtype=np.int64)
    block = U if on_divergence == "raise" else max(1, cache_floats // (G * (F + 1)))
    for lo in range(0, U, block):
        hi = min(U, lo + block)
        monitor = DivergenceMonitor(name, (hi - lo) * G, on_divergence)
        _td_block(grid, lo, hi, steps, length, live, trace, monitor, check_every)
        diverged[lo * G:hi * G] = monitor.diverged_at
    W[...] = grid.W.reshape(U * G, E1, F)[cell]
    return LearnerOutput(W, diverged[cell])


class _Grid:
    """The cells ``(U, G = L A)`` of ``run_online_index`` (runs longest first x (lambda, alpha)): initial
    weights ``w (U, G, F)``, snapshots ``W (U, G, E + 1, F)``, step sizes ``alpha (U, G)`` (0 on padding
    cells), ``gamma lambda`` per trace group ``decay (U, L)``, and the learner row of each cell (-1: padding)."""

    def __init__(self, U, L, A, F, E1, cell, w, alpha, decay):
        G = L * A
        self.L, self.A, self.F = L, A, F
        a_grid, d_grid, w_grid = np.zeros(U * G), np.zeros(U * G), np.zeros((U * G, F))
        a_grid[cell], w_grid[cell] = alpha, w
        if decay is not None:
            d_grid[cell] = decay
        self.alpha, self.decay = a_grid.reshape(U, G), d_grid.reshape(U, L, A)[:, :, 0]
        self.w = w_grid.reshape(U, G, F)
        self.W = np.zeros((U, G, E1, F))
        self.W[:, :, 0] = self.w
        self.row = np.full(U * G, -1, dtype=np.int64)
        self.row[cell] = np.arange(cell.size)


def _td_block(grid, lo, hi, steps, length, live, trace, monitor, check_every):
    """The runs ``lo .. hi - 1`` of ``grid`` (``run_online_index``), every step of their streams."""
    St, S1t, Rt, Dt, first_t, last_t, ended = steps
    n, L, A, F = hi - lo, grid.L, grid.A, grid.F
    G, Fp, T, E = L * A, F + 1, Rt.shape[0], grid.W.shape[2] - 1
    wx = np.zeros((n, G, Fp))                      # (run, (lambda, alpha), state): states innermost
    wx[:, :, :F] = grid.w[lo:hi]
    Wb, ab = grid.W[lo:hi], grid.alpha[lo:hi]      # a frozen row gets step size 0
    z = np.zeros((n, L, 1, Fp)) if trace is not None else None
    Kb = int(length[lo])
    if z is not None:   # the trace's decay at each step: gamma lambda, 0 where an episode starts
        zdecay = np.where(first_t[:Kb, lo:hi, None], 0.0, grid.decay[lo:hi])[..., None, None]   # (Kb, n, L, 1, 1)
        zflat = z.reshape(-1)                        # z[run, lambda, 0, s_k] is zflat[zpos[k, run, lambda]]
        zpos = ((np.arange(n) * L)[:, None] + np.arange(L)) * Fp + St[:Kb, lo:hi, None]
    end_steps = {int(k): np.flatnonzero(last_t[k, lo:hi][:min(live[k], hi) - lo])
                 for k in np.flatnonzero(last_t[:Kb, lo:hi].any(axis=1))}
    tmp = np.empty((n, L, A, Fp))
    wf, rows = wx.reshape(-1), grid.row[lo * G:hi * G]
    base = (np.arange(n) * (G * Fp))[:, None] + np.arange(G) * Fp       # flat position of wx[u, g, 0]
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(Kb):
            m = min(live[k], hi) - lo
            at = base[:m] + St[k, lo:lo + m, None]                  # (m, G): w[s] of every row
            ws = wf.take(at)
            ad = wf.take(base[:m] + S1t[k, lo:lo + m, None])       # in place: ab (r + discount w[s'] - w[s])
            ad *= Dt[k, lo:lo + m, None]
            ad += Rt[k, lo:lo + m, None]
            ad -= ws
            ad *= ab[:m]
            if z is None:
                ws += ad
                wf.put(at, ws)                  # one entry per row: at holds no index twice
            else:
                zm = z[:m]
                zm *= zdecay[k, :m]
                if trace == "replacing":
                    zflat[zpos[k, :m]] = 1.0
                else:
                    zflat[zpos[k, :m]] += 1.0
                # tmp = ad * z, one product per entry as np.multiply, by a faster loop (a zero
                # product comes out +0.0, which w + tmp cannot tell from -0.0 unless w is -0.0)
                np.einsum("ga,gs->gas", ad.reshape(m * L, A), zm.reshape(m * L, Fp),
                          out=tmp[:m].reshape(m * L, A, Fp))
                wx[:m] += tmp[:m].reshape(m, G, Fp)
            ends = end_steps.get(k)
            if ends is not None:
                Wb[ends, :, ended[k, lo + ends] + 1] = wx[ends, :, :F]
            if (k + 1) % check_every == 0:
                _freeze(monitor, wx, Wb, ab, current_episode(ended[:, lo:hi], length[lo:hi], k, E), rows)
        _freeze(monitor, wx, Wb, ab, current_episode(ended[:, lo:hi], length[lo:hi], T - 1, E), rows)


def _freeze(monitor, wx, Wb, ab, cur, rows):
    """The driver's divergence rule (``driver._check_episodes``) on a block ``wx (n, G, F + 1)``: a bad
    cell of run ``u`` goes back to the snapshot before its first bad episode snapshot among
    ``1 .. cur[u]`` (or to its current episode's start, snapshot ``cur[u]``), ``diverged_at`` that
    episode, and learns no more (step size 0; its terminal column cleared, which a NaN step may have
    hit). Policy "raise" raises there, for the lowest learner row (``rows``: of each cell, -1 on
    padding, which never diverges)."""
    n, G, Fp = wx.shape
    F = Fp - 1
    W = Wb.reshape(n * G, Wb.shape[2], F)
    bad = np.flatnonzero(monitor.bad_rows(wx[:, :, :F].reshape(n * G, F)) & monitor.alive)
    if monitor.policy == "raise":
        bad = bad[np.argsort(rows[bad], kind="stable")[:1]]
    for c in bad.tolist():
        u, g, now = c // G, c % G, int(cur[c // G])
        j = restore_point(monitor.bad_rows(W[c, 1:now + 1]))
        if monitor.policy == "raise":
            raise monitor.step_error(int(rows[c]), j - 1)
        monitor.diverged_at[c] = j - 1
        W[c, j:] = W[c, j - 1]
        wx[u, g, :F], wx[u, g, F], ab[u, g] = W[c, j - 1], 0.0, 0.0


def _accepts(inp):
    return index_reason(inp, visits_have_a_column=True)


def _run(inp, lam_key):
    stream, B = inp.stream, inp.n_rows
    w, W = initial_weights(inp.w0, B, stream.n_episodes, inp.n_columns)
    alpha = check_rate("alpha", inp.hyper["alpha"], B)
    decay = None if lam_key is None else inp.gamma * check_rate("lam", inp.hyper[lam_key], B, upper=1.0)
    trace = None if lam_key is None else inp.hyper.get("trace", "accumulating")
    return run_online_index(inp.method, stream, inp.rows, inp.columns, w, W, alpha, decay, trace, inp.gamma,
                            inp.on_divergence, inp.check_every)


def index_kernel(lam_key: str | None) -> Kernel:
    """The kernel of TD(0) (``lam_key`` None) or TD(lambda) (its lambda setting ``lam_key``)."""
    return Kernel("one-hot index", _accepts, lambda inp: _run(inp, lam_key), rows=True)
