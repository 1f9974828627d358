"""Episodes of a ``TabularMDP`` for many seeds at once, as padded arrays with a mask.

Random numbers follow one documented protocol, shared with the gymnasium wrapper in
``rvf_tabular.envs`` so that both sample the same trajectory from the same ``Generator``:

* each episode starts by drawing a block ``u = rng.random(UNIFORM_BLOCK)``;
* ``u[0]`` picks the start state, ``u[k]`` picks the outcome of the k-th transition, by inverse CDF
  over ``(P[s, 0], ..., P[s, n-1], p_terminal[s])``;
* when a block runs out, the next block is drawn from the same stream; leftovers are discarded at
  the end of the episode.

Each seed owns one stream (``seed_streams``), so a seed's trajectories do not depend on which other
seeds run beside it.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..core.checks import check_int, check_scalar
from .mdp import TabularMDP

__all__ = ["UNIFORM_BLOCK", "Episodes", "TransitionStream", "Paths", "seed_streams", "evaluation_stream",
           "sample_episodes", "inverse_cdf", "cdf_knots", "as_paths", "check_paths", "paths_from_episodes", "path_from_start",
           "episodes_of", "per_visit"]

UNIFORM_BLOCK = 64


def seed_streams(seed: int, n: int) -> list[np.random.Generator]:
    """``n`` independent generators spawned from one integer seed (``SeedSequence(seed).spawn(n)``).

    Stream ``i`` is the same whatever ``n`` is, so seed ``i`` of a batch can be rerun alone.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"seeds must be a positive integer, got {n!r}")
    return [np.random.Generator(np.random.PCG64(s)) for s in np.random.SeedSequence(int(seed)).spawn(int(n))]


