"""Tasks with observation noise: the Preferential TD paper's Y-chain and elevator, and friends.

Each task is a ``NoisyTask``: a fixed-policy ``TabularMDP`` for the dynamics and the mean rewards, a
feature table for the states that are *fully observed*, and a mask of *noisy* states that show a
fresh random vector ``N(noise_mean, noise_std^2)`` in every feature dimension on every visit (they
are not aliased with one another: each visit looks different, and nothing in it names the state).
Terminal rewards may carry Gaussian noise as well (the elevator's goals).

``sample_feature_streams(task, seed=, seeds=, episodes=)`` draws the episodes of many seeds at once
and lays each seed's transitions end to end (a ``sampling.TransitionStream`` carrying the feature
vector seen at each visit, ``x`` and ``x_next``): the transitions follow
``rvf_tabular.processes.sampling``'s protocol from one stream per seed, and the observation and reward noise
come from a second stream per seed, drawn in visit order; the feature vector of ``s_{t+1}`` is the
one the learner sees at step ``t + 1`` (the same visit). Seed ``i`` is the same whatever ``seeds`` is.

Tasks (the PTD paper's tasks follow the description of its public code, see docs/peers.md):

* ``ptd_y_chain(n)``: states ``0 .. 2n``; from 0 a fair coin picks the upper branch ``1 .. n`` or the
  lower ``n+1 .. 2n``; leaving ``n`` gives +2, leaving ``2n`` gives -1; gamma = 1. States 0, n, 2n are
  one-hot in 3 dimensions, the others noisy ``N(0.5, 1)``. ``v_pi = 0.5, 2, -1`` on them.
* ``ptd_elevator(n)``: cells ``(x, y)``, start ``(0, 3)``; the elevators ``(0, 3), (n+1, 4),
  (n+1, 2)`` move ``y`` up or down by one with a fair coin, then ``x`` grows by one each step; the
  goals ``(2n+2, y)``, ``y in {5, 3, 1}``, end the episode with a reward ``N(3|2|1, 0.2^2)``. Elevators
  and goals are one-hot in 6 dimensions, corridor cells noisy ``N(0.5, 1)``; ``v_pi = (1 + y) / 2``.
* ``random_walk_task(19)``: the 19-state random walk, one-hot, no noise (the PTD paper's tabular
  figure, constant preference).
* ``rvf_y_chain_task()``: the RVF paper's aliased Y-chain (one-hot of the observation).
"""
from __future__ import annotations

import weakref
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import DIVERGENCE_FACTOR
from .envs import (TWO_CORRIDORS_ALIASED, Y_CHAIN_ALIASED, Y_CHAIN_ORTD_BETA, random_walk, two_corridors,
                   y_chain)
from .mdp import TabularMDP
from .sampling import TransitionStream, sample_episodes

__all__ = ["NoisyTask", "sample_feature_streams", "ptd_y_chain", "ptd_elevator",
           "random_walk_task", "rvf_y_chain_task", "TASKS", "make_task", "PTD_LENGTHS", "MAX_LENGTH"]

PTD_LENGTHS = (5, 10, 15, 20, 25)
#: the longest chain a task is built with (a larger one is an argument error, not a NumPy allocation error)
MAX_LENGTH = 1000


