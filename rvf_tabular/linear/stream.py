"""A batch of transition streams: ``B`` samples of ``T`` consecutive transitions, episodes back to back.

A stream is what an online learner sees: transition ``t`` of sample ``b`` is
``(s_t, r_{t+1}, s_{t+1}, terminated_t)``; when ``terminated_t`` the next transition starts a new
episode (``starts[b, t + 1]``) from a fresh start state. The last episode of a stream is cut at ``T``
without being terminated. ``valid`` is False only on padding at the end of a stream (tabular
episodes of unequal total length); CartPole streams are all valid.

``rvf_tabular.sampling.TransitionStreams`` is the same layout for tabular state indices with stored
discounts; this one carries continuous states (the features are computed from them chunk by chunk)
and termination flags, the discount being ``gamma`` or 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sampling import Episodes

__all__ = ["TransitionStream", "stream_from_episodes"]


@dataclass(frozen=True)
class TransitionStream:
    """``B`` streams of ``T`` transitions; state arrays carry a trailing state dimension ``d``.

    * ``states[b, t]``: ``s_t`` (``(B, T, d)``); ``next_states[b, t]``: ``s_{t+1}`` (the terminal
      state itself when ``terminated[b, t]``; learners give it zero features);
    * ``rewards[b, t]``: ``r_{t+1}``; ``terminated[b, t]``: ``s_{t+1}`` is terminal;
    * ``starts[b, t]``: ``s_t`` is the first state of an episode (``starts[:, 0]`` is True);
    * ``valid[b, t]``: a real transition (False on end padding).
    """

    states: np.ndarray       # (B, T, d)
    next_states: np.ndarray  # (B, T, d)
    rewards: np.ndarray      # (B, T) float64
    terminated: np.ndarray   # (B, T) bool
    starts: np.ndarray       # (B, T) bool
    valid: np.ndarray        # (B, T) bool

    @property
    def shape(self) -> tuple[int, int]:
        """``(samples, transitions)``."""
        return self.rewards.shape

    def episode_index(self) -> np.ndarray:
        """``(B, T)`` index of the episode each transition belongs to (0 for the first)."""
        return np.cumsum(self.starts, axis=1) - 1

    def episode_ends(self) -> list[np.ndarray]:
        """For each sample, the number of transitions processed when each terminated episode ends."""
        return [np.flatnonzero(self.terminated[b] & self.valid[b]) + 1 for b in range(self.shape[0])]


def stream_from_episodes(episodes: Episodes) -> TransitionStream:
    """A tabular ``Episodes`` batch as a ``TransitionStream`` of state indices (``d = 1``).

    Built from ``Episodes.as_streams()`` (each seed's episodes end to end, padded at the end with
    ``valid`` False); the terminal state keeps the tabular index ``n``. Used to check that the stream
    learners reduce to the tabular drivers of ``rvf_tabular.td`` under one-hot features.
    """
    if not isinstance(episodes, Episodes):
        raise TypeError(f"episodes must be an Episodes batch, got {type(episodes).__name__}")
    s = episodes.as_streams()
    n = episodes.n_states
    return TransitionStream(states=s.states[..., None].astype(np.float64),
                            next_states=s.next_states[..., None].astype(np.float64),
                            rewards=s.rewards, terminated=s.valid & (s.next_states == n),
                            starts=s.first & s.valid, valid=s.valid)