def inverse_cdf(cdf_rows: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Index of the first entry of each CDF row that exceeds ``u``: ``#{j : cdf[j] <= u}``."""
    return (cdf_rows <= u[..., None]).sum(axis=-1)


def cdf_knots(cdf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The CDF rows ``(n, m)`` by their knots: where a row rises (and its last entry), as
    ``(values, index)`` padded with 2.0 / the last index. ``index[s, #{k : values[s, k] <= u}]``
    equals ``inverse_cdf(cdf[s], u)`` for every ``u`` in [0, 1) (rows non-decreasing, last entry 1):
    the first entry above ``u`` is a knot. For sparse rows (a chain) it reads a few entries per draw."""
    prev = np.concatenate([np.zeros((cdf.shape[0], 1)), cdf[:, :-1]], axis=1)
    rise = cdf != prev
    rise[:, -1] = True
    width = int(rise.sum(axis=1).max())
    values = np.full((cdf.shape[0], width), 2.0)
    index = np.full((cdf.shape[0], width), cdf.shape[1] - 1, dtype=np.int64)
    for s_ in range(cdf.shape[0]):   # once per MDP
        j = np.flatnonzero(rise[s_])
        values[s_, : j.size], index[s_, : j.size] = cdf[s_, j], j
    return values, index


def _draw_next(knots, s, u):
    """``inverse_cdf(cdf[s], u)`` through the knots of ``cdf`` (``cdf_knots``)."""
    values, index = knots
    return index[s, (values[s] <= u[:, None]).sum(axis=-1)]


@dataclass(frozen=True)
class Episodes:
    """A batch of episodes, ``B`` seeds by ``E`` episodes, padded to ``T`` transitions.

    Index ``n`` (``n_states``) marks the terminal state and the padding in ``states``; ``n_obs`` does
    the same in ``observations``. For ``t < lengths[b, e]``:

    * ``states[b, e, t]`` is ``s_t`` and ``states[b, e, t + 1]`` is ``s_{t+1}`` (``n`` if terminal);
    * ``rewards[b, e, t]`` is ``r_{t+1}``, the reward of the transition ``s_t -> s_{t+1}``;
    * ``discounts[b, e, t]`` is ``gamma`` if ``s_{t+1}`` is non-terminal, else 0;
    * ``mask[b, e, t]`` is True. Padded steps have mask False, reward 0 and discount 0.
    """

    states: np.ndarray        # (B, E, T + 1) int64
    observations: np.ndarray  # (B, E, T + 1) int64
    rewards: np.ndarray       # (B, E, T) float64
    discounts: np.ndarray     # (B, E, T) float64
    mask: np.ndarray          # (B, E, T) bool
    lengths: np.ndarray       # (B, E) int64
    n_states: int
    n_obs: int

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(seeds, episodes, T)``."""
        return self.rewards.shape

    def as_streams(self) -> "TransitionStream":
        """Each seed's episodes laid end to end (see ``TransitionStream``)."""
        return TransitionStream.from_episodes(self)

    def select(self, seeds) -> "Episodes":
        """The same episodes for a subset of seeds (keeps ``T``)."""
        idx = np.atleast_1d(np.asarray(seeds))
        return Episodes(self.states[idx], self.observations[idx], self.rewards[idx],
                        self.discounts[idx], self.mask[idx], self.lengths[idx],
                        self.n_states, self.n_obs)


@dataclass(frozen=True)
class TransitionStream:
    """``B`` streams of ``T`` consecutive transitions, episodes back to back: what an online learner sees.

    Transition ``t`` of row ``b`` is ``(s_t, r_{t+1}, s_{t+1}, terminated_t)``; after a terminated
    transition the next one starts a new episode (``starts[b, t + 1]``). Arrays:

    * ``states[b, t]``, ``next_states[b, t]``: ``s_t`` and ``s_{t+1}``; tabular streams hold state
      indices ``(B, T)`` (``n_states`` is terminal), continuous ones ``(B, T, d)`` vectors (the
      terminal state itself when ``terminated``; learners give it zero features);
    * ``rewards[b, t]``: ``r_{t+1}``; ``terminated[b, t]``: ``s_{t+1}`` is terminal;
    * ``starts[b, t]``: ``s_t`` is the first state of an episode;
    * ``valid[b, t]``: a real transition (False on padding at the end of a stream);
    * ``discounts`` (optional, ``(B, T)``): the discount of each transition (``gamma`` or 0); None
      when the learner applies ``gamma * ~terminated`` itself;
    * ``x``, ``x_next`` (optional, ``(B, T, F)``): the feature vector seen at ``s_t`` on this visit
      and the one seen at ``s_{t+1}`` (0 when terminal), for tasks whose states look different on
      every visit (noisy observations); None when features come from the states (a table indexed
      by the state, or a function of continuous states);
    * ``n_states`` (tabular streams: the number of states, index ``n_states`` terminal and padding;
      None for continuous states) and ``gamma`` (the task's discount, None if not recorded);
    * ``rho`` (optional, ``(B, T)``, off-policy data): the per-decision importance ratio
      ``rho_t = pi(a_t | s_t) / mu(a_t | s_t)`` of the action the behaviour policy ``mu`` took; None
      for on-policy data (every ratio 1). Learners that do not correct for it refuse such a stream;
    * the second sample (optional, for double sampling): ``next_states2``, ``rewards2`` (and
      ``rho2`` on off-policy data, ``discounts2`` optionally) of a second transition drawn from the
      same ``s_t``, independently of the first: a second action, next state and reward.

    The last episode of a stream may be cut at ``T`` without terminating. Tabular ``Episodes`` give
    one stream per seed (``Episodes.as_streams``), padded at the end only, so a lock-step loop runs
    ``max_b sum_e L[b, e]`` iterations instead of ``sum_e max_b L[b, e]``.

    The arrays are checked when the stream is built (``check_stream``; one ``ValueError`` naming the
    field and what it allows): every ``(B, T)`` array of that shape (``T >= 1``), flags boolean,
    rewards, discounts and features real and finite, discounts in [0, 1], state indices in
    ``[0, n_states]`` with ``n_states`` exactly on the transitions into the terminal state, padding
    at the end only, and an episode start on each row's first transition and after each terminated one.
    """

    states: np.ndarray
    next_states: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    starts: np.ndarray
    valid: np.ndarray
    discounts: np.ndarray | None = None
    x: np.ndarray | None = None
    x_next: np.ndarray | None = None
    n_states: int | None = None
    gamma: float | None = None
    rho: np.ndarray | None = None
    next_states2: np.ndarray | None = None
    rewards2: np.ndarray | None = None
    rho2: np.ndarray | None = None
    discounts2: np.ndarray | None = None

    def __post_init__(self):
        check_stream(self)

    @classmethod
    def _derived(cls, *fields) -> "TransitionStream":
        """A stream made from checked streams' arrays by an operation that keeps every property
        ``check_stream`` checks (a selection of rows, a copy): built without checking it again."""
        out = object.__new__(cls)
        names = list(cls.__dataclass_fields__)
        for f, value in zip(names, fields + (None,) * (len(names) - len(fields))):   # the rest: None
            object.__setattr__(out, f, value)
        return out

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, transitions)``."""
        return self.rewards.shape

    @property
    def n_features(self) -> int | None:
        """``F`` of the per-visit features (None when the stream carries none)."""
        return None if self.x is None else self.x.shape[2]

    @cached_property
    def n_episodes(self) -> int:
        """The largest number of episodes any row starts."""
        return int(self.starts.sum(axis=1).max()) if self.starts.size else 0

    def select(self, rows, *, features: bool = True) -> "TransitionStream":
        """The streams of the given rows (e.g. ``np.tile(arange(S), H)``: S seeds for H settings).
        ``features=False`` leaves the per-visit features out (``x``, ``x_next`` None): the rows' states,
        flags, rewards and discounts, for a reader that gathers the features from this stream itself."""
        idx = np.atleast_1d(np.asarray(rows, dtype=np.int64))
        B = self.shape[0]
        if idx.size == 0 or idx.min() < -B or idx.max() >= B:
            raise ValueError(f"rows must be a non-empty list of rows in [0, {B}), got {np.asarray(rows).tolist()!r:.60}")
        take = lambda a: None if a is None else a[idx]  # noqa: E731
        x, x_next = (take(self.x), take(self.x_next)) if features else (None, None)
        return TransitionStream._derived(take(self.states), take(self.next_states), take(self.rewards),
                                         take(self.terminated), take(self.starts), take(self.valid),
                                         take(self.discounts), x, x_next, self.n_states,
                                         self.gamma, take(self.rho), take(self.next_states2), take(self.rewards2),
                                         take(self.rho2), take(self.discounts2))

    @property
    def off_policy(self) -> bool:
        """Whether the stream carries importance ratios (``rho``)."""
        return self.rho is not None

    @property
    def double_sampled(self) -> bool:
        """Whether the stream carries a second sample of each transition (``next_states2``)."""
        return self.next_states2 is not None

    @cached_property
    def last(self) -> np.ndarray:
        """``(B, T)`` True on the transition that ends an episode (a valid terminated one)."""
        return self.valid & self.terminated

    @cached_property
    def episode(self) -> np.ndarray:
        """``(B, T)`` episode index of each transition (-1 on padding)."""
        return np.where(self.valid, self.episode_index(), -1)

    def episode_index(self) -> np.ndarray:
        """``(B, T)`` index of the episode each transition belongs to (0 for the first)."""
        return np.cumsum(self.starts, axis=1) - 1

    @classmethod
    def from_episodes(cls, ep: "Episodes") -> "TransitionStream":
        """Each seed's episodes of a tabular batch laid end to end (state indices, stored discounts).

        Pure data movement by boolean masks: the real transitions of seed ``b`` (``ep.mask[b]``, in
        order of episode and step) fill the first ``sum_e L[b, e]`` places of row ``b``."""
        B, E, T = ep.shape
        per_row = ep.mask.reshape(B, E * T).sum(axis=1)
        K = int(per_row.max())
        valid = np.arange(K) < per_row[:, None]

        def lay(src, fill, dtype):
            out = np.full((B, K), fill, dtype=dtype)
            out[valid] = src[ep.mask]
            return out

        next_states = lay(ep.states[:, :, 1:], ep.n_states, np.int64)
        return cls(states=lay(ep.states[:, :, :-1], ep.n_states, np.int64), next_states=next_states,
                   rewards=lay(ep.rewards, 0.0, np.float64), terminated=valid & (next_states == ep.n_states),
                   starts=lay(np.broadcast_to(np.arange(T) == 0, (B, E, T)), False, bool), valid=valid,
                   discounts=lay(ep.discounts, 0.0, np.float64), n_states=ep.n_states)


def _field(name: str, value, shape: tuple, kinds: str, what: str) -> np.ndarray:
    """``value`` if it is a NumPy array of ``shape`` whose dtype kind is one of ``kinds``."""
    if not isinstance(value, np.ndarray):
        raise ValueError(f"TransitionStream: {name} must be a NumPy array {what}, got {type(value).__name__}")
    if value.shape != shape:
        raise ValueError(f"TransitionStream: {name} must have shape {shape} (rows, transitions{', ...' if len(shape) > 2 else ''}) "
                         f"like states, got {value.shape}")
    if value.dtype.kind not in kinds:
        raise ValueError(f"TransitionStream: {name} must be {what}, got dtype {value.dtype}")
    return value


def _all_finite(a: np.ndarray) -> bool:
    """Whether every entry of a real array is finite: one sum (no temporary array) unless it overflows."""
    if a.dtype.kind != "f":
        return True
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.add.reduce(a, axis=None)
    return bool(np.isfinite(total)) or bool(np.isfinite(a).all())


def _first_bad_row(mask: np.ndarray) -> str:
    b, t = np.unravel_index(int(np.argmax(mask)), mask.shape)[:2]
    return f"row {b}, transition {t}"


def _check_off_policy(s: "TransitionStream", bt: tuple, kinds: str) -> None:
    """The importance ratios and the second sample: shapes and kinds, and which fields go together."""
    if s.rho is not None:
        _field("rho", s.rho, bt, "iuf", "of real numbers (importance ratios)")
    if (s.next_states2 is None) != (s.rewards2 is None):
        raise ValueError("TransitionStream: next_states2 and rewards2 go together: give the second sample whole or not at all")
    if s.next_states2 is None and (s.rho2 is not None or s.discounts2 is not None):
        raise ValueError("TransitionStream: rho2 and discounts2 belong to a second sample; give next_states2 and rewards2 too")
    if s.next_states2 is not None:
        if s.x is not None:
            raise ValueError("TransitionStream: a second sample needs features from the states (a table or a function), "
                             "not per-visit features x")
        if (s.rho is None) != (s.rho2 is None):
            raise ValueError("TransitionStream: rho2 goes with rho: an off-policy stream's second sample carries its ratio")
        _field("next_states2", s.next_states2, s.states.shape, kinds, "like states")
        _field("rewards2", s.rewards2, bt, "iuf", "of real numbers")
        if s.rho2 is not None:
            _field("rho2", s.rho2, bt, "iuf", "of real numbers (importance ratios)")
        if s.discounts2 is not None:
            _field("discounts2", s.discounts2, bt, "iuf", "of real numbers")


def check_stream(s: "TransitionStream") -> None:
    """The checks of a ``TransitionStream``'s arrays (its docstring), vectorised: one ``ValueError`` naming
    the field and what it allows, with the first offending row and transition."""
    if s.n_states is not None:
        check_int("TransitionStream: n_states", s.n_states, 1)
    if s.gamma is not None:
        check_scalar("TransitionStream: gamma", s.gamma, 0.0, 1.0)
    if not isinstance(s.states, np.ndarray):
        raise ValueError(f"TransitionStream: states must be a NumPy array, got {type(s.states).__name__}")
    tabular = s.n_states is not None
    if tabular and (s.states.ndim != 2 or s.states.dtype.kind not in "iu"):
        raise ValueError(f"TransitionStream: states must be a (rows, transitions) integer array of state indices "
                         f"(n_states is {s.n_states}), got {s.states.dtype} of shape {s.states.shape}")
    if not tabular and (s.states.ndim not in (2, 3) or s.states.dtype.kind not in "iuf"
                        or (s.states.ndim == 3 and s.states.shape[2] < 1)):
        raise ValueError(f"TransitionStream: states must be a (rows, transitions) or (rows, transitions, d) array "
                         f"of real numbers (n_states None: continuous states), got {s.states.dtype} of shape "
                         f"{s.states.shape}")
    B, T = s.states.shape[:2]
    if B < 1 or T < 1:
        raise ValueError(f"TransitionStream: a stream needs at least one row and one transition (T > 0), "
                         f"got states of shape {s.states.shape}")
    bt = (B, T)
    kinds = "iu" if tabular else "iuf"
    _field("next_states", s.next_states, s.states.shape, kinds, "like states")
    _field("rewards", s.rewards, bt, "iuf", "of real numbers")
    for name in ("terminated", "starts", "valid"):
        _field(name, getattr(s, name), bt, "b", "of booleans")
    if s.discounts is not None:
        _field("discounts", s.discounts, bt, "iuf", "of real numbers")
    if (s.x is None) != (s.x_next is None):
        raise ValueError("TransitionStream: x and x_next go together: give both per-visit features or neither")
    if s.x is not None:
        if not isinstance(s.x, np.ndarray) or s.x.ndim != 3 or s.x.shape[:2] != bt or s.x.shape[2] < 1:
            raise ValueError(f"TransitionStream: x must be a (rows, transitions, F) array with F >= 1 and "
                             f"(rows, transitions) = {bt}, got {getattr(s.x, 'shape', type(s.x).__name__)}")
        _field("x", s.x, s.x.shape, "iuf", "of real numbers")
        _field("x_next", s.x_next, s.x.shape, "iuf", "of real numbers, shaped like x")
    _check_off_policy(s, bt, kinds)
    for name in ("rewards", "discounts", "x", "x_next", "rho", "rewards2", "rho2", "discounts2") + \
            (() if tabular else ("states", "next_states", "next_states2")):
        a = getattr(s, name)
        if a is not None and not _all_finite(a):
            raise ValueError(f"TransitionStream: {name} must be finite, got NaN or inf at "
                             f"{_first_bad_row(~np.isfinite(a))}")
    for name in ("discounts", "discounts2"):
        d = getattr(s, name)
        if d is not None and (d.min() < 0 or d.max() > 1):
            raise ValueError(f"TransitionStream: {name} must be in [0, 1], got a discount of "
                             f"{float(d.min() if d.min() < 0 else d.max())!r} at {_first_bad_row((d < 0) | (d > 1))}")
    for name in ("rho", "rho2"):
        r = getattr(s, name)
        if r is not None and r.min() < 0:
            raise ValueError(f"TransitionStream: {name} must be importance ratios >= 0, got {float(r.min())!r} at "
                             f"{_first_bad_row(r < 0)}")
    v = s.valid
    if T > 1 and np.any(v[:, 1:] & ~v[:, :-1]):
        raise ValueError(f"TransitionStream: valid must mark a prefix of each row (padding at the end only), got "
                         f"a valid transition after padding at {_first_bad_row(np.c_[v[:, :1] & False, v[:, 1:] & ~v[:, :-1]])}")
    if np.any(s.starts & ~v):
        raise ValueError(f"TransitionStream: starts must be False on padding (valid False), got a start at "
                         f"{_first_bad_row(s.starts & ~v)}")
    if np.any(v[:, 0] & ~s.starts[:, 0]):
        raise ValueError(f"TransitionStream: starts must be True on each row's first transition, got False in row "
                         f"{int(np.argmax(v[:, 0] & ~s.starts[:, 0]))}")
    after_end = (s.terminated[:, :-1] & v[:, :-1]) & v[:, 1:] & ~s.starts[:, 1:]
    if after_end.any():
        b, t = np.unravel_index(int(np.argmax(after_end)), after_end.shape)
        raise ValueError(f"TransitionStream: starts must be True after a terminated transition, got False at row {b}, "
                         f"transition {t + 1}")
    if tabular:
        n = s.n_states
        for name in ("states", "next_states", "next_states2"):
            a = getattr(s, name)
            if a is None:
                continue
            if a.min() < 0 or a.max() > n:
                bad = (a < 0) | (a > n)
                raise ValueError(f"TransitionStream: {name} must be state indices in [0, {n}] ({n}: terminal), got "
                                 f"{int(a[np.unravel_index(int(np.argmax(bad)), bad.shape)])} at {_first_bad_row(bad)}")
        if np.any(v & (s.states == n)):
            raise ValueError(f"TransitionStream: states must be below {n} on valid transitions (a transition leaves a "
                             f"non-terminal state), got {n} at {_first_bad_row(v & (s.states == n))}")
        wrong = v & (s.terminated != (s.next_states == n))
        if wrong.any():
            raise ValueError(f"TransitionStream: terminated must be True exactly where next_states is the terminal "
                             f"state {n} (on valid transitions), got otherwise at {_first_bad_row(wrong)}")


def episodes_of(streams, rows=None, features: bool = True):
    """Each row's episodes as padded arrays: ``x (B, E, T, F)``, ``rewards``, ``discounts``, ``mask``
    ``(B, E, T)``, ``states (B, E, T)`` (``n_states`` on padding) and ``lengths (B, E)``. ``rows``:
    the stream row of each of the ``B`` rows (None: every row once), read in place: the arrays of
    ``streams.select(rows)``, without copying its features first. ``x`` is None with
    ``features=False`` (a caller that reads the states only)."""
    F, n = streams.n_features, streams.n_states
    if streams.x is None or n is None:
        raise ValueError("episodes_of needs a stream of per-visit features (stream.x) and state indices")
    s = streams if rows is None else streams.select(rows, features=False)
    (B, K), E = s.shape, s.n_episodes
    idx = np.broadcast_to(np.arange(K), (B, K))
    start = np.maximum.accumulate(np.where(s.starts, idx, 0), axis=1)
    pos = idx - start
    v = s.valid
    lengths = np.zeros((B, E), dtype=np.int64)
    b_idx = np.broadcast_to(np.arange(B)[:, None], (B, K))
    np.add.at(lengths, (b_idx[v], s.episode[v]), 1)
    T = max(int(lengths.max()), 1)
    rewards, discounts = np.zeros((B, E, T)), np.zeros((B, E, T))
    mask = np.zeros((B, E, T), dtype=bool)
    states = np.full((B, E, T), n, dtype=np.int64)
    at = (b_idx[v], s.episode[v], pos[v])
    rewards[at], discounts[at], mask[at], states[at] = s.rewards[v], s.discounts[v], True, s.states[v]
    x = None
    if features:
        x = np.zeros((B, E, T, F))
        x[at] = streams.x[v] if rows is None else streams.x[np.asarray(rows, dtype=np.int64)[b_idx[v]], idx[v]]
    return x, rewards, discounts, mask, states, lengths


def per_visit(stream: TransitionStream, features) -> TransitionStream:
    """``stream`` with per-visit features: its own (``features`` None), or those of a feature table
    ``(n_states + 1, F)`` indexed by its states (zero where an episode terminates)."""
    if features is None:
        return stream
    X = features[stream.states]
    Xn = np.where(stream.terminated[..., None], 0.0, features[stream.next_states])
    return TransitionStream(stream.states, stream.next_states, stream.rewards, stream.terminated, stream.starts,
                            stream.valid, stream.discounts, X, Xn, stream.n_states, stream.gamma)


def sample_episodes(mdp: TabularMDP, rngs: list[np.random.Generator], episodes: int,
                    max_steps: int = 100_000) -> Episodes:
    """Sample ``episodes`` episodes for every generator in ``rngs`` (one generator per seed).

    All seeds advance in lock-step; each draws uniforms only from its own stream, following the
    protocol in the module docstring. An episode longer than ``max_steps`` raises ``RuntimeError``.
    """
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if len(rngs) == 0:
        raise ValueError("rngs must hold at least one numpy.random.Generator")
    n, B = mdp.n_states, len(rngs)
    cdf = mdp.cumulative_transitions()
    start_cdf = np.cumsum(mdp.start)
    start_cdf[-1] = 1.0
    reward_table = np.concatenate([mdp.R, mdp.r_terminal[:, None]], axis=1)  # (n, n + 1)
    knots = cdf_knots(cdf)
    one_block = _sample_in_one_block(rngs, knots, start_cdf, reward_table, n, episodes, max_steps)
    if one_block is not None:
        states, rewards, lengths = one_block
        T = rewards.shape[2]
    else:
        per_episode = []
        for e in range(episodes):
            per_episode.append(_sample_one_episode(mdp, rngs, knots, start_cdf, reward_table, n, B,
                                                   max_steps, e))
        T = max(len(ep[1][0]) for ep in per_episode)
        states = np.full((B, episodes, T + 1), n, dtype=np.int64)
        rewards = np.zeros((B, episodes, T))
        lengths = np.zeros((B, episodes), dtype=np.int64)
        for e, (s_arr, r_arr, L) in enumerate(per_episode):
            states[:, e, : s_arr.shape[1]] = s_arr
            rewards[:, e, : r_arr.shape[1]] = r_arr
            lengths[:, e] = L
    discounts = np.zeros((B, episodes, T))
    mask = np.arange(T)[None, None, :] < lengths[..., None]
    discounts[mask] = np.where(states[:, :, 1:][mask] < n, mdp.gamma, 0.0)
    obs_table = np.append(mdp.obs, mdp.n_obs)
    return Episodes(states, obs_table[states], rewards, discounts, mask, lengths, n, mdp.n_obs)


def _sample_in_one_block(rngs, knots, start_cdf, reward_table, n, episodes, max_steps):
    """Every episode of every seed at once, when each fits in its first block of uniforms (fewer
    than ``UNIFORM_BLOCK`` transitions): the same numbers as the episode-by-episode protocol, since
    ``rng.random(E * K)`` is ``E`` draws of ``rng.random(K)``. Returns ``(states, rewards, lengths)``,
    or None with every generator put back as it was (then the episodes are sampled one by one)."""
    kept = [rng.bit_generator.state for rng in rngs]
    B = len(rngs)
    U = np.stack([rng.random(episodes * UNIFORM_BLOCK) for rng in rngs]).reshape(B * episodes, UNIFORM_BLOCK)
    state = inverse_cdf(start_cdf, U[:, 0])
    states, rewards = [state], []
    lengths = np.zeros(B * episodes, dtype=np.int64)
    active = np.ones(B * episodes, dtype=bool)
    pos = 1
    while active.any() and pos < UNIFORM_BLOCK:
        s = np.where(active, state, 0)
        nxt = _draw_next(knots, s, U[:, pos])
        rewards.append(np.where(active, reward_table[s, nxt], 0.0))
        nxt = np.where(active, nxt, n)
        lengths += active
        active = active & (nxt < n)
        state = nxt
        states.append(state)
        pos += 1
    if active.any() or lengths.max() > max_steps:
        for rng, st in zip(rngs, kept):
            rng.bit_generator.state = st
        return None
    T = len(rewards)
    return (np.stack(states, axis=1).reshape(B, episodes, T + 1), np.stack(rewards, axis=1).reshape(B, episodes, T),
            lengths.reshape(B, episodes))


def _sample_one_episode(mdp, rngs, knots, start_cdf, reward_table, n, B, max_steps, episode):
    """One episode per seed: returns states ``(B, L_max + 1)``, rewards ``(B, L_max)``, lengths."""
    blocks = np.stack([rng.random(UNIFORM_BLOCK) for rng in rngs])  # (B, K)
    state = inverse_cdf(start_cdf, blocks[:, 0])
    states, rewards = [state], []
    lengths = np.zeros(B, dtype=np.int64)
    active = np.ones(B, dtype=bool)
    pos = 1
    while active.any():
        if pos == blocks.shape[1]:
            # Only running episodes consume their stream, exactly as a seed running alone would.
            fresh = np.zeros((B, UNIFORM_BLOCK))
            for b in np.flatnonzero(active):
                fresh[b] = rngs[b].random(UNIFORM_BLOCK)
            blocks = np.concatenate([blocks, fresh], axis=1)
        s = np.where(active, state, 0)
        nxt = _draw_next(knots, s, blocks[:, pos])
        reward = np.where(active, reward_table[s, nxt], 0.0)
        nxt = np.where(active, nxt, n)
        lengths += active
        active = active & (nxt < n)
        state = nxt
        states.append(state)
        rewards.append(reward)
        pos += 1
        if lengths.max() > max_steps:
            b = int(np.argmax(lengths))
            raise RuntimeError(f"episode {episode} of seed {b} exceeded max_steps={max_steps}; "
                               "raise max_steps or check that the process terminates")
    return np.stack(states, axis=1), np.stack(rewards, axis=1), lengths


# ---- state paths: where path-dependent learners (RTD, GRU) report their predictions ---------------------
_EVAL_KEY = 0x4556414C  # separates the evaluation episodes' stream from the learning streams of a seed


def evaluation_stream(seed: int) -> np.random.Generator:
    """The stream of the evaluation episodes of ``seed``: ``SeedSequence([seed, key])``, disjoint from
    every learning stream ``seed_streams(seed, n)[i]``, and the same for every method and batch size."""
    seed_streams(seed, 1)  # validates seed
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), _EVAL_KEY])))


@dataclass(frozen=True)
class Paths:
    """``P`` state paths, padded: ``states (P, L)`` with ``n_states`` after each path's end,
    ``rewards (P, L)`` (``rewards[p, l]`` is the reward on the transition into ``states[p, l]``; 0 at
    ``l = 0`` and on the padding) and ``lengths (P,)``. ``valid`` marks the real steps."""

    states: np.ndarray
    rewards: np.ndarray
    lengths: np.ndarray
    n_states: int

    @property
    def valid(self) -> np.ndarray:
        """``(P, L)`` True on the steps of a path, False on its padding."""
        return np.arange(self.states.shape[1])[None, :] < self.lengths[:, None]


def as_paths(probe, n_states: int) -> Paths:
    """``probe`` as ``Paths``: a ``Paths``, or integer state paths (an array ``(P, L)`` padded with
    ``n_states``, or a list of possibly unequal lists). Checks shapes and ranges, not feasibility
    (``check_paths``); rewards are 0 unless ``probe`` is a ``Paths``."""
    if isinstance(probe, Paths):
        if probe.n_states != n_states:
            raise ValueError(f"probe is for {probe.n_states} states, the episodes have {n_states}")
        return probe
    if isinstance(probe, np.ndarray):
        rows = list(probe) if probe.ndim == 2 else None
    elif isinstance(probe, (list, tuple)) and all(isinstance(p, (list, tuple, np.ndarray)) for p in probe):
        rows = list(probe)
    else:
        rows = None
    if not rows:
        raise ValueError(f"probe must be a non-empty list of state paths (lists of integer states), got {probe!r:.80}")
    arrs = [np.asarray(p) for p in rows]
    for i, a in enumerate(arrs):
        if a.ndim != 1 or a.size == 0 or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"probe[{i}] must be a non-empty 1-d sequence of integer states, got {a.dtype} {a.shape}")
        if a.min() < 0 or a.max() > n_states:
            raise ValueError(f"probe[{i}] holds states outside [0, {n_states}), got range [{a.min()}, {a.max()}]")
    L = max(a.size for a in arrs)
    states = np.full((len(arrs), L), n_states, dtype=np.int64)
    lengths = np.zeros(len(arrs), dtype=np.int64)
    for i, a in enumerate(arrs):
        real = a[a < n_states]
        if real.size == 0 or np.any(a[: real.size] == n_states) or np.any(a[real.size:] != n_states):
            raise ValueError(f"probe[{i}] must be states in [0, {n_states}), optionally padded with "
                             f"{n_states} after its end, got {a.tolist()}")
        states[i, : real.size] = real
        lengths[i] = real.size
    return Paths(states, np.zeros(states.shape), lengths, n_states)


def check_paths(paths: Paths, mdp: TabularMDP, name: str = "probe") -> Paths:
    """Check that every path starts in a start state of ``mdp`` and that each move ``s -> s'`` along
    it has ``P[s, s'] > 0``; raise one ``ValueError`` naming ``name``, the path and the step."""
    for i in range(paths.states.shape[0]):
        p = paths.states[i, : paths.lengths[i]]
        if mdp.start[p[0]] <= 0.0:
            raise ValueError(f"{name}[{i}] must start in a start state {np.flatnonzero(mdp.start > 0).tolist()}, "
                             f"got {int(p[0])}")
        bad = np.flatnonzero(mdp.P[p[:-1], p[1:]] <= 0.0)
        if bad.size:
            k = int(bad[0])
            raise ValueError(f"{name}[{i}] takes an impossible step {int(p[k])} -> {int(p[k + 1])} "
                             f"(P = 0) at position {k}")
    return paths


def paths_from_episodes(episodes: Episodes, seed: int = 0) -> Paths:
    """The episodes of seed row ``seed`` of a batch as ``Paths`` (states and rewards into each state)."""
    st = episodes.states[seed]                                  # (E, T + 1), terminal / pad = n
    L = int(episodes.lengths[seed].max())
    rewards = np.zeros((st.shape[0], L))
    rewards[:, 1:] = episodes.rewards[seed, :, : L - 1]
    states = st[:, :L].copy()
    valid = np.arange(L)[None, :] < episodes.lengths[seed][:, None]
    rewards[~valid] = 0.0
    return Paths(states, rewards, episodes.lengths[seed].astype(np.int64), episodes.n_states)


def path_from_start(mdp: TabularMDP, target: int) -> list[int]:
    """The unique state path from the start state to ``target``, for processes where it is unique
    (a single start state and, on the way, states with one predecessor each, as in the Y-chain)."""
    starts = np.flatnonzero(mdp.start > 0)
    if starts.size != 1:
        raise ValueError(f"path_from_start needs a single start state, the process has {starts.tolist()}")
    if isinstance(target, bool) or not isinstance(target, (int, np.integer)) or not 0 <= target < mdp.n_states:
        raise ValueError(f"target must be a state in [0, {mdp.n_states}), got {target!r}")
    start = int(starts[0])
    path, s = [int(target)], int(target)
    while s != start:
        parents = np.flatnonzero(mdp.P[:, s] > 0)
        if parents.size != 1 or len(path) > mdp.n_states:
            raise ValueError(f"state {s} has {parents.size} predecessors; the path to {target} is not unique")
        s = int(parents[0])
        path.append(s)
    return path[::-1]
