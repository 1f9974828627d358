"""CartPole under a fixed stochastic policy: sampling, on-policy states and Monte Carlo ground truth.

The dynamics are gymnasium's own NumPy-vectorised CartPole (``CartPoleVectorEnv``, made with
``gymnasium.make_vec("CartPole-v1", vectorization_mode="vector_entry_point")``), driven from our
own float64 states through its settable ``state`` attribute. We read ``state`` (float64) after each
step rather than the float32 observation, so features and ground truth see the exact state.

Choices, made once and used by sampling, ground truth and learners alike:

* **No time limit.** We evaluate the time-unlimited process: the env is made with
  ``max_episode_steps = 2**31 - 1`` so it never truncates, and an episode ends only when the pole
  falls or the cart leaves the track. With the 500-step limit the value would depend on the time
  step as well as the state; without it ``V(s)`` is a function of the state alone. Discounting keeps
  it finite, and Monte Carlo rollouts stop at a horizon ``H`` whose neglected tail is at most
  ``gamma^H / (1 - gamma)`` (``mc_horizon``).
* **Autoreset.** ``CartPoleVectorEnv`` uses gymnasium's next-step autoreset (its
  ``metadata["autoreset_mode"]`` is ``NEXT_STEP``; the vector entry point offers no other mode): the
  call after a row terminates ignores that row's action and returns the env's own reset state with
  reward 0. ``VectorCartPole.step`` reports such rows as not ``ready`` (and checks it against the
  reward 0 the env returns); callers discard them. Start states come from our own per-sample
  generators, not from the env's shared ``np_random``, so that a sample's trajectory depends only
  on its own seed.
* **Reward.** CartPole pays +1 on every step, including the one that terminates, so a state that
  fails at once is worth exactly 1, and one that fails after exactly k steps ``sum_{t<k} gamma^t``.
* **gamma = 0.95** (``GAMMA``): the discounted horizon ``1 / (1 - gamma) = 20`` steps (0.4 s of
  simulated time) is well inside a typical episode of this policy (about 150 steps), so values span
  ``[1, 20)`` and separate carts about to fail from safe ones, instead of all sitting near one level
  set by the episode-length distribution; it also keeps the Monte Carlo horizon and the spread of
  returns (hence the rollouts needed for a given standard error) moderate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from ..processes.sampling import TransitionStream

__all__ = ["GAMMA", "POLICY_GAINS", "POLICY_EPSILON", "START_HALF_WIDTH", "NO_TIME_LIMIT",
           "LinearPolicy", "VectorCartPole", "make_vector_cartpole", "sample_streams",
           "OnPolicyStates", "sample_on_policy_states", "mc_horizon", "MonteCarloValues",
           "monte_carlo_values"]

GAMMA = 0.95
POLICY_GAINS = (0.0, 0.0, 1.0, 0.5)   # push right iff theta + 0.5 theta_dot > 0
POLICY_EPSILON = 0.5                  # probability of a uniformly random action instead
START_HALF_WIDTH = 0.05               # gymnasium's reset: every state variable ~ U(-0.05, 0.05)
NO_TIME_LIMIT = 2**31 - 1             # CartPoleVectorEnv counts steps in int32
REPACK_BELOW = 0.8                    # re-pack MC rollouts when fewer than this fraction still run


def _check_positive_int(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_gamma(gamma):
    g = float(gamma)
    if not 0.0 <= g < 1.0:
        raise ValueError(f"gamma must be in [0, 1) (the time-unlimited process needs discounting), got {gamma!r}")
    return g


@dataclass(frozen=True)
class LinearPolicy:
    """The fixed stochastic policy: a linear controller with epsilon random actions.

    ``greedy(s) = 1 (push right) if gains . s > 0 else 0`` on ``s = (x, x_dot, theta, theta_dot)``;
    with probability ``epsilon`` the action is uniform over {0, 1} instead. One uniform ``u`` per
    decision: ``u < epsilon / 2`` -> 0, ``u < epsilon`` -> 1, else the greedy action, so
    ``pi(1 | s) = (1 - epsilon) greedy(s) + epsilon / 2``.

    The default (gains ``(0, 0, 1, 0.5)``, epsilon 0.5) keeps the pole up by leaning against
    ``theta + 0.5 theta_dot`` but ignores the cart's position, so the cart drifts off the track or
    a run of random pushes drops the pole: episodes last about 150 steps (10% under 40, 10% over
    280), long and varied enough that values differ from state to state.
    """

    gains: tuple = POLICY_GAINS
    epsilon: float = POLICY_EPSILON

    def __post_init__(self):
        g = np.asarray(self.gains, dtype=np.float64)
        if g.shape != (4,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gains must be 4 finite numbers (x, x_dot, theta, theta_dot), got {self.gains!r}")
        if not 0.0 <= float(self.epsilon) <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {self.epsilon!r}")
        object.__setattr__(self, "gains", tuple(float(v) for v in g))
        object.__setattr__(self, "epsilon", float(self.epsilon))

    def greedy(self, states: np.ndarray) -> np.ndarray:
        """``(N,)`` greedy action of ``(N, 4)`` states."""
        return (np.asarray(self.gains) @ states.T > 0.0).astype(np.int64)

    def actions(self, states: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(N,)`` actions of ``(N, 4)`` states given one uniform ``u`` ``(N,)`` per decision."""
        eps = self.epsilon
        return np.where(u < eps, (u >= 0.5 * eps).astype(np.int64), self.greedy(states))

    def config(self) -> dict:
        return {"kind": "linear controller with epsilon random actions", "gains": list(self.gains),
                "epsilon": self.epsilon,
                "rule": "a = 1 (push right) iff gains . s > 0; with prob. epsilon a uniform random action"}


