"""Errors shared by the learners, and the one rule for when a learner has diverged.

A row of a batch has diverged when any of its numbers is non-finite or larger in absolute value than
a *bound*. The bound comes from the rewards: no value of a policy can exceed
``R_max sum_{t < H} gamma^t`` (``R_max / (1 - gamma)`` when discounted), so a learner whose
estimates go ``DIVERGENCE_FACTOR`` times beyond it is blowing up, even while its numbers are still
finite (``value_bound``). Without a bound only non-finite numbers count.

This is the one rule of every driver (the step path of ``learners.run``, the kernels of ``index``,
``td``, ``rtd``, ``gru``, and whatever a user registers through them). A driver builds its
``DivergenceMonitor`` itself; the front end, which knows the rewards, sets the one bound for every
monitor built inside ``with divergence_bound(b): ...`` (a context variable, so nested or concurrent
runs do not see each other's bound): ``evaluate`` uses ``value_bound`` of the MDP (the longest
sampled episode as the horizon when gamma is 1), the tasks with noisy observations their
``divergence_bound``, CartPole ``value_bound(1, gamma)``. ``beyond_bound`` applies the same rule after
the fact to a recorded weight history.

The one default policy is ``DEFAULT_POLICY = "raise"`` (a ``DivergenceError`` naming method, seed and
episode); sweeps and searches pass ``on_divergence="mark"`` (the row is frozen at its last good
parameters and reported as diverged, never averaged).
"""
from __future__ import annotations

import contextlib
import contextvars
import math

import numpy as np

__all__ = ["DIVERGENCE_FACTOR", "DEFAULT_POLICY", "POLICIES", "check_policy", "DivergenceError", "DivergenceMonitor", "value_bound", "divergence_bound",
           "current_bound", "beyond_bound", "restore_point"]

DIVERGENCE_FACTOR = 10.0
POLICIES = ("raise", "mark")
DEFAULT_POLICY = "raise"


def check_policy(policy) -> str:
    """``policy`` if it is one of ``POLICIES``; ``ValueError`` naming ``on_divergence`` otherwise."""
    if not isinstance(policy, str) or policy not in POLICIES:
        raise ValueError(f"on_divergence must be 'raise' or 'mark', got {policy!r}")
    return policy
_BOUND = contextvars.ContextVar("divergence_bound", default=math.inf)


class DivergenceError(RuntimeError):
    """A learner's estimates became non-finite or too large. Names the method, the seed and the episode."""

    def __init__(self, method: str, seed: int, episode: int, detail: str = ""):
        self.method, self.seed, self.episode = method, int(seed), int(episode)
        msg = f"{method} diverged (non-finite values) for seed {self.seed} in episode {self.episode}"
        super().__init__(msg + (f": {detail}" if detail else "; try a smaller learning rate"))
        self.detail = detail

    def __reduce__(self):
        """Pickled by its constructor's arguments, so a worker process can send it back."""
        return (type(self), (self.method, self.seed, self.episode, self.detail))


def value_bound(r_max: float, gamma: float, *, horizon: int | None = None,
                factor: float = DIVERGENCE_FACTOR) -> float:
    """``factor * r_max * sum_{t < H} gamma^t``: ``factor`` times the largest ``|V|`` the rewards allow.

    ``r_max`` is the largest absolute reward, ``H`` the longest episode (``horizon``; None for no
    limit, which needs ``gamma < 1``): ``r_max (1 - gamma^H) / (1 - gamma)``, or ``r_max H`` at gamma 1.
    """
    r_max, gamma = float(r_max), float(gamma)
    if not (math.isfinite(r_max) and r_max >= 0.0):
        raise ValueError(f"r_max must be a finite number >= 0, got {r_max!r}")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
    if not (math.isfinite(float(factor)) and factor >= 1.0):
        raise ValueError(f"factor must be a finite number >= 1, got {factor!r}")
    if horizon is None:
        if gamma == 1.0:
            raise ValueError("value_bound needs a horizon (longest episode) when gamma is 1")
        total = 1.0 / (1.0 - gamma)
    else:
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer or None, got {horizon!r}")
        total = float(horizon) if gamma == 1.0 else (1.0 - gamma ** int(horizon)) / (1.0 - gamma)
    return float(factor) * r_max * total


def _check_bound(bound) -> float:
    b = float(bound)
    if not b > 0.0:  # also rejects NaN
        raise ValueError(f"bound must be a number > 0 (math.inf for none), got {bound!r}")
    return b


@contextlib.contextmanager
def divergence_bound(bound: float):
    """Within the block, every ``DivergenceMonitor`` built without an explicit bound uses ``bound``."""
    token = _BOUND.set(_check_bound(bound))
    try:
        yield
    finally:
        _BOUND.reset(token)


def current_bound() -> float:
    """The bound new monitors get (``math.inf`` outside any ``divergence_bound`` block)."""
    return _BOUND.get()


def _bad(flat: np.ndarray, bound: float) -> np.ndarray:
    """``(rows,)`` True where a row of ``flat (rows, n)`` has a non-finite entry or one above ``bound``."""
    peak = np.abs(flat).max(initial=0.0)                                # NaN if any entry is NaN
    if peak <= bound and peak < np.inf:                                  # the common case: no bad row
        return np.zeros(flat.shape[0], dtype=bool)
    return ~(np.isfinite(flat) & (np.abs(flat) <= bound)).all(axis=1)   # inf is caught with bound = inf too


