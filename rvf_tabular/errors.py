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

    ``policy="raise"`` raises ``DivergenceError`` at the first non-finite row; ``policy="mark"``
    records the episode at which each row diverged (``diverged_at``, -1 if never) and resets that
    row's state to zero so the other rows can finish without overflow noise. Marked rows must be
    reported by the caller, never averaged in.
    """

    def __init__(self, method: str, batch: int, policy: str = "raise"):
        if policy not in ("raise", "mark"):
            raise ValueError(f"on_divergence must be 'raise' or 'mark', got {policy!r}")
        self.method, self.policy = method, policy
        self.diverged_at = np.full(batch, -1, dtype=np.int64)

    def check(self, episode: int, *arrays: np.ndarray) -> None:
        """Check every row of ``arrays`` (leading axis = batch); zero diverged rows in place."""
        bad = np.zeros(self.diverged_at.shape[0], dtype=bool)
        for a in arrays:
            bad |= ~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)
        new = bad & (self.diverged_at < 0)
        if not new.any():
            return
        if self.policy == "raise":
            raise DivergenceError(self.method, int(np.flatnonzero(new)[0]), episode)
        self.diverged_at[new] = episode
        for a in arrays:
            a[bad] = 0.0