def make_vector_cartpole(num_envs: int, seed: int = 0):
    """gymnasium's ``CartPoleVectorEnv`` with ``num_envs`` carts and no time limit, reset with ``seed``."""
    env = gym.make_vec("CartPole-v1", num_envs=int(num_envs), vectorization_mode="vector_entry_point",
                       max_episode_steps=NO_TIME_LIMIT)
    env.reset(seed=seed)
    return env


class VectorCartPole:
    """``CartPoleVectorEnv`` stepped from caller-held ``(N, 4)`` float64 states.

    ``step(states, actions) -> (next_states, terminated, ready)``. ``ready[i]`` is False when the
    env spends this call on its next-step autoreset of row ``i`` (row ``i`` terminated on the previous
    call): that row's output is the env's own reset state and must be discarded; the caller keeps
    its own (fresh start) state for row ``i`` and steps it again on the next call.
    """

    def __init__(self, num_envs: int, seed: int = 0):
        self.num_envs = _check_positive_int("num_envs", num_envs)
        self.env = make_vector_cartpole(self.num_envs, seed)
        self._resetting = np.zeros(self.num_envs, dtype=bool)

    def step(self, states: np.ndarray, actions: np.ndarray):
        states = np.asarray(states, dtype=np.float64)
        if states.shape != (self.num_envs, 4):
            raise ValueError(f"states must have shape ({self.num_envs}, 4), got {states.shape}")
        base = self.env.unwrapped
        base.state = np.ascontiguousarray(states.T)
        _, reward, terminated, truncated, _ = self.env.step(np.asarray(actions, dtype=np.int64))
        ready = ~self._resetting
        if np.any((reward == 0.0) != self._resetting) or truncated.any():
            raise RuntimeError("CartPoleVectorEnv did not follow next-step autoreset without truncation "
                               "(reward 0 exactly on the rows that terminated on the previous call)")
        self._resetting = terminated.copy()
        return base.state.T.copy(), terminated & ready, ready


def sample_streams(policy: LinearPolicy, rngs: list[np.random.Generator], transitions: int,
                   env_seed: int = 0) -> TransitionStream:
    """``len(rngs)`` independent streams of ``transitions`` on-policy transitions, in lock-step.

    Each stream starts at a fresh start state and runs episodes back to back (a terminated episode
    is followed by a new start state); the last episode is cut at ``transitions``. Sample ``b`` draws
    all its randomness up front from ``rngs[b]`` (one uniform per transition for the action, one
    start state per episode), so its stream does not depend on the other samples.
    """
    T = _check_positive_int("transitions", transitions)
    if len(rngs) == 0:
        raise ValueError("rngs must hold at least one numpy.random.Generator")
    B = len(rngs)
    u_act = np.stack([rng.random(T) for rng in rngs])                                    # (B, T)
    u_start = np.stack([rng.uniform(-START_HALF_WIDTH, START_HALF_WIDTH, (T + 1, 4)) for rng in rngs])
    env = VectorCartPole(B, env_seed)
    states = np.empty((B, T, 4))
    next_states = np.empty((B, T, 4))
    rewards = np.ones((B, T))
    terminated = np.zeros((B, T), dtype=bool)
    starts = np.zeros((B, T), dtype=bool)
    starts[:, 0] = True
    rows = np.arange(B)
    S = u_start[:, 0].copy()
    pos = np.zeros(B, dtype=np.int64)
    episode = np.ones(B, dtype=np.int64)
    while (pos < T).any():
        a = policy.actions(S, u_act[rows, np.minimum(pos, T - 1)])
        S_next, term, ready = env.step(S, a)
        take = ready & (pos < T)
        b, p = rows[take], pos[take]
        states[b, p], next_states[b, p], terminated[b, p] = S[take], S_next[take], term[take]
        pos[take] += 1
        S[take] = S_next[take]
        new = take & term
        if new.any():
            S[new] = u_start[rows[new], episode[new]]
            episode[new] += 1
            open_ = new & (pos < T)
            starts[rows[open_], pos[open_]] = True
    valid = np.ones((B, T), dtype=bool)
    return TransitionStream(states, next_states, rewards, terminated, starts, valid)


