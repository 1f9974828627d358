"""What a learner runs on: one ``LearnerInput`` for its kernels and its step path alike."""
from __future__ import annotations

import weakref
from collections import OrderedDict
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Callable

import numpy as np

from ..core.checks import check_features
from ..core.errors import DEFAULT_POLICY
from ..processes.sampling import Episodes, Paths, TransitionStream

__all__ = ["LearnerInput", "one_hot_columns", "visit_columns", "holds_negative_zero", "index_reason",
           "check_episode_inputs", "initial_weights"]

_BLOCK = 256   # steps of every row compared at a time (visit_columns)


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

    @cached_property
    def columns(self) -> np.ndarray | None:
        """The column of each state ``(n_states + 1,)`` where the features are one-hot: of a one-hot
        table (``one_hot``, on a stream without per-visit features) or of per-visit features one-hot of
        the state (``visit_columns``); None otherwise (the general path says why an input is wrong)."""
        stream, table = self.stream, self.features
        if table is None:
            return visit_columns(stream)
        if stream.x is not None or stream.n_states is None or not isinstance(table, np.ndarray) \
                or table.ndim != 2 or table.shape[0] != stream.n_states + 1:
            return None
        return self.one_hot

    @property
    def n_columns(self) -> int:
        """``F`` of a feature table or of the stream's per-visit features."""
        return self.features.shape[1] if isinstance(self.features, np.ndarray) else int(self.stream.n_features)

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


def visit_columns(stream) -> np.ndarray | None:
    """For a stream whose per-visit features are one-hot of the state (``x_t = 1_{col(s_t)}``, and
    ``x'_t = 1_{col(s'_t)}``, a zero vector counting as column ``F``), the column of each state
    ``(n_states + 1,)`` (``F`` for a state never visited); None for any other stream (noisy features, a
    feature that is not 0 or 1, two columns for one state). The answer for the last few streams is
    kept (a stream is not changed once built)."""
    if stream.x is None or stream.n_states is None:
        return None
    kept = _SEEN.get(id(stream))
    if kept is not None and kept[0]() is stream:
        return kept[1]
    cols = _visit_columns(stream)
    _SEEN[id(stream)] = (weakref.ref(stream), cols)
    while len(_SEEN) > 8:
        _SEEN.popitem(last=False)
    return cols


_SEEN: OrderedDict = OrderedDict()   # id(stream) -> (weakref(stream), visit_columns(stream))


def _visit_columns(stream):
    """``visit_columns``: each state's column read at one of its visits, then every visit checked
    against it, a block of steps at a time (a noisy stream fails at its first noisy visit read)."""
    (_, K), F = stream.shape, stream.x.shape[2]
    cols = np.full(stream.n_states + 1, F, dtype=np.int64)
    pairs = ((stream.x, stream.states), (stream.x_next, stream.next_states))
    for x, s in pairs:
        at = np.full(stream.n_states + 1, -1, dtype=np.int64)
        at[s.reshape(-1)] = np.arange(s.size)             # one visit of each state that occurs
        seen = np.flatnonzero(at >= 0)
        c = _columns(x[at[seen] // K, at[seen] % K], F)
        if c is None:
            return None
        cols[seen] = c
    one_hot = np.eye(F + 1)[:, :F]                        # row F: the zero vector
    for lo in range(0, K, _BLOCK):
        if not all(np.array_equal(x[:, lo:lo + _BLOCK], one_hot[cols[s[:, lo:lo + _BLOCK]]]) for x, s in pairs):
            return None
    return cols


def _columns(x, F) -> np.ndarray | None:
    """The column of each row's one 1 in ``x (n, F)`` (``F`` for a zero row), or None."""
    nz = x != 0.0
    count = nz.sum(axis=1)
    if count.max(initial=0) > 1 or not np.all(x[nz] == 1.0):
        return None
    return np.where(count == 1, nz.argmax(axis=1), F)


def holds_negative_zero(a) -> bool:
    """Whether ``a`` holds -0.0 (an index kernel declines it: the dense update's ``+ 0`` would make it
    +0.0, the index update leaves it as it is)."""
    a = np.asarray(a, dtype=np.float64)
    return bool(np.any(np.signbit(a) & (a == 0.0)))


def index_reason(inp: LearnerInput, visits_have_a_column: bool = False) -> str | None:
    """Why a one-hot index kernel cannot run ``inp``, or None: it records per episode, reads state
    indices and one-hot features (``LearnerInput.columns``), and ``w0`` holds no -0.0 (an index update
    leaves an entry it does not touch as it was; the general path's dense update adds ``+-0`` to it,
    which turns -0.0 into +0.0). ``visits_have_a_column``: also no zero feature vector at a state
    ``s_t`` (for a kernel whose column ``F``, that of the zero vector, holds the terminal value 0)."""
    if inp.checkpoints is not None:
        return "it records per episode (checkpoints=None)"
    if inp.stream.n_states is None:
        return "it needs a stream of state indices"
    cols = inp.columns
    if cols is None:
        return "its features are not one-hot (a one-hot table, or per-visit features one-hot of the state)"
    if not isinstance(inp.w0, str) and holds_negative_zero(inp.w0):
        return "w0 holds -0.0"
    stream = inp.stream
    if visits_have_a_column and np.any(cols[stream.states[stream.valid]] == inp.n_columns):
        return "a state it visits has a zero feature vector"
    return None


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
