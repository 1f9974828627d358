"""The one-hot index kernel of TD(0) and TD(lambda): with one-hot features ``V(s) = w[col(s)]``, so an
update touches one weight (TD(0)) or the trace's block, by state index instead of feature vectors, with
the step path's floats (``td.td0_step``, ``td.td_lambda_step``; tested). A grid of step sizes and
lambdas on shared episodes (``rows``) runs as one batch, rows that share an episode and a lambda
sharing one trace (``trace_groups``)."""
from __future__ import annotations

import numpy as np

from ..core.checks import check_rate
from ..core.errors import DivergenceError, DivergenceMonitor
from ..processes.sampling import TransitionStream
from .inputs import initial_weights
from .output import LearnerOutput
from .registry import Kernel

__all__ = ["trace_groups", "run_online_index", "index_kernel"]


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


def run_online_index(name, streams: TransitionStream, rows, cols, w, W, alpha, decay, trace, on_divergence,
                     check_every=32, cache_floats=45_000):
    """TD(0) / TD(lambda) for one-hot features, by state index: ``V(s) = w[col(s)]`` (the kernel beside
    the step path, ``driver.drive_steps``, which runs every other feature table).

    Same updates and the same floats as the feature-vector steps (``td0_step``, ``td_lambda_step``):
    ``delta = r + discount w[s'] - w[s]``; TD(0): ``w[s] += alpha delta``; TD(lambda):
    ``z <- gamma lambda z``, then ``z[s] += 1`` (accumulating) or ``z[s] = 1`` (replacing), and
    ``w <- w + alpha delta z``. Learner row ``b`` reads episode row ``rows[b]``, so a grid of step
    sizes and lambdas runs on shared episodes without copying them. ``trace`` is None for TD(0).

    Rows are laid out by ``trace_groups``: rows sharing an episode row and a lambda share one trace,
    so the trace costs one update per lambda, not per (lambda, alpha). Episode rows are processed
    longest stream first, in blocks small enough (``cache_floats`` weights) to stay in cache; rows
    are independent, so this changes no number, and step ``k`` touches only the episode rows whose
    stream is longer than ``k``, so finished ones cost nothing.
    """
    run = np.arange(streams.shape[0]) if rows is None else rows
    B, F = w.shape
    Fp, E1 = F + 1, W.shape[1]                                # column F: the terminal state, always 0
    runs, slot, L, A = trace_groups(run, decay)
    G = L * A
    length = streams.valid.sum(axis=1)[runs]
    by_len = np.argsort(-length, kind="stable")               # processing order of the episode rows
    runs, length = runs[by_len], length[by_len]
    U = runs.size
    pos = np.empty(U, dtype=np.int64)
    pos[by_len] = np.arange(U)
    cell = pos[slot // G] * G + slot % G                       # learner row -> (sorted run, group) cell
    a_grid, d_grid, w_grid = np.zeros(U * G), np.zeros(U * G), np.zeros((U * G, F))
    a_grid[cell], w_grid[cell] = alpha, w
    if decay is not None:
        d_grid[cell] = decay
    a_grid, d_grid = a_grid.reshape(U, G), d_grid.reshape(U, L, A)[:, :, 0]
    w_grid = w_grid.reshape(U, G, F)
    W_grid = np.zeros((U, G, E1, F))
    W_grid.reshape(U * G, E1, F)[cell] = W
    St, S1t = cols[streams.states[runs]].T.copy(), cols[streams.next_states[runs]].T.copy()   # (K, U)
    Rt, Dt, first_t = streams.rewards[runs].T.copy(), streams.discounts[runs].T.copy(), streams.starts[runs].T.copy()
    last_t, ep_t = streams.last[runs].T.copy(), streams.episode[runs].T.copy()
    live = np.searchsorted(-length, -np.arange(int(length[0]) if U else 0), side="right")   # runs with length > k
    diverged = np.full(U * G, -1, dtype=np.int64)
    block = max(1, cache_floats // (G * Fp))
    try:
        for lo in range(0, U, block):
            hi = min(U, lo + block)
            n, sl = hi - lo, slice(lo, hi)
            monitor = DivergenceMonitor(name, n * G, on_divergence)
            wx = np.zeros((n, G, Fp))                  # (run, (lambda, alpha), state): states innermost
            wx[:, :, :F] = w_grid[sl]
            Wb, ab = W_grid[sl], a_grid[sl]              # a frozen row gets step size 0
            z = np.zeros((n, L, 1, Fp)) if trace is not None else None
            Kb = int(length[lo])
            if z is not None:   # the trace's decay at each step: gamma lambda, 0 where an episode starts
                zdecay = np.where(first_t[:Kb, lo:hi, None], 0.0, d_grid[lo:hi])[..., None, None]   # (Kb, n, L, 1, 1)
                zflat = z.reshape(-1)                    # z[run, lambda, 0, s_k] is zflat[zpos[k, run, lambda]]
                zpos = ((np.arange(n) * L)[:, None] + np.arange(L)) * Fp + St[:Kb, lo:hi, None]
            end_steps = {int(k): np.flatnonzero(last_t[k, lo:hi][:min(live[k], hi) - lo])
                         for k in np.flatnonzero(last_t[:Kb, lo:hi].any(axis=1))}
            tmp = np.empty((n, L, A, Fp))
            ar = np.arange(n)
            with np.errstate(over="ignore", invalid="ignore"):
                for k in range(Kb):
                    m = min(live[k], hi) - lo
                    a, s, s1 = ar[:m], St[k, lo:lo + m], S1t[k, lo:lo + m]
                    ad = wx[a, :, s1]                   # in place: ab (r + discount w[s'] - w[s])
                    ad *= Dt[k, lo:lo + m, None]
                    ad += Rt[k, lo:lo + m, None]
                    ad -= wx[a, :, s]
                    ad *= ab[:m]
                    if z is None:
                        wx[a, :, s] += ad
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
                        Wb[ends, :, ep_t[k, lo + ends] + 1] = wx[ends, :, :F]
                    if (k + 1) % check_every == 0 or k + 1 == Kb:
                        wr = wx[:, :, :F].reshape(n * G, F)
                        frozen = _check_divergence(monitor, wr, Wb.reshape(n * G, E1, F),
                                                   lambda r: ep_t[k, lo + r // G])
                        if frozen.size:
                            wx[frozen // G, frozen % G, :F] = wr[frozen]
                            ab[frozen // G, frozen % G] = 0.0
            diverged[lo * G:hi * G] = monitor.diverged_at
    except DivergenceError as exc:                            # name the learner row, not the grid cell
        raise DivergenceError(exc.method, int(np.flatnonzero(cell == lo * G + exc.seed)[0]), exc.episode) from None
    W[...] = W_grid.reshape(U * G, E1, F)[cell]
    return LearnerOutput(W, diverged[cell])


def _check_divergence(monitor, w, W, episode_now):
    """Check ``w`` (rows x weights); ``episode_now(rows)`` gives the rows' current episodes.

    A bad row (policy "mark") is restored in ``w`` to its last finite weights, and its history in ``W``
    keeps them from the episode it diverged in; returns the rows so frozen, which the caller stops
    updating."""
    bad = monitor.bad_rows(w)                       # non-finite, or beyond the monitor's bound
    if not bad.any():
        return np.empty(0, dtype=np.int64)
    rows = np.flatnonzero(bad)
    # The episode in which each bad row diverged: its first bad snapshot, or the current one.
    E1 = W.shape[1]
    finite_snap = ~monitor.bad_rows(W[rows].reshape(-1, W.shape[2])).reshape(rows.size, E1)  # (rows, E + 1)
    first_bad = np.where(finite_snap.all(axis=1), episode_now(rows) + 1, np.argmin(finite_snap, axis=1))
    episodes = first_bad - 1
    monitor.check_rows(rows, episodes, w, W[rows, episodes])
    for b, e in zip(rows, episodes):
        W[b, e + 1:] = W[b, e]
    return rows


def _accepts(inp):
    if inp.one_hot is None:
        return "its features are not a one-hot table"
    if inp.stream.x is not None or inp.stream.discounts is None:
        return "it needs a stream of state indices with stored discounts"
    if inp.checkpoints is not None:
        return "it records per episode (checkpoints=None)"
    return None


def _run(inp, lam_key):
    stream, B = inp.stream, inp.n_rows
    cols = inp.one_hot
    w, W = initial_weights(inp.w0, B, stream.n_episodes, inp.features.shape[1])
    alpha = check_rate("alpha", inp.hyper["alpha"], B)
    decay = None if lam_key is None else inp.gamma * check_rate("lam", inp.hyper[lam_key], B, upper=1.0)
    trace = None if lam_key is None else inp.hyper.get("trace", "accumulating")
    return run_online_index(inp.method, stream, inp.rows, cols, w, W, alpha, decay, trace, inp.on_divergence)


def index_kernel(lam_key: str | None) -> Kernel:
    """The kernel of TD(0) (``lam_key`` None) or TD(lambda) (its lambda setting ``lam_key``)."""
    return Kernel("one-hot index", _accepts, lambda inp: _run(inp, lam_key), rows=True)