@dataclass(frozen=True)
class OnPolicyStates:
    """States from the on-policy distribution, each with the trajectory that led to it.

    ``states (n, 4)``; ``history (n, L, 4)`` the last ``L`` states of the episode up to and including
    ``states[i]`` (``history[i, -1] == states[i]``); ``history_valid (n, L)`` True on positions inside
    that episode (a contiguous block ending at ``L - 1``); ``ages (n,)`` steps since the episode began.
    """

    states: np.ndarray
    history: np.ndarray
    history_valid: np.ndarray
    ages: np.ndarray


def sample_on_policy_states(policy: LinearPolicy, rng: np.random.Generator, n: int, *,
                            burn_in: int = 1000, spread: int = 1000, window: int = 32,
                            env_seed: int = 0) -> OnPolicyStates:
    """``n`` states drawn from the policy's on-policy state distribution ``mu``.

    ``n`` carts run the policy continually, a terminated cart restarting from a fresh start state.
    The long-run fraction of time this reset-on-termination chain spends in ``s`` is the expected
    number of visits to ``s`` per episode over the expected episode length, which is the on-policy
    distribution of the episodic task (Sutton & Barto, eq. 9.2). Cart ``i`` is read after
    ``burn_in + U{0, spread - 1}`` transitions (about 7 to 13 mean episode lengths for the default
    policy), with the last ``window`` states of its current episode.
    """
    n = _check_positive_int("n", n)
    window = _check_positive_int("window", window)
    burn_in, spread = int(burn_in), _check_positive_int("spread", spread)
    if burn_in < 0:
        raise ValueError(f"burn_in must be >= 0, got {burn_in}")
    read_at = burn_in + rng.integers(0, spread, n)
    env = VectorCartPole(n, env_seed)
    S = rng.uniform(-START_HALF_WIDTH, START_HALF_WIDTH, (n, 4))
    ring = np.zeros((n, window, 4))
    ring[:, 0] = S
    count = np.zeros(n, dtype=np.int64)   # transitions taken so far
    age = np.zeros(n, dtype=np.int64)
    out_hist = np.zeros((n, window, 4))
    out_valid = np.zeros((n, window), dtype=bool)
    out_age = np.zeros(n, dtype=np.int64)
    done = np.zeros(n, dtype=bool)
    offsets = np.arange(window)

    def capture(mask):
        idx = np.flatnonzero(mask)
        c = count[idx][:, None]
        slots = (c - window + 1 + offsets) % window          # oldest ... newest
        out_hist[idx] = ring[idx[:, None], slots]
        out_valid[idx] = offsets[None, :] >= window - 1 - np.minimum(age[idx], window - 1)[:, None]
        out_age[idx] = age[idx]
        done[idx] = True

    capture((read_at == 0) & ~done)
    while not done.all():
        u = rng.random(n)
        S_next, term, ready = env.step(S, policy.actions(S, u))
        S = np.where(ready[:, None], S_next, S)
        age = np.where(ready, age + 1, age)
        count = np.where(ready, count + 1, count)
        if term.any():
            k = int(term.sum())
            S[term] = rng.uniform(-START_HALF_WIDTH, START_HALF_WIDTH, (k, 4))
            age[term] = 0
        ring[ready, count[ready] % window] = S[ready]
        capture(ready & (count == read_at) & ~done)
    return OnPolicyStates(out_hist[:, -1].copy(), out_hist, out_valid, out_age)


