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

from ..core.errors import DivergenceError, DivergenceMonitor
from ..core.returns import lambda_returns
from ..processes.sampling import Episodes

__all__ = ["LearnerOutput", "dot", "check_features", "check_episode_inputs", "td0_step", "td_lambda_step", "trace_td_step", "true_online_td_lambda_step",
           "td0", "td_lambda", "true_online_td_lambda", "lambda_return", "lambda_return_targets",
           "check_rate", "check_scalar"]


@dataclass
class LearnerOutput:
    """What every learner returns (episode and stream drivers alike).

    * ``weights (B, K, F)``: the parameters of V at each checkpoint. Episode drivers: ``K = E + 1``,
      before the first episode and after each; stream drivers: after ``checkpoints[k]`` transitions.
    * ``diverged_at (B,)``: -1 for a row that never diverged; else, in ``unit``, the episode index
      (0-based) during which it diverged (``unit="episodes"``) or the number of transitions after
      which it was found non-finite or too large (``unit="transitions"``). A diverged row is frozen
      at its last good weights and must be reported, never averaged.
    * ``extras``: method-specific arrays (RTD: ``omega``, ``beta_states``, ``vbeta``; path-dependent
      learners: ``probe_predictions (B, K, P, L)``, their prediction along each probe path).
    * ``checkpoints (K,)``: the episode or transition counts of the snapshots; ``unit`` names which.
    """

    weights: np.ndarray
    diverged_at: np.ndarray
    extras: dict = field(default_factory=dict)
    checkpoints: np.ndarray | None = None
    unit: str = "episodes"

    def __post_init__(self):
        if self.checkpoints is None:
            self.checkpoints = np.arange(self.weights.shape[1])

    @property
    def omegas(self):
        """RTD's emphasis weights at the checkpoints, ``extras["omega"]`` (None for other methods)."""
        return self.extras.get("omega")


def dot(w, x):
    """Row-wise dot product ``v_b = w_b . x_b`` of ``(B, F)`` arrays: the linear value ``V = theta . x``."""
    return np.einsum("bf,bf->b", w, x)


_dot = dot


def _numbers(name: str, value) -> np.ndarray:
    """``value`` as a float array; strings, None, booleans and non-numbers are one ``ValueError`` naming ``name``."""
    bad = value is None or isinstance(value, (str, bytes, bool, np.bool_))
    if not bad:
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError):
            bad = True
        else:
            bad = arr.dtype.kind not in "iuf"
    if bad:
        raise ValueError(f"{name} must be a number or an array of numbers, got {value!r:.60}")
    return arr.astype(np.float64)


def check_scalar(name: str, value, lo: float, hi: float | None = None) -> float:
    """A finite number in ``[lo, hi]``; one ``ValueError`` naming ``name`` otherwise."""
    arr = _numbers(name, value)
    if arr.ndim != 0 or not np.isfinite(arr) or arr < lo or (hi is not None and arr > hi):
        allowed = f"[{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
        raise ValueError(f"{name} must be a number in {allowed}, got {value!r:.60}")
    return float(arr)