@dataclass(frozen=True, eq=False)
class NoisyTask:
    """A process under a fixed policy whose noisy states show fresh random features on every visit.

    Attributes:
        name: task name.
        mdp: dynamics and mean rewards (``gamma`` is the task's discount).
        phi: ``(n + 1, F)`` features of the fully observed states (rows of noisy states and the
            terminal row are 0).
        noisy: ``(n,)`` bool, states whose features are a fresh ``N(noise_mean, noise_std^2)`` vector
            on each visit.
        reward_std: ``(n,)`` standard deviation of the Gaussian noise added to the reward of
            terminating from each state (0: none).
        observed: indices of the states on which the error is measured (default: the fully observed).
        params: the per-state parameters of the PTD paper's runs (``(n,)`` arrays; see each task).
            A learner takes them by name (``parameter``): PTD's ``beta`` is ``params["beta"]``,
            ETD's ``interest="fixed"`` is ``params["interest_fixed"]``.
        episodes: the paper's number of episodes for this task.
        divergence_bound: the bound of the divergence rule (``rvf_tabular.core.errors``) on the weights:
            beyond it a run is a blow-up, reported as diverged and left out of every mean. Default
            (None): ``DIVERGENCE_FACTOR`` (10) times the largest ``|v_pi|`` of the task (20 on the
            Y-chain, 30 on the elevator); the observed states are one-hot, so their weights are their
            values, and the noisy states share those weights.
    """

    name: str
    mdp: TabularMDP
    phi: np.ndarray
    noisy: np.ndarray
    reward_std: np.ndarray
    observed: np.ndarray
    noise_mean: float = 0.5
    noise_std: float = 1.0
    params: dict = field(default_factory=dict)
    episodes: int = 100
    divergence_bound: float | None = None

    def __post_init__(self):
        n = self.mdp.n_states
        phi = np.asarray(self.phi, dtype=np.float64)
        if phi.ndim != 2 or phi.shape[0] != n + 1 or np.any(phi[-1] != 0):
            raise ValueError(f"phi must have shape (n_states + 1, F) = ({n + 1}, F) with a zero last row, "
                             f"got {phi.shape}")
        noisy = np.asarray(self.noisy, dtype=bool)
        if noisy.shape != (n,):
            raise ValueError(f"noisy must have shape ({n},), got {noisy.shape}")
        reward_std = np.asarray(self.reward_std, dtype=np.float64)
        if reward_std.shape != (n,) or np.any(reward_std < 0):
            raise ValueError(f"reward_std must be a non-negative array of shape ({n},)")
        observed = np.asarray(self.observed, dtype=np.int64)
        if observed.ndim != 1 or observed.size == 0 or observed.min() < 0 or observed.max() >= n \
                or np.any(noisy[observed]):
            raise ValueError(f"observed must list fully observed states in [0, {n}), got {self.observed!r}")
        for key, value in dict(phi=phi, noisy=noisy, reward_std=reward_std, observed=observed).items():
            value.setflags(write=False)
            object.__setattr__(self, key, value)
        if self.divergence_bound is None:
            object.__setattr__(self, "divergence_bound", DIVERGENCE_FACTOR * float(np.abs(self.true_values()).max()))

    @property
    def n_features(self) -> int:
        return self.phi.shape[1]

    @property
    def n_states(self) -> int:
        return self.mdp.n_states

    def true_values(self) -> np.ndarray:
        """``(n,)`` exact ``v_pi`` (reward noise has mean 0, so it does not change it)."""
        return self.mdp.true_values()

    def expected_features(self) -> np.ndarray:
        """``(n + 1, F)`` mean feature vector of each state: ``phi`` or ``noise_mean`` on noisy states."""
        out = self.phi.copy()
        out[:-1][self.noisy] = self.noise_mean
        return out

    def feature_second_moment(self) -> np.ndarray:
        """``(n, F, F)`` ``E[x x^T]`` per state (``m m^T + std^2 I`` on noisy states)."""
        m = self.expected_features()[:-1]
        out = np.einsum("sf,sg->sfg", m, m)
        out[self.noisy] += self.noise_std ** 2 * np.eye(self.n_features)
        return out

    def observation_type_features(self) -> np.ndarray:
        """``(n + 1, 2)`` indicators ``[fully observed, noisy]`` per state (0 for the terminal row): the
        kind of observation, which a learner can tell from the observation in these tasks (one-hot
        vs. Gaussian), offered as features of RTD's beta."""
        out = np.zeros((self.n_states + 1, 2))
        out[:-1, 0], out[:-1, 1] = ~self.noisy, self.noisy
        return out

    def parameter(self, name: str, value):
        """The task's value of a learner's hyper-parameter ``name`` given as the string ``value``:
        ``params[name + "_" + value]``, else ``params[value]``; ``beta_features="observation_type"``
        is ``observation_type_features()``. ``ValueError`` naming both otherwise."""
        if name == "beta_features" and value == "observation_type":
            return self.observation_type_features()
        for key in (f"{name}_{value}", value):
            if key in self.params:
                return self.params[key]
        names = sorted({k[len(name) + 1:] for k in self.params if k.startswith(name + "_")} | set(self.params))
        raise ValueError(f"{name}={value!r}: task {self.name} has no such parameter; it has {names}")

    def error(self, weights: np.ndarray) -> np.ndarray:
        """Mean squared error of ``w . x(s)`` against ``v_pi(s)`` over ``observed``, for weights
        ``(..., F)``: ``mean_s (w . phi(s) - v_pi(s))^2`` (the PTD paper's error measure)."""
        X = self.phi[self.observed]
        v = self.true_values()[self.observed]
        return (((np.asarray(weights) @ X.T) - v) ** 2).mean(axis=-1)


