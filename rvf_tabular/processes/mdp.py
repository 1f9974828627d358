"""Finite Markov reward processes under a fixed policy, with episodic termination and aliasing.

A process has ``n`` non-terminal states. ``P[s, s']`` is the probability of moving from ``s`` to the
non-terminal state ``s'``; a row may sum to less than one, and the rest, ``1 - sum_s' P[s, s']``, is
the probability of terminating from ``s``. ``R[s, s']`` is the reward on the move ``s -> s'`` and
``r_terminal[s]`` the reward on terminating from ``s``. The observation map ``obs[s]`` gives the
observation id an agent sees in ``s``; several states may share one (aliasing).

Index ``n`` stands for "terminal" wherever a state index is stored (see ``rvf_tabular.processes.sampling``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.returns import real_array

__all__ = ["TabularMDP"]

_ATOL = 1e-12


def _as_float_array(name: str, value, ndim: int) -> np.ndarray:
    """``value`` as a finite float64 array of ``ndim`` dimensions; a one-line TypeError for complex,
    string or other non-real entries (a complex value would otherwise lose its imaginary part)."""
    arr = real_array(name, value).copy()        # the MDP keeps its own copy
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-d array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise ValueError(f"{name} must be finite, got NaN or inf at index {bad}")
    return arr


def _real_scalar(name: str, value) -> float:
    """A real number (Python or NumPy scalar, or a 0-d real array) as a float; a one-line TypeError for a
    string, a bool, a complex number or an array."""
    arr = np.asarray(value) if isinstance(value, np.ndarray) else None
    if arr is not None and arr.ndim == 0:
        value = arr.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    return float(value)


@dataclass(frozen=True, eq=False)
class TabularMDP:
    """A fixed-policy Markov reward process with termination and an observation map.

    Args:
        P: ``(n, n)`` transition probabilities between non-terminal states; rows sum to at most 1.
        R: ``(n, n)`` reward of each non-terminal transition (default zeros).
        gamma: discount in [0, 1]; with ``gamma == 1`` the process must terminate with probability 1.
        start: ``(n,)`` start distribution (default: all mass on state 0).
        r_terminal: ``(n,)`` reward received on terminating from each state (default zeros).
        obs: ``(n,)`` observation id of each state (default ``arange(n)``: fully observed).
        n_obs: number of observation ids (default ``max(obs) + 1``).
        names: optional state names, for plots and messages.
    """

    P: np.ndarray
    gamma: float
    R: np.ndarray | None = None
    start: np.ndarray | None = None
    r_terminal: np.ndarray | None = None
    obs: np.ndarray | None = None
    n_obs: int | None = None
    names: tuple[str, ...] | None = field(default=None)

    def __post_init__(self) -> None:
        P = _as_float_array("P", self.P, 2)
        n = P.shape[0]
        if n == 0 or P.shape != (n, n):
            raise ValueError(f"P must be square (n, n) with n >= 1, got shape {P.shape}")
        if P.min() < 0.0 or P.max() > 1.0:
            raise ValueError(f"P must hold probabilities in [0, 1], got min {P.min()} max {P.max()}")
        row_sums = P.sum(axis=1)
        if row_sums.max() > 1.0 + 1e-9:
            bad = int(np.argmax(row_sums))
            raise ValueError(f"P rows must sum to at most 1, row {bad} sums to {row_sums[bad]}")
        gamma = _real_scalar("gamma", self.gamma)
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        R = np.zeros((n, n)) if self.R is None else _as_float_array("R", self.R, 2)
        if R.shape != (n, n):
            raise ValueError(f"R must have shape {(n, n)} like P, got {R.shape}")
        r_term = np.zeros(n) if self.r_terminal is None else _as_float_array("r_terminal", self.r_terminal, 1)
        if r_term.shape != (n,):
            raise ValueError(f"r_terminal must have shape {(n,)}, got {r_term.shape}")
        if self.start is None:
            start = np.zeros(n)
            start[0] = 1.0
        else:
            start = _as_float_array("start", self.start, 1)
        if start.shape != (n,):
            raise ValueError(f"start must have shape {(n,)}, got {start.shape}")
        if start.min() < 0.0 or abs(start.sum() - 1.0) > 1e-9:
            raise ValueError(f"start must be a probability vector (non-negative, sum 1), got {start}")
        if self.obs is None:
            obs = np.arange(n)
        else:
            obs = np.asarray(self.obs)
            if obs.shape != (n,) or not np.issubdtype(obs.dtype, np.integer):
                raise ValueError(f"obs must be an integer array of shape {(n,)}, got {obs.dtype} {obs.shape}")
        n_obs = int(obs.max()) + 1 if self.n_obs is None else int(self.n_obs)
        if obs.min() < 0 or obs.max() >= n_obs:
            raise ValueError(f"obs ids must be in [0, n_obs={n_obs}), got range [{obs.min()}, {obs.max()}]")
        if self.names is not None and len(self.names) != n:
            raise ValueError(f"names must have {n} entries, got {len(self.names)}")
        for key, value in dict(P=P, gamma=gamma, R=R, r_terminal=r_term, start=start,
                               obs=obs.astype(np.int64), n_obs=n_obs).items():
            object.__setattr__(self, key, value)
        for arr in (self.P, self.R, self.r_terminal, self.start, self.obs):
            arr.setflags(write=False)
        if gamma == 1.0 and not self._terminates_surely():
            raise ValueError("gamma = 1 needs a process that terminates with probability 1 from every "
                             "reachable state; this P has a closed set of non-terminal states")
        with np.errstate(over="ignore", invalid="ignore"):
            finite = bool(np.all(np.isfinite(self.expected_reward)) and np.all(np.isfinite(self.true_values())))
        if not finite:
            raise ValueError(f"R and r_terminal must keep the true values finite (a value bound: V solves "
                             f"(I - gamma P) V = rbar in float64), got max |R| = {np.abs(R).max():g}, "
                             f"max |r_terminal| = {np.abs(r_term).max():g}")

    # ---- derived quantities -------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def p_terminal(self) -> np.ndarray:
        """``(n,)`` probability of terminating from each state: ``1 - sum_s' P[s, s']``."""
        return np.clip(1.0 - self.P.sum(axis=1), 0.0, 1.0)

    @property
    def expected_reward(self) -> np.ndarray:
        """``(n,)`` expected one-step reward ``rbar(s) = sum_s' P[s,s'] R[s,s'] + p_term(s) r_term(s)``."""
        return (self.P * self.R).sum(axis=1) + self.p_terminal * self.r_terminal

    def _terminates_surely(self) -> bool:
        # Absorption is certain iff the spectral radius of P is < 1 (no closed non-terminal class).
        return bool(np.max(np.abs(np.linalg.eigvals(self.P))) < 1.0 - 1e-12)

    def true_values(self) -> np.ndarray:
        """Exact state values: the solution of ``(I - gamma P) V = rbar`` (the Bellman equation).

        Solved once per MDP (its arrays are read-only); each call returns a fresh copy."""
        kept = self.__dict__.get("_true_values")
        if kept is None:
            A = np.eye(self.n_states) - self.gamma * self.P
            try:
                kept = np.linalg.solve(A, self.expected_reward)
            except np.linalg.LinAlgError as exc:  # pragma: no cover - excluded by validation
                raise ValueError(f"I - gamma P is singular for gamma={self.gamma}") from exc
            self.__dict__["_true_values"] = kept   # a frozen dataclass: cache beside the fields
        return kept.copy()

    def visit_distribution(self) -> np.ndarray:
        """``(n,)`` expected visits per episode, ``start^T (I - P)^{-1}``, normalised to sum to one.

        For a process that does not terminate surely, the undiscounted visits are infinite; then the
        stationary distribution of the chain restricted to its non-terminal states is returned.
        """
        if self._terminates_surely():
            visits = np.linalg.solve((np.eye(self.n_states) - self.P).T, self.start)
        else:
            w, vecs = np.linalg.eig(self.P.T)
            visits = np.abs(np.real(vecs[:, np.argmin(np.abs(w - 1.0))]))
        return visits / visits.sum()

    def cumulative_transitions(self) -> np.ndarray:
        """``(n, n + 1)`` row-wise CDF over next states, with the terminal outcome as column ``n``."""
        full = np.concatenate([self.P, self.p_terminal[:, None]], axis=1)
        cdf = np.cumsum(full, axis=1)
        cdf[:, -1] = 1.0  # exact, so that a uniform draw in [0, 1) always lands somewhere
        return cdf

    def one_hot_features(self) -> np.ndarray:
        """``(n + 1, n_obs)`` one-hot features of each state's observation; row ``n`` (terminal) is 0."""
        phi = np.zeros((self.n_states + 1, self.n_obs))
        phi[np.arange(self.n_states), self.obs] = 1.0
        return phi

    def state_name(self, s: int) -> str:
        return self.names[s] if self.names is not None else f"s{s}"