def mc_horizon(gamma: float, tail_tol: float) -> int:
    """Smallest ``H`` with ``gamma^H / (1 - gamma) <= tail_tol``: a rollout cut at ``H`` misses at most
    ``tail_tol`` of discounted return (rewards are at most 1)."""
    gamma = _check_gamma(gamma)
    if not tail_tol > 0.0:
        raise ValueError(f"tail_tol must be > 0, got {tail_tol!r}")
    if gamma == 0.0:
        return 1
    return max(1, math.ceil(math.log(tail_tol * (1.0 - gamma)) / math.log(gamma)))


@dataclass(frozen=True)
class MonteCarloValues:
    """Monte Carlo values: ``values (n,)``, their standard errors ``stderr (n,)`` (sample std over
    rollouts / sqrt(rollouts)), and the truncation: ``horizon`` steps, tail at most ``tail_bound``."""

    values: np.ndarray
    stderr: np.ndarray
    rollouts: int
    horizon: int
    tail_bound: float


def monte_carlo_values(policy: LinearPolicy, states: np.ndarray, rollouts: int, gamma: float,
                       rng: np.random.Generator, *, tail_tol: float = 1e-4, chunk: int = 2**18,
                       env_seed: int = 0, progress=None) -> MonteCarloValues:
    """``V(s) ~ mean over rollouts of sum_{t < min(T, H)} gamma^t r_{t+1}`` for every state, vectorised.

    Every state is copied ``rollouts`` times; the copies run in gymnasium's vectorised CartPole in
    chunks of at most ``chunk`` carts, all steps in lock-step. A chunk is re-packed into a smaller
    env when fewer than ``REPACK_BELOW`` of its carts are still running, so finished rollouts cost little.
    ``progress(done, total)``, if given, is called after each chunk with the rollouts finished so far.
    """
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 4 or not np.all(np.isfinite(states)):
        raise ValueError(f"states must be a finite (n, 4) array, got shape {states.shape}")
    K = _check_positive_int("rollouts", rollouts)
    gamma = _check_gamma(gamma)
    H = mc_horizon(gamma, tail_tol)
    chunk = _check_positive_int("chunk", chunk)
    starts = np.repeat(states, K, axis=0)
    G = np.zeros(starts.shape[0])
    for lo in range(0, starts.shape[0], chunk):
        G[lo: lo + chunk] = _rollout_chunk(policy, starts[lo: lo + chunk], gamma, H, rng, env_seed)
        if progress is not None:
            progress(min(lo + chunk, starts.shape[0]), starts.shape[0])
    G = G.reshape(states.shape[0], K)
    se = G.std(axis=1, ddof=1) / np.sqrt(K) if K > 1 else np.full(states.shape[0], np.nan)
    return MonteCarloValues(G.mean(axis=1), se, K, H, gamma**H / (1.0 - gamma))


def _rollout_chunk(policy, starts, gamma, H, rng, env_seed):
    """Discounted returns of rollouts from ``starts (N, 4)`` cut at ``H`` steps.

    A finished rollout's row stays in the env (gymnasium autoresets it on the next call; we ignore
    it through ``running``) until fewer than ``REPACK_BELOW`` of the rows run, then the running rows are copied into
    a fresh, smaller env.
    """
    N = starts.shape[0]
    G = np.zeros(N)
    idx = np.arange(N)                       # which rollout each env row holds
    G_rows = np.zeros(N)                     # return accumulated by each env row since the last re-pack
    running = np.ones(N, dtype=bool)
    env = make_vector_cartpole(N, env_seed)
    base = env.unwrapped
    base.state = np.ascontiguousarray(starts.T)
    disc = 1.0
    for _ in range(H):
        a = policy.actions(base.state.T, rng.random(idx.shape[0]))
        _, _, terminated, _, _ = env.step(a)
        G_rows += disc * running  # reward 1 on every step of a running rollout, the terminating one too
        disc *= gamma
        running &= ~terminated
        n_running = int(running.sum())
        if n_running == 0:
            break
        if n_running < REPACK_BELOW * idx.shape[0]:
            G[idx] += G_rows
            state = base.state[:, running]
            idx, G_rows = idx[running], np.zeros(n_running)
            running = np.ones(n_running, dtype=bool)
            env = make_vector_cartpole(n_running, env_seed)
            base = env.unwrapped
            base.state = np.ascontiguousarray(state)
    G[idx] += G_rows
    return G