def _noise_streams(seed: int, seeds: int) -> tuple[list, list]:
    """Per seed, one generator for the transitions and one for the observation / reward noise."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {seeds!r}")
    children = [c.spawn(2) for c in np.random.SeedSequence(int(seed)).spawn(int(seeds))]
    make = lambda s: np.random.Generator(np.random.PCG64(s))  # noqa: E731
    return [make(c[0]) for c in children], [make(c[1]) for c in children]


_RECENT_STREAMS: "OrderedDict" = OrderedDict()  # (id(task), seed, seeds, episodes) -> (weakref(task), streams)
#: enough for the suite: the search and evaluation streams of its five tasks and some of the GRU's evaluation
#: streams (a worker that runs jobs of several tasks in turn then draws each of them once)
_RECENT_MAX = 16


def _copy_streams(s: TransitionStream) -> TransitionStream:
    """A copy of ``s`` that shares no array with it."""
    c = lambda a: None if a is None else a.copy(order="K")  # noqa: E731  (keeps the features time first)
    return TransitionStream._derived(c(s.states), c(s.next_states), c(s.rewards), c(s.terminated), c(s.starts),
                                     c(s.valid), c(s.discounts), c(s.x), c(s.x_next), s.n_states, s.gamma)


def sample_feature_streams(task: NoisyTask, *, seed: int, seeds: int, episodes: int | None = None) -> TransitionStream:
    """Sample ``episodes`` episodes (default: the task's) for each of ``seeds`` seeds spawned from ``seed``.

    Transitions: ``sampling.sample_episodes`` on the first generator of each seed. Noise: the second
    generator of each seed draws, in the order of that seed's transitions, one ``(F,)`` standard
    normal vector per step (used if ``s_t`` is noisy) and one standard normal per step (scaled by
    ``reward_std[s_t]`` and added to the reward when the transition terminates).

    The result is a function of ``(task, seed, seeds, episodes)`` alone (fresh generators from
    ``seed``), so the last few are kept per task object and a repeated call returns a copy of the
    kept streams (equal to a fresh draw, bit for bit; a caller may change its copy freely).
    """
    if not isinstance(task, NoisyTask):
        raise TypeError(f"task must be a NoisyTask, got {type(task).__name__}")
    episodes = task.episodes if episodes is None else episodes
    trans, noise = _noise_streams(seed, seeds)
    key = (id(task), int(seed), int(seeds), episodes)
    kept = _RECENT_STREAMS.get(key)
    if kept is not None and kept[0]() is task:
        _RECENT_STREAMS.move_to_end(key)
        return _copy_streams(kept[1])
    s = _draw_feature_streams(task, trans, noise, episodes)
    _RECENT_STREAMS[key] = (weakref.ref(task), s)
    while len(_RECENT_STREAMS) > _RECENT_MAX:
        _RECENT_STREAMS.popitem(last=False)
    return _copy_streams(s)


def _draw_feature_streams(task: NoisyTask, trans, noise, episodes) -> TransitionStream:
    """``sample_feature_streams``'s draw from the transition and noise generators of each seed."""
    s = sample_episodes(task.mdp, trans, episodes).as_streams()
    B, K = s.states.shape
    F, n = task.n_features, task.n_states
    z = np.zeros((B, K, F))
    zr = np.zeros((B, K))
    counts = s.valid.sum(axis=1)
    for b, rng in enumerate(noise):  # sampling, not learning: one draw per seed from its own stream
        z[b, : counts[b]] = rng.standard_normal((counts[b], F))
        zr[b, : counts[b]] = rng.standard_normal(counts[b])
    noisy_tab = np.append(task.noisy, False)
    # the features are stored time first ((B, K, F) views of (K, B, F) arrays): the drivers read one
    # step of every row at a time
    zt = z.transpose(1, 0, 2)
    x = np.where(noisy_tab[s.states.T][..., None], task.noise_mean + task.noise_std * zt,
                 task.phi[s.states.T]).transpose(1, 0, 2)
    terminal = s.valid & (s.next_states == n)
    rewards = s.rewards + np.where(terminal, np.append(task.reward_std, 0.0)[s.states] * zr, 0.0)
    # x_next: within an episode the next step's features (same visit); 0 into the terminal state.
    x_next = np.zeros((K, B, F)).transpose(1, 0, 2)
    x_next[:, :-1] = x[:, 1:]
    x_next[~(s.valid & ~terminal)] = 0.0
    return TransitionStream(s.states, s.next_states, rewards, s.terminated, s.starts, s.valid, s.discounts,
                            x=x, x_next=x_next, n_states=n, gamma=float(task.mdp.gamma))


def _check_length(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 2 <= n <= MAX_LENGTH:
        raise ValueError(f"n (the chain length) must be an integer >= 2 and <= {MAX_LENGTH}, got {n!r}")
    return int(n)


def ptd_y_chain(n: int = 10) -> NoisyTask:
    """The PTD paper's Y-chain of length ``n`` (module docstring); 100 episodes.

    ``params``: ``beta`` (PTD: 1 on 0, n, 2n, else 0), ``lam_td`` (TD(lambda): 0 there, 1 elsewhere),
    ``lam_etd`` (= 1 - beta), ``interest_variable`` (0.5 there, 0 elsewhere), ``interest_fixed`` (0.01).
    """
    n = _check_length(n)
    S = 2 * n + 1
    P = np.zeros((S, S))
    P[0, 1] = P[0, n + 1] = 0.5
    for s in list(range(1, n)) + list(range(n + 1, 2 * n)):
        P[s, s + 1] = 1.0
    r_term = np.zeros(S)
    r_term[n], r_term[2 * n] = 2.0, -1.0
    mdp = TabularMDP(P=P, gamma=1.0, r_terminal=r_term, names=tuple(f"y{i}" for i in range(S)))
    full = np.array([0, n, 2 * n])
    phi = np.zeros((S + 1, 3))
    phi[full, np.arange(3)] = 1.0
    noisy = np.ones(S, dtype=bool)
    noisy[full] = False
    beta = (~noisy).astype(np.float64)
    params = dict(beta=beta, lam_td=1.0 - beta, lam_etd=1.0 - beta,
                  interest_variable=0.5 * beta, interest_fixed=np.full(S, 0.01))
    return NoisyTask(f"ychain{n}", mdp, phi, noisy, np.zeros(S), full, params=params, episodes=100)


def ptd_elevator(n: int = 10, reward_std: float = 0.2) -> NoisyTask:
    """The PTD paper's elevator of length ``n`` (module docstring); 200 episodes.

    State ids: the cells in order ``(0, 3)``; ``(1..n+1, 4)``; ``(1..n+1, 2)``; then for
    ``y = 5, 3, 1`` the cells ``(n+2..2n+2, y)``, the last of each row a goal. Feature dimensions:
    elevators ``(0,3), (n+1,4), (n+1,2)`` are 0, 1, 2; goals ``(2n+2, 3), (2n+2, 5), (2n+2, 1)`` are 3, 4, 5.
    ``params``: ``beta`` (1 on elevators and goals, else 0), ``lam_td`` (0 there, 0.99 elsewhere),
    ``lam_etd`` (= 1 - beta), ``interest_variable`` (0.5 there), ``interest_fixed`` (0.01).
    """
    n = _check_length(n)
    cells = [(0, 3)] + [(x, 4) for x in range(1, n + 2)] + [(x, 2) for x in range(1, n + 2)]
    for y in (5, 3, 1):
        cells += [(x, y) for x in range(n + 2, 2 * n + 3)]
    index = {c: i for i, c in enumerate(cells)}
    S = len(cells)
    elevators = [(0, 3), (n + 1, 4), (n + 1, 2)]
    goals = [(2 * n + 2, 3), (2 * n + 2, 5), (2 * n + 2, 1)]
    P = np.zeros((S, S))
    r_term = np.zeros(S)
    for (x, y), i in index.items():
        if (x, y) in goals:
            r_term[i] = {5: 3.0, 3: 2.0, 1: 1.0}[y]
        elif (x, y) in elevators:
            P[i, index[(x + 1, y + 1)]] = P[i, index[(x + 1, y - 1)]] = 0.5
        else:
            P[i, index[(x + 1, y)]] = 1.0
    mdp = TabularMDP(P=P, gamma=1.0, r_terminal=r_term, names=tuple(f"({x},{y})" for x, y in cells))
    phi = np.zeros((S + 1, 6))
    for d, c in enumerate(elevators + goals):
        phi[index[c], d] = 1.0
    full = np.array([index[c] for c in elevators + goals])
    noisy = np.ones(S, dtype=bool)
    noisy[full] = False
    beta = (~noisy).astype(np.float64)
    std = np.zeros(S)
    std[[index[g] for g in goals]] = float(reward_std)
    params = dict(beta=beta, lam_td=np.where(noisy, 0.99, 0.0), lam_etd=1.0 - beta,
                  interest_variable=0.5 * beta, interest_fixed=np.full(S, 0.01))
    return NoisyTask(f"elevator{n}", mdp, phi, noisy, std, full, params=params, episodes=200)


def random_walk_task(n: int = 19, beta: float = 0.5) -> NoisyTask:
    """The ``n``-state random walk (-1 / +1, gamma = 1), one-hot, no noise; the error is over every
    state. ``params``: a constant ``beta`` (PTD), ``lam_td = 1 - beta`` and ``lam_etd = 1 - beta``,
    ``interest_variable = beta`` and ``interest_fixed = 0.01`` everywhere; 100 episodes."""
    mdp = random_walk(_check_length(n))
    phi = mdp.one_hot_features()
    b = np.full(n, float(beta))
    params = dict(beta=b, lam_td=1.0 - b, lam_etd=1.0 - b, interest_variable=b.copy(), interest_fixed=np.full(n, 0.01))
    return NoisyTask(f"random_walk{n}", mdp, phi, np.zeros(n, dtype=bool), np.zeros(n), np.arange(n),
                     params=params, episodes=100)


def aliased_task(name: str, mdp, aliased, beta) -> NoisyTask:
    """A noise-free task whose partial observability is aliasing: one-hot features of the observation,
    the error of the plain value measured on the non-aliased states. ``params``: ``beta`` (per state),
    ``lam_td`` = ``lam_etd`` = 1 - beta, interest 1 on the non-aliased states (``interest_variable``)
    or 0.01 everywhere (``interest_fixed``); 100 episodes."""
    n = mdp.n_states
    beta = np.asarray(beta, dtype=np.float64)
    observed = np.array([s for s in range(n) if s not in set(aliased)])
    interest = np.zeros(n)
    interest[observed] = 1.0
    params = dict(beta=beta, lam_td=1.0 - beta, lam_etd=1.0 - beta, interest_variable=interest,
                  interest_fixed=np.full(n, 0.01))
    return NoisyTask(name, mdp, mdp.one_hot_features(), np.zeros(n, dtype=bool), np.zeros(n), observed,
                     params=params, episodes=100)


def rvf_y_chain_task(gamma: float = 0.9) -> NoisyTask:
    """The RVF paper's aliased Y-chain (``envs.y_chain``) as an ``aliased_task``; ``beta`` is O-RTD's
    hand-set emphasis per state (``envs.Y_CHAIN_ORTD_BETA``)."""
    mdp = y_chain(gamma)
    return aliased_task("rvf_ychain", mdp, Y_CHAIN_ALIASED, Y_CHAIN_ORTD_BETA[mdp.obs])


def two_corridors_task() -> NoisyTask:
    """The two-corridor aliased MDP (``envs.two_corridors``) as an ``aliased_task``; ``beta`` = 0 on the
    two aliased states and 1 elsewhere (trust a state unless it is aliased)."""
    mdp = two_corridors()
    beta = np.ones(mdp.n_states)
    beta[list(TWO_CORRIDORS_ALIASED)] = 0.0
    return aliased_task("two_corridors", mdp, TWO_CORRIDORS_ALIASED, beta)


TASKS = {"ychain": ptd_y_chain, "elevator": ptd_elevator, "random_walk": lambda n=19: random_walk_task(n),
         "rvf_ychain": lambda n=None: rvf_y_chain_task(), "two_corridors": lambda n=None: two_corridors_task()}


def make_task(name: str, length: int | None = None) -> NoisyTask:
    """A task by name (``TASKS``) and length (default each task's; ``rvf_ychain`` and ``two_corridors``
    take none)."""
    if name not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {name!r}")
    if name in ("rvf_ychain", "two_corridors"):
        if length is not None:
            raise ValueError(f"task {name} has no length, got length {length!r}")
        return TASKS[name]()
    if length is None:
        return TASKS[name]()
    return TASKS[name](length)
