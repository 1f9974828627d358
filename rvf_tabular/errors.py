"""Errors shared by the learners."""
from __future__ import annotations

import numpy as np


class DivergenceError(RuntimeError):
    """A learner's estimates became non-finite. Names the method, the seed and the episode."""

    def __init__(self, method: str, seed: int, episode: int, detail: str = ""):
        self.method, self.seed, self.episode = method, int(seed), int(episode)
        msg = f"{method} diverged (non-finite values) for seed {self.seed} in episode {self.episode}"
        super().__init__(msg + (f": {detail}" if detail else "; try a smaller learning rate"))


class DivergenceMonitor:
    """Tracks which batch rows have diverged, episode by episode.

    ``policy="raise"`` raises ``DivergenceError`` at the first non-finite row. ``policy="mark"``
    records the episode at which each row diverged (``diverged_at``, -1 if never), restores that
    row to its last finite state and freezes it (``alive`` is False from then on), so the other rows
    finish undisturbed. Marked rows must be reported by the caller, never averaged in.
    """

    def __init__(self, method: str, batch: int, policy: str = "raise"):
        if policy not in ("raise", "mark"):
            raise ValueError(f"on_divergence must be 'raise' or 'mark', got {policy!r}")
        self.method, self.policy = method, policy
        self.diverged_at = np.full(batch, -1, dtype=np.int64)

    @property
    def alive(self) -> np.ndarray:
        """``(batch,)`` True for rows that have not diverged."""
        return self.diverged_at < 0

    def check(self, episode: int, state: np.ndarray, last_finite: np.ndarray) -> None:
        """Check every row of ``state`` (leading axis = batch) after ``episode``; with policy "mark",
        diverged rows are overwritten in place with ``last_finite``."""
        bad = ~np.isfinite(state.reshape(state.shape[0], -1)).all(axis=1)
        if not bad.any():
            return
        if self.policy == "raise":
            raise DivergenceError(self.method, int(np.flatnonzero(bad)[0]), episode)
        self.diverged_at[bad & self.alive] = episode
        state[bad] = last_finite[bad]

    def check_rows(self, rows: np.ndarray, episodes: np.ndarray, state: np.ndarray,
                   last_finite: np.ndarray) -> None:
        """As ``check``, for the batch ``rows`` that just finished their episode ``episodes[i]``;
        ``last_finite[i]`` is row ``rows[i]``'s state before that episode."""
        bad = ~np.isfinite(state[rows].reshape(rows.shape[0], -1)).all(axis=1)
        if not bad.any():
            return
        if self.policy == "raise":
            raise DivergenceError(self.method, int(rows[bad][0]), int(episodes[bad][0]))
        new = bad & self.alive[rows]
        self.diverged_at[rows[new]] = episodes[new]
        state[rows[bad]] = last_finite[bad]
