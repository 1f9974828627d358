"""The classic TD learners over linear features, every row in lock-step.

The value estimate is linear, ``v(s) = w . x(s)``; tabular learning is the special case of one-hot
features of the observation (``TabularMDP.one_hot_features``). Each learner is a step function over
arrays (the update of its algorithm box, batch on the leading axis) and a step factory the driver
runs over a ``TransitionStream``; the offline lambda-return also has an episode kernel, and TD(0) /
TD(lambda) the one-hot index kernel of ``learners.index``.

Shapes: ``B`` batch rows, ``F`` features; ``alpha``, ``lam`` are ``(B,)`` arrays, one per row.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.checks import check_rate
from ..core.errors import DivergenceMonitor
from ..core.returns import lambda_returns
from .inputs import check_episode_inputs
from .output import LearnerOutput
from .registry import Kernel

__all__ = ["dot", "td0_step", "td_lambda_step", "trace_td_step", "true_online_td_lambda_step", "td0_steps",
           "td_lambda_steps", "true_online_steps", "lambda_return_targets", "lambda_return_update",
           "lambda_return_episodes", "lambda_return_steps", "LAMBDA_RETURN_KERNEL", "TRACES"]

TRACES = ("accumulating", "replacing")


def dot(w, x):
    """Row-wise dot product ``v_b = w_b . x_b`` of ``(B, F)`` arrays: the linear value ``V = theta . x``."""
    return np.einsum("bf,bf->b", w, x)


def td0_step(w, x, r, discount, x_next, alpha, active):
    """Semi-gradient TD(0) (Sutton & Barto, section 9.3).

    ``delta = r + discount * w.x' - w.x``;  ``w <- w + alpha * delta * x`` on active rows.
    """
    delta = r + discount * dot(w, x_next) - dot(w, x)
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
    delta = r + discount * dot(w, x_next) - dot(w, x)
    return np.where(active[:, None], w + (alpha * delta)[:, None] * z, w), z


def trace_td_step(w, e, x, r, discount, x_next, alpha, decay, emphasis, active):
    """Linear TD with an accumulating trace of per-step decay and emphasis: the one update that
    TD(lambda) (Sutton & Barto, section 12.2), PTD and ETD(lambda) share (``learners.traces``).

    ``e_t = decay_t e_{t-1} + m_t x_t``; ``delta_t = r + discount w.x' - w.x``;
    ``w <- w + alpha delta_t e_t`` on active rows. ``decay``, ``alpha``: ``(B,)``; ``emphasis``
    ``m_t``: ``(B,)``, or None for ``m_t = 1`` (TD(lambda)). Returns ``(w, e)``.
    """
    e = decay[:, None] * e + (x if emphasis is None else emphasis[:, None] * x)
    delta = r + discount * dot(w, x_next) - dot(w, x)
    w_new = w + (alpha * delta)[:, None] * e
    return (w_new if active.all() else np.where(active[:, None], w_new, w)), e


def true_online_td_lambda_step(w, z, v_old, x, r, discount, x_next, alpha, decay, active):
    """True online TD(lambda) with dutch traces (van Seijen et al. 2016; Sutton & Barto, section 12.5).

    ``v = w.x, v' = w.x', delta = r + discount v' - v``;
    ``z <- gamma lambda z + (1 - alpha gamma lambda z.x) x``;
    ``w <- w + alpha (delta + v - v_old) z - alpha (v - v_old) x``;  ``v_old <- v'``.
    Returns ``(w, z, v_old)``.
    """
    v, v_next = dot(w, x), dot(w, x_next)
    delta = r + discount * v_next - v
    z = decay[:, None] * z + (1.0 - alpha * decay * dot(z, x))[:, None] * x
    w_new = w + (alpha * (delta + v - v_old))[:, None] * z - (alpha * (v - v_old))[:, None] * x
    return np.where(active[:, None], w_new, w), z, v_next


# ---- step factories (the learners' general path) ---------------------------------------------------------
@dataclass
class TraceCarry:
    """The weights ``theta``, a trace ``z`` and true online TD's ``v_old``."""

    theta: np.ndarray
    z: np.ndarray | None = None
    v_old: np.ndarray | None = None


