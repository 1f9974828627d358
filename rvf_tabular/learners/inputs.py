"""What a learner runs on: one ``LearnerInput`` for its kernels and its step path alike."""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import Callable

import numpy as np

from ..core.checks import check_features
from ..core.errors import DEFAULT_POLICY
from ..processes.sampling import Episodes, Paths, TransitionStream

__all__ = ["LearnerInput", "one_hot_columns", "check_episode_inputs", "initial_weights"]


@dataclass
class LearnerInput:
    """What a learner runs on, for its kernels and its step path alike.

    ``episodes`` is the caller's ``Episodes`` batch (None for stream input); ``stream`` the same rows
    as a ``TransitionStream`` (episodes laid end to end). ``features``: a ``(n_states + 1, F)`` table,
    a callable of continuous states with ``n_features``, or None (per-visit features in the stream).
    ``hyper``: the learner's defaults updated by the given settings. ``rows``: the data row of each
    learner row (None: one learner row per data row); ``row_seeds``: the seed row of each learner
    row, for learners that draw random initial parameters from ``seed``. ``checkpoints``: None (before
    the first episode and after each) or transition counts. ``probe``: state paths along which a path
    learner reports its predictions (with ``mdp``, the process they are checked against);
    ``evaluation``: a callable giving a task's evaluation data, for learners that are scored on
    evaluation episodes of their own (the GRU on a task)."""

    method: str
    data: object
    features: object
    gamma: float
    hyper: dict
    rows: np.ndarray | None = None
    checkpoints: np.ndarray | None = None
    w0: object = 0.0
    on_divergence: str = DEFAULT_POLICY
    check_every: int = 16
    probe: Paths | None = None
    mdp: object = None
    seed: int = 0
    row_seeds: np.ndarray | None = None
    evaluation: Callable | None = None

    @property
    def episodes(self) -> Episodes | None:
        """The ``Episodes`` batch, if the data came as one."""
        return self.data if isinstance(self.data, Episodes) else None

    @cached_property
    def stream(self) -> TransitionStream:
        """The data as a ``TransitionStream``."""
        return self.data.as_streams() if isinstance(self.data, Episodes) else self.data

    @property
    def n_rows(self) -> int:
        """The number of learner rows."""
        return int(self.data.shape[0] if self.rows is None else self.rows.size)

    @cached_property
    def one_hot(self) -> np.ndarray | None:
        """The column of each state's 1 if ``features`` is a one-hot table (``one_hot_columns``), else None."""
        return one_hot_columns(self.features) if isinstance(self.features, np.ndarray) else None

    def selected(self) -> "LearnerInput":
        """The same input with ``rows`` made explicit: the data of each learner row, ``rows=None``
        and ``row_seeds`` the rows (a kernel that does not read shared rows gets this)."""
        if self.rows is None:
            return self
        return replace(self, data=self.data.select(self.rows), rows=None, row_seeds=self.seeds_of_rows())

    def seeds_of_rows(self) -> np.ndarray:
        """The seed row of each learner row: ``row_seeds``, else ``rows``, else ``0 .. B - 1``."""
        if self.row_seeds is not None:
            return self.row_seeds
        return self.rows if self.rows is not None else np.arange(self.n_rows)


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


def check_episode_inputs(episodes: Episodes, phi, w0):
    """Validate an episode kernel's inputs; return ``(phi, w (B, F), W (B, E + 1, F))`` with ``W[:, 0] = w``
    (``B`` episode rows)."""
    if not isinstance(episodes, Episodes):
        raise TypeError(f"episodes must be an Episodes batch, got {type(episodes).__name__}")
    phi = check_features("phi", phi, episodes.n_states)
    B, E, _ = episodes.shape
    return phi, *initial_weights(w0, B, E, phi.shape[1])


def initial_weights(w0, B: int, E: int, F: int):
    """``(w (B, F), W (B, E + 1, F))``: the initial weights ``w0`` (a finite scalar or ``(F,)``) of every
    row, and the history of an episode kernel with ``W[:, 0] = w``."""
    w = np.asarray(w0, dtype=np.float64)
    if w.ndim > 1 or (w.ndim == 1 and w.shape != (F,)):
        raise ValueError(f"w0 must be a scalar or have shape ({F},), got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"w0 must be finite, got {w.tolist()}")
    w = np.broadcast_to(w, (B, F)).copy()
    W = np.empty((B, E + 1, F))
    W[:, 0] = w
    return w, W