def beyond_bound(weights: np.ndarray, diverged_at: np.ndarray, bound: float | None = None) -> np.ndarray:
    """``diverged_at`` of a recorded history with the bound applied after the fact.

    ``weights (B, E + 1, ...)`` holds each row's parameters before the first episode and after each
    one; a row whose snapshot ``k`` is non-finite or above ``bound`` (default ``current_bound()``)
    diverged in episode ``k - 1``, unless ``diverged_at (B,)`` already says earlier. Returns a new array.
    """
    bound = current_bound() if bound is None else _check_bound(bound)
    W = np.asarray(weights)
    B, K = W.shape[:2]
    bad = _bad(W.reshape(B * K, -1), bound).reshape(B, K)
    first = np.where(bad.any(axis=1), np.maximum(np.argmax(bad, axis=1) - 1, 0), -1)
    old = np.asarray(diverged_at, dtype=np.int64)
    return np.where((old >= 0) & ((first < 0) | (old <= first)), old, first)


def restore_point(bad_snapshots) -> int:
    """The step path's rule for a row found bad at a check: of its episode snapshots ``1 .. n`` (flags
    ``bad_snapshots (n,)``, ``n`` its current episode), the first bad one, or ``n + 1`` if none; the row
    goes back to the snapshot before it and ``diverged_at`` is that snapshot's episode."""
    return int(np.argmax(bad_snapshots)) + 1 if bad_snapshots.any() else bad_snapshots.size + 1


class DivergenceMonitor:
    """Tracks which batch rows have diverged, episode by episode.

    A row diverges when its state has a non-finite entry or one larger than ``bound`` in absolute
    value (default: ``current_bound()``, set by ``divergence_bound``; ``math.inf`` means
    non-finite only). ``policy="raise"`` raises ``DivergenceError`` at the first such row.
    ``policy="mark"`` records the episode at which each row diverged (``diverged_at``, -1 if never),
    restores that row to its last good state and freezes it (``alive`` is False from then on), so the
    other rows finish undisturbed. Marked rows must be reported by the caller, never averaged in.
    """

    def __init__(self, method: str, batch: int, policy: str = DEFAULT_POLICY, bound: float | None = None):
        self.method, self.policy = method, check_policy(policy)
        self.bound = current_bound() if bound is None else _check_bound(bound)
        self.diverged_at = np.full(batch, -1, dtype=np.int64)

    @property
    def alive(self) -> np.ndarray:
        """``(batch,)`` True for rows that have not diverged."""
        return self.diverged_at < 0

    def bad_rows(self, state: np.ndarray, finite_only: int = 0) -> np.ndarray:
        """``(rows,)`` True where a row of ``state`` (leading axis = rows) is non-finite or above the
        bound; its last ``finite_only`` entries need only be finite (parameters that are not values,
        such as RTD's omega: a large omega saturates beta, it does not blow up a value)."""
        state = np.asarray(state)
        flat = state.reshape(state.shape[0], math.prod(state.shape[1:]))
        if finite_only == 0:
            return _bad(flat, self.bound)
        k = flat.shape[1] - finite_only
        return _bad(flat[:, :k], self.bound) | ~np.isfinite(flat[:, k:]).all(axis=1)

    def step_error(self, row, episode) -> DivergenceError:
        """The error of the step path's rule (``learners.driver``) and of the kernels that follow it:
        learner row ``row`` diverged in ``episode``, the bound named in the message."""
        return DivergenceError(self.method, row, episode, f"values non-finite or above the bound {self.bound:g}; "
                                                          "try a smaller learning rate")

    def _error(self, seed, episode):
        detail = "" if math.isinf(self.bound) else \
            f"values non-finite or above the bound {self.bound:g}; try a smaller learning rate"
        return DivergenceError(self.method, seed, episode, detail)

    def check(self, episode: int, state: np.ndarray, last_finite: np.ndarray, finite_only: int = 0) -> None:
        """Check every row of ``state`` (leading axis = batch) after ``episode`` (``finite_only`` as in
        ``bad_rows``); with policy "mark", diverged rows are overwritten in place with ``last_finite``."""
        bad = self.bad_rows(state, finite_only)
        if not bad.any():
            return
        if self.policy == "raise":
            raise self._error(int(np.flatnonzero(bad)[0]), episode)
        self.diverged_at[bad & self.alive] = episode
        state[bad] = last_finite[bad]

    def check_rows(self, rows: np.ndarray, episodes: np.ndarray, state: np.ndarray,
                   last_finite: np.ndarray) -> None:
        """As ``check``, for the batch ``rows`` that just finished their episode ``episodes[i]``;
        ``last_finite[i]`` is row ``rows[i]``'s state before that episode."""
        bad = self.bad_rows(state[rows])
        if not bad.any():
            return
        if self.policy == "raise":
            raise self._error(int(rows[bad][0]), int(episodes[bad][0]))
        new = bad & self.alive[rows]
        self.diverged_at[rows[new]] = episodes[new]
        state[rows[bad]] = last_finite[bad]