def td0_steps(hyper, B, gamma):
    """TD(0) (``td0_step``) as a step factory."""
    alpha = hyper["alpha"]

    def step(c, x, r, d, xn, start, active):
        c.theta = td0_step(c.theta, x, r, d, xn, alpha, active)
        return c
    return (lambda th, om: TraceCarry(th)), step


def td_lambda_steps(hyper, B, gamma):
    """TD(lambda) (``td_lambda_step``) as a step factory; the trace restarts with each episode."""
    alpha, decay = hyper["alpha"], gamma * hyper["lam"]
    replacing = hyper.get("trace", "accumulating") == "replacing"

    def step(c, x, r, d, xn, start, active):
        z = np.where(start[:, None], 0.0, c.z)
        c.theta, c.z = td_lambda_step(c.theta, z, x, r, d, xn, alpha, decay, active, replacing=replacing)
        return c
    return (lambda th, om: TraceCarry(th, z=np.zeros_like(th))), step


def true_online_steps(hyper, B, gamma):
    """True online TD(lambda) (``true_online_td_lambda_step``) as a step factory; ``z = 0`` and
    ``v_old = 0`` at every episode start."""
    alpha, decay = hyper["alpha"], gamma * hyper["lam"]

    def step(c, x, r, d, xn, start, active):
        z = np.where(start[:, None], 0.0, c.z)
        v_old = np.where(start, 0.0, c.v_old)
        c.theta, c.z, c.v_old = true_online_td_lambda_step(c.theta, z, v_old, x, r, d, xn, alpha, decay, active)
        return c
    return (lambda th, om: TraceCarry(th, z=np.zeros_like(th), v_old=np.zeros(B))), step


# ---- the offline lambda-return --------------------------------------------------------------------------------
def lambda_return_targets(w, X, R, D, lam):
    """``G^lambda_t`` for one episode batch with the weights ``w`` held fixed:
    ``lambda_returns(r, discount, w.x_{t+1}, lambda)`` (Sutton & Barto, eq. 12.3)."""
    v_next = np.einsum("btf,bf->bt", X[:, 1:], w)
    return lambda_returns(R, D, v_next, np.asarray(lam, dtype=np.float64).reshape(-1, 1))


def lambda_return_update(w, X, R, D, M, alpha, lam):
    """One episode of the offline lambda-return algorithm (Sutton & Barto, section 12.1, eq. 12.4):
    ``G^lambda_t`` with the weights of the episode's start, then ``w <- w + alpha (G^lambda_t - w.x_t) x_t``
    for ``t = 0 .. L - 1`` in order (the prediction uses the weights updated so far, as in the book;
    this is what its Figure 12.3 plots). ``X (B, L + 1, F)``, ``R, D, M (B, L)``."""
    G = lambda_return_targets(w, X, R, D, lam)
    for t in range(R.shape[1]):
        w_new = w + (alpha * (G[:, t] - dot(w, X[:, t])))[:, None] * X[:, t]
        w = np.where(M[:, t][:, None], w_new, w)
    return w


def lambda_return_episodes(episodes, phi, w0, alpha, lam, on_divergence="raise") -> LearnerOutput:
    """The episode kernel of the offline lambda-return: ``lambda_return_update`` for every row's
    episode ``e`` together, ``e = 0 .. E - 1``."""
    phi, w, W = check_episode_inputs(episodes, phi, w0)
    monitor = DivergenceMonitor("lambda_return", w.shape[0], on_divergence)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(episodes.shape[1]):
            L = int(episodes.lengths[:, e].max())
            X = phi[episodes.states[:, e, : L + 1]]
            M = episodes.mask[:, e, :L] & monitor.alive[:, None]
            w = lambda_return_update(w, X, episodes.rewards[:, e, :L], episodes.discounts[:, e, :L], M, alpha, lam)
            monitor.check(e, w, W[:, e])
            W[:, e + 1] = w
    return LearnerOutput(W, monitor.diverged_at)