def check_rate(name: str, value, batch: int, upper: float | None = None) -> np.ndarray:
    """Validate a step size / trace parameter (scalar or ``(batch,)``); return it as ``(batch,)``."""
    arr = _numbers(name, value)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != batch):
        raise ValueError(f"{name} must be a scalar or have shape ({batch},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0) or (upper is not None and np.any(arr > upper)):
        allowed = f"[0, {upper}]" if upper is not None else ">= 0"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return np.broadcast_to(arr, (batch,)).copy()


def check_features(name: str, phi, n_states: int) -> np.ndarray:
    """A finite ``(n_states + 1, F)`` feature table with ``F >= 1`` and a zero last row (terminal)."""
    arr = np.asarray(phi, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != n_states + 1 or arr.shape[1] < 1:
        raise ValueError(f"{name} must have shape (n_states + 1, F) = ({n_states + 1}, F) with F >= 1, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        rows = sorted(set(np.nonzero(~np.isfinite(arr))[0].tolist()))
        raise ValueError(f"{name} must be finite, got NaN or inf in rows {rows[:5]}")
    if np.any(arr[-1] != 0.0):
        raise ValueError(f"{name}'s last row (the terminal state) must be all zeros, got {arr[-1].tolist()[:5]}")
    return arr


def check_episode_inputs(episodes: Episodes, phi, w0, batch: int | None = None):
    """Validate an episode learner's inputs; return ``(phi, w (B, F), W (B, E + 1, F))`` with ``W[:, 0] = w``.

    ``B`` is the number of episode rows, or ``batch`` learner rows when given (``rows=`` learners)."""
    if not isinstance(episodes, Episodes):
        raise TypeError(f"episodes must be an Episodes batch, got {type(episodes).__name__}")
    phi = check_features("phi", phi, episodes.n_states)
    B, E, _ = episodes.shape
    B = B if batch is None else int(batch)
    F = phi.shape[1]
    w = np.asarray(w0, dtype=np.float64)
    if w.ndim > 1 or (w.ndim == 1 and w.shape != (F,)):
        raise ValueError(f"w0 must be a scalar or have shape ({F},), got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"w0 must be finite, got {w.tolist()}")
    w = np.broadcast_to(w, (B, F)).copy()
    W = np.empty((B, E + 1, F))
    W[:, 0] = w
    return phi, w, W


def _setup(episodes: Episodes, phi, w0, alpha, lam=None):
    phi, w0, W = check_episode_inputs(episodes, phi, w0)
    B = w0.shape[0]
    alpha = check_rate("alpha", alpha, B)
    lam = None if lam is None else check_rate("lam", lam, B, upper=1.0)
    return phi, w0, alpha, lam, W


def td0_step(w, x, r, discount, x_next, alpha, active):
    """Semi-gradient TD(0) (Sutton & Barto, section 9.3).

    ``delta = r + discount * w.x' - w.x``;  ``w <- w + alpha * delta * x`` on active rows.
    """
    delta = r + discount * _dot(w, x_next) - _dot(w, x)
    return np.where(active[:, None], w + (alpha * delta)[:, None] * x, w)


def td_lambda_step(w, z, x, r, discount, x_next, alpha, decay, active, replacing=False):
    """Online semi-gradient TD(lambda) with eligibility traces (Sutton & Barto, section 12.2).

    accumulating: ``z <- gamma lambda z + x``; replacing (binary features): ``z_i <- 1`` where
    ``x_i = 1``, else ``gamma lambda z_i``. Then ``w <- w + alpha * delta * z``. ``decay`` is
    ``gamma * lambda``. Returns ``(w, z)``.
    """
    if not replacing:
        return trace_td_step(w, z, x, r, discount, x_next, alpha, decay, None, active)
    z = np.where(x != 0.0, x, decay[:, None] * z)
    delta = r + discount * _dot(w, x_next) - _dot(w, x)
    return np.where(active[:, None], w + (alpha * delta)[:, None] * z, w), z


def trace_td_step(w, e, x, r, discount, x_next, alpha, decay, emphasis, active):
    """Linear TD with an accumulating trace of per-step decay and emphasis: the one update that
    TD(lambda) (Sutton & Barto, section 12.2), PTD and ETD(lambda) share (``rvf_tabular.learners.peers``).

    ``e_t = decay_t e_{t-1} + m_t x_t``; ``delta_t = r + discount w.x' - w.x``;
    ``w <- w + alpha delta_t e_t`` on active rows. ``decay``, ``alpha``: ``(B,)``; ``emphasis``
    ``m_t``: ``(B,)``, or None for ``m_t = 1`` (TD(lambda)). Returns ``(w, e)``.
    """
    e = decay[:, None] * e + (x if emphasis is None else emphasis[:, None] * x)
    delta = r + discount * _dot(w, x_next) - _dot(w, x)
    w_new = w + (alpha * delta)[:, None] * e
    return (w_new if active.all() else np.where(active[:, None], w_new, w)), e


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
    w_new = w + (alpha * (delta + v - v_old))[:, None] * z - (alpha * (v - v_old))[:, None] * x
    return np.where(active[:, None], w_new, w), z, v_next


def _episode_arrays(episodes: Episodes, e):
    """Episode ``e`` cut to its longest length ``L``: states ``(B, L + 1)``, rewards, discounts, mask."""
    L = int(episodes.lengths[:, e].max())
    return (episodes.states[:, e, : L + 1], episodes.rewards[:, e, :L], episodes.discounts[:, e, :L],
            episodes.mask[:, e, :L], L)


def _by_steps(name, episodes: Episodes, phi, w0, rows, on_divergence, gamma=None, **hyper) -> LearnerOutput:
    """A learner on feature vectors that are not one-hot: the one step driver
    (``learners.run_stream``) over each seed's episodes laid end to end, checkpoints per episode, the
    one divergence rule; ``rows`` selects the episode row of each learner row."""
    from .registry import run_stream   # here: the registry imports this module

    streams = episodes.as_streams()
    return run_stream(name, streams, np.asarray(phi, dtype=np.float64), gamma=gamma if gamma is not None else 1.0,
                      w0=w0, rows=rows, on_divergence=on_divergence, **hyper)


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


def one_hot_columns(phi: np.ndarray) -> np.ndarray | None:
    """For a one-hot feature table (every row but the last a unit vector, the last row zero), the
    column of each row's 1, with ``F`` for the terminal row; None for any other table."""
    nz = phi != 0.0
    count = nz.sum(axis=1)
    if count[-1] != 0 or np.any(count[:-1] != 1) or np.any(phi[nz] != 1.0):
        return None
    cols = np.argmax(nz, axis=1)
    cols[-1] = phi.shape[1]
    return cols


def _check_rows(rows, episodes: Episodes):
    """``rows``: the episode row of each learner row (None: one learner row per episode row)."""
    if rows is None:
        return None
    r = np.asarray(rows)
    if r.ndim != 1 or r.size == 0 or not np.issubdtype(r.dtype, np.integer) or r.min() < 0 \
            or r.max() >= episodes.shape[0]:
        raise ValueError(f"rows must be a non-empty 1-d integer array of episode rows in [0, {episodes.shape[0]}), "
                         f"got {rows!r:.60}")
    return r.astype(np.int64)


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


def _run_online_index(name, episodes: Episodes, rows, cols, w, W, alpha, decay, trace, on_divergence,
                      check_every=32, cache_floats=45_000):
    """TD(0) / TD(lambda) for one-hot features, by state index: ``V(s) = w[col(s)]`` (the kernel beside
    the one step driver, ``learners.run_stream``, which runs every other feature table).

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
    streams = episodes.as_streams()
    run = np.arange(episodes.shape[0]) if rows is None else rows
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
    Rt, Dt, first_t = streams.rewards[runs].T.copy(), streams.discounts[runs].T.copy(), streams.first[runs].T.copy()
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


def _index_setup(episodes, phi, w0, alpha, lam, rows):
    """Validated inputs of a learner with optional ``rows``; ``cols`` is None unless phi is one-hot."""
    rows = _check_rows(rows, episodes)
    phi, w, W = check_episode_inputs(episodes, phi, w0, None if rows is None else rows.size)
    B = w.shape[0]
    alpha = check_rate("alpha", alpha, B)
    lam = None if lam is None else check_rate("lam", lam, B, upper=1.0)
    return phi, w, W, alpha, lam, rows, one_hot_columns(phi)


def td0(episodes: Episodes, phi, w0=0.0, *, alpha, on_divergence="raise", rows=None) -> LearnerOutput:
    """TD(0) over every episode of the batch, online (one update per transition).

    ``rows`` (optional): the episode row of each learner row, e.g. ``np.tile(arange(seeds), n_alphas)``
    with per-row ``alpha``: a step-size sweep on shared episodes without copying them. One-hot
    features take an index-based path with the same floats.
    """
    if not isinstance(episodes, Episodes):
        raise TypeError(f"episodes must be an Episodes batch, got {type(episodes).__name__}")
    phi, w, W, alpha, _, rows, cols = _index_setup(episodes, phi, w0, alpha, None, rows)
    if cols is not None:
        return _run_online_index("td0", episodes, rows, cols, w, W, alpha, None, None, on_divergence)
    return _by_steps("td0", episodes, phi, w0, rows, on_divergence, alpha=alpha)


def td_lambda(episodes: Episodes, phi, w0=0.0, *, alpha, lam, gamma, trace="accumulating",
              on_divergence="raise", rows=None) -> LearnerOutput:
    """Online TD(lambda), accumulating or replacing traces; traces reset at every episode start.

    ``alpha``, ``lam`` scalars or one per learner row; ``rows`` as in ``td0`` (a grid of lambdas and
    step sizes in one batch on shared episodes). One-hot features take an index-based path
    (``_run_online_index``) with the same floats as ``td_lambda_step``.
    """
    if trace not in ("accumulating", "replacing"):
        raise ValueError(f"trace must be 'accumulating' or 'replacing', got {trace!r}")
    if not isinstance(episodes, Episodes):
        raise TypeError(f"episodes must be an Episodes batch, got {type(episodes).__name__}")
    phi, w, W, alpha, lam, rows, cols = _index_setup(episodes, phi, w0, alpha, lam, rows)
    if cols is not None:
        return _run_online_index("td_lambda", episodes, rows, cols, w, W, alpha, gamma * lam, trace, on_divergence)
    return _by_steps("td_lambda", episodes, phi, w0, rows, on_divergence, gamma=gamma, alpha=alpha, lam=lam,
                     trace=trace)


def true_online_td_lambda(episodes: Episodes, phi, w0=0.0, *, alpha, lam, gamma,
                          on_divergence="raise") -> LearnerOutput:
    """True online TD(lambda); ``z = 0`` and ``v_old = 0`` at every episode start (the one step
    driver, ``learners.run_stream``, over each seed's episodes laid end to end)."""
    phi, _, alpha, lam, _ = _setup(episodes, phi, w0, alpha, lam)
    return _by_steps("true_online_td_lambda", episodes, phi, w0, None, on_divergence, gamma=gamma, alpha=alpha,
                     lam=lam)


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
            S, R, D, M, L = _episode_arrays(episodes, e)
            X = phi[S]
            G = lambda_return_targets(w, X, R, D, lam)
            for t in range(L):
                w_new = w + (alpha * (G[:, t] - _dot(w, X[:, t])))[:, None] * X[:, t]
                w = np.where((M[:, t] & monitor.alive)[:, None], w_new, w)
            monitor.check(e, w, W[:, e])
            W[:, e + 1] = w
    return LearnerOutput(W, monitor.diverged_at)