@dataclass
class EpisodeCarry:
    """The weights and each row's transitions since its episode began (``steps``: per step
    ``(x, r, discount, x_next)`` of every row; ``begin[b]``: the index of row ``b``'s episode start)."""

    theta: np.ndarray
    steps: list
    begin: np.ndarray
    base: int = 0


def lambda_return_steps(hyper, B, gamma):
    """The offline lambda-return as a step factory (the general path of ``lambda_return_episodes``):
    each row keeps its episode's transitions, and the transition that ends it applies
    ``lambda_return_update`` to that row with the weights the episode began with: the kernel's floats."""
    alpha, lam = hyper["alpha"], hyper["lam"]

    def step(c, x, r, d, xn, start, active, end):
        now = c.base + len(c.steps)
        c.begin = np.where(start | ~active, now, c.begin)   # a frozen row keeps no history
        c.steps.append((x, r, d, xn))
        rows = np.flatnonzero(end & active)
        if rows.size:
            X, R, D, M = _episode_of(c, rows, now)
            c.theta = c.theta.copy()
            c.theta[rows] = lambda_return_update(c.theta[rows], X, R, D, M, alpha[rows], lam[rows])
            c.begin[rows] = now + 1
        _forget(c)
        return c
    return (lambda th, om: EpisodeCarry(th, [], np.zeros(B, dtype=np.int64))), step


def _episode_of(c: EpisodeCarry, rows, now):
    """The episode of each of ``rows`` ending at step ``now``, padded as the episode kernel pads it:
    ``X (R, L + 1, F)`` (zero after the end), ``R, D, M (R, L)``."""
    first = c.begin[rows] - c.base                              # where each row's episode starts in steps
    lengths = now + 1 - c.begin[rows]
    L, lo = int(lengths.max()), int(first.min())
    inside = np.arange(L) < lengths[:, None]
    k = np.where(inside, first[:, None] + np.arange(L) - lo, 0)  # (R, L) positions in steps[lo:]
    kept = c.steps[lo:]
    pick = (k, rows[:, None])
    x = np.stack([s[0] for s in kept])[pick]                     # (R, L, F)
    X = np.zeros((rows.size, L + 1, x.shape[2]))
    X[:, :L] = np.where(inside[..., None], x, 0.0)
    X[np.arange(rows.size), lengths] = c.steps[now - c.base][3][rows]   # x_{t+1} of the last step (0: terminal)
    R = np.where(inside, np.stack([s[1] for s in kept])[pick], 0.0)
    D = np.where(inside, np.stack([s[2] for s in kept])[pick], 0.0)
    return X, R, D, inside


def _forget(c: EpisodeCarry) -> None:
    """Drop the steps no row's open episode needs."""
    keep = int(c.begin.min()) - c.base
    if keep > 0:
        del c.steps[:keep]
        c.base += keep


def _lambda_return_accepts(inp):
    return None if inp.checkpoints is None else "it records per episode (checkpoints=None)"


def _lambda_return_run(inp) -> LearnerOutput:
    B = inp.n_rows
    alpha = check_rate("alpha", inp.hyper["alpha"], B)
    lam = check_rate("lam", inp.hyper["lam"], B, upper=1.0)
    return lambda_return_episodes(inp.episodes, inp.features, inp.w0, alpha, lam, inp.on_divergence)


#: the offline lambda-return's episode kernel: every row's episode ``e`` in one update
LAMBDA_RETURN_KERNEL = Kernel("episodes", _lambda_return_accepts, _lambda_return_run, layouts=("episodes",))
