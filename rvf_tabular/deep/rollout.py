"""Rollouts: the one collector of every trainer, the environment runner it steps, and episodes of a
trained policy.

``EnvRunner`` plays ``n`` envs as one vector env (one for the PPO family, 16 for A2C) with
CleanRL's wrappers done by hand (clip action, normalise observation, scale reward) plus sensor
noise. ``EnvRunner.collect(policy, T, rng, step0, state)`` is the one collect loop: T steps of
every env with a ``Policy`` (the fused MLP agent of PPO, R-PPO and A2C, or the GRU agent, whose
recurrent state it carries and records), returning a typed ``Rollout``: one dataclass of arrays,
time first ([T, n, ...]), as Stable-Baselines3's rollout buffer; ``Rollout.env(i)`` is one env's
steps. ``EnvRunner.step`` steps every env once with given actions (the same code as a collection
step). ``PolicyEpisode`` plays one episode of the deterministic policy a = clip(mu) and lets the
caller look at the simulator before every step (``experiments.mujoco_beta`` records the gait that
way); ``evaluate_policy`` runs several, for every algorithm.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional, Protocol

import numpy as np

from .distributions import gaussian_log_prob
from .common import frozen_copy
from .envs import EnvFault, checked_reset, checked_step, env_fault, env_state, make_env, set_env_state
from .normalize import ObservationNormalizer, RewardScaler

__all__ = ["Policy", "Rollout", "StepResult", "EnvRunner", "PolicyEpisode", "evaluate_policy"]

_REWARDS, _FLAGS = (float, np.float64), (bool, np.bool_)     # what gymnasium's envs return: no check needed


class Policy(Protocol):
    """What the collector and ``PolicyEpisode`` ask of an agent (``ppo.Agent``,
    ``recurrent_policy.RecurrentAgent``): a Gaussian policy N(mu, sigma^2) and the critic's outputs.

      params, act_dim, n_heads  the flat parameters (their dtype), the action size, the number of
                                critic outputs per state (the "heads": V, and beta's logit for V^beta)
      log_std                   log sigma (fixed during a rollout)
      values_after              False: ``act`` gives the heads with the action (one fused forward a
                                step; the final observation's at once); True: the heads are computed
                                after the rollout by ``heads``, over all its states in one batch
      begin()                   before a rollout or an episode (e.g. refresh the fused networks)
      initial_state(n)          the recurrent state of n fresh envs, None for a feed-forward policy
      act(obs [n, D], start [n] bool, state) -> (mu [n, A], heads [n, H] or None, state)
                                one step; ``start`` marks an episode's first observation (a
                                recurrent policy resets its state there)
      heads(obs [k, D]) -> [k, H]
    """

    act_dim: int
    n_heads: int
    values_after: bool

    def begin(self) -> None: ...
    def initial_state(self, n: int): ...
    def act(self, obs: np.ndarray, start: np.ndarray, state): ...
    def heads(self, obs: np.ndarray) -> np.ndarray: ...


@dataclass
class Rollout:
    """T steps of n envs, time first ([T, n, ...]); ``env(i)`` drops the env axis ([T, ...]).

    obs are what the networks saw (normalised, clipped, plus noise), in the parameters' dtype.
    """
    obs: np.ndarray            # [T, n, D]
    actions: np.ndarray        # [T, n, A] unclipped samples
    means: np.ndarray          # [T, n, A] mu at sampling time
    logp: np.ndarray           # [T, n] log pi_old(a_t | .)
    rewards: np.ndarray        # [T, n] scaled rewards (float64)
    terminated: np.ndarray     # [T, n] bool
    truncated: np.ndarray      # [T, n] bool
    episode_start: np.ndarray  # [T, n] bool: obs t is the first observation of an episode
    heads: np.ndarray          # [T, n, H] critic outputs at s_t
    next_heads: np.ndarray     # [T, n, H] critic outputs at the true next observation s'_t
    episodes: list = field(default_factory=list)   # (global step, raw return, length) finished here
    states: Optional[np.ndarray] = None     # [T, n, S] a recurrent policy's state entering step t (before
                                            # the reset at an episode start); None for a feed-forward one
    final_state: Optional[np.ndarray] = None   # [n, S] its state after the last step (the next rollout's)

    def env(self, i: int) -> "Rollout":
        """Env i's steps alone: every array with the env axis dropped ([T, ...] views), e.g. the one
        env of the PPO family; ``episodes`` are the rollout's."""
        def pick(f):
            x = getattr(self, f.name)
            if f.name == "episodes" or x is None:
                return x
            return x[i] if f.name == "final_state" else x[:, i]
        return Rollout(**{f.name: pick(f) for f in dataclasses.fields(self)})


@dataclass
class StepResult:
    """What one step of every env returns (arrays over the ``n`` envs)."""
    obs: np.ndarray          # [n, D] next observation each env's policy sees (first obs of a new episode after a reset)
    rewards: np.ndarray      # [n] scaled rewards (float64)
    terminated: np.ndarray   # [n] bool
    truncated: np.ndarray    # [n] bool
    final_obs: np.ndarray    # [n, D] the true next observation s' (differs from obs only where the episode ended)
    episodes: list           # (global step, raw return, length) of episodes finished in this step


class _Steps:
    """What a collection of T steps of n envs fills step by step (``EnvRunner._advance``): the
    observations (T + 1 rows: the one after the last step too), the final observations where an
    episode ended, rewards, flags, episode starts (T + 1 rows), finished episodes; ``noise`` [T, n, D]
    is the sensor noise to add (None without)."""

    def __init__(self, T: int, n: int, D: int, dtype, noise: Optional[np.ndarray]):
        self.obs = np.empty((T + 1, n, D), dtype)
        self.final_obs = np.empty((T, n, D), dtype)
        self.rewards = np.empty((T, n), np.float64)
        self.terminated = np.zeros((T, n), bool)
        self.truncated = np.zeros((T, n), bool)
        self.starts = np.zeros((T + 1, n), bool)
        self.episodes: list = []
        self.noise = noise

    def next_obs(self) -> np.ndarray:
        """s'_t of every step: obs t+1, or the final observation where the episode ended."""
        done = self.terminated | self.truncated
        out = self.obs[1:].copy()
        out[done] = self.final_obs[done]
        return out


class EnvRunner:
    """``n`` envs of ``env_id`` stepped one after another, as one vector env, with CleanRL's wrappers done
    by hand (n = 1 for PPO, 16 for A2C):

    * actions are clipped to the action box at the env only;
    * observations are normalised with ONE running mean / variance shared by all envs (as the vector
      normaliser of the authors' A2C/PPO code), merged one observation at a time in env order,
      clipped at +-``obs_clip``;
    * rewards are divided by the standard deviation of the discounted return, one return per env
      and one shared running variance (``normalize.RewardScaler``, its return swapped per env),
      clipped at +-``reward_clip``;
    * sensor noise ``noise * N(0, 1)`` is added after normalisation to every observation an env step
      returns, never to an episode's first observation; the statistics come from the clean ones.

    ``env_rng`` draws each env's reset seed once; ``noise_rng`` draws the sensor noise, one [n, D]
    block per vector step (drawn for a whole collection at once: the same numbers). ``obs`` [n, D] and
    ``episode_start`` [n] describe the current step; the episode statistics are kept between
    rollouts. ``collect`` runs a policy for T steps, ``step`` steps every env once with given
    actions; both through ``_advance``. ``envs[0]`` (``env``) is where the trained policy is
    evaluated. Built once per run (``from_config``).
    """

    def __init__(self, env_id: str, n_envs: int = 1, *, gamma: float, obs_clip: float, reward_clip: float,
                 noise: float, dtype, env_rng: np.random.Generator, noise_rng: np.random.Generator,
                 observe: str = "all"):
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        self.envs = []
        try:
            for _ in range(int(n_envs)):
                self.envs.append(make_env(env_id, observe))
        except ValueError:
            self.close()
            raise
        self.n, self.env_id = int(n_envs), env_id
        sp = self.envs[0]
        self.obs_dim = sp.observation_space.shape[0]
        self.act_dim = sp.action_space.shape[0]
        self.dtype = np.dtype(dtype)
        self.low = sp.action_space.low.astype(self.dtype)
        self.high = sp.action_space.high.astype(self.dtype)
        self.noise, self.noise_rng = float(noise), noise_rng
        self.obs_norm = ObservationNormalizer((self.obs_dim,), clip=obs_clip)
        self.rew_scale = RewardScaler(gamma, clip=reward_clip)
        self.returns = [0.0] * self.n                          # each env's discounted return G
        seeds = env_rng.integers(2**31 - 1, size=self.n)
        self.obs = np.empty((self.n, self.obs_dim), self.dtype)
        for i in range(self.n):
            self.obs[i] = self.obs_norm(self._reset(i, seed=int(seeds[i])))   # an episode's first obs: no noise
        self.episode_start = np.ones(self.n, bool)
        self.ep_return = [0.0] * self.n
        self.ep_length = [0] * self.n

    @classmethod
    def from_config(cls, env_id: str, cfg, env_rng: np.random.Generator, noise_rng: np.random.Generator,
                    n_envs: int = 1) -> "EnvRunner":
        """The runner of a training config (gamma, obs_clip, reward_clip, noise, dtype, observe)."""
        return cls(env_id, n_envs, gamma=cfg.gamma, obs_clip=cfg.obs_clip, reward_clip=cfg.reward_clip,
                   noise=cfg.noise, dtype=cfg.dtype, env_rng=env_rng, noise_rng=noise_rng, observe=cfg.observe)

    @property
    def env(self):
        """The first env (the only one when n = 1)."""
        return self.envs[0]

    def step(self, actions: np.ndarray, step0: int) -> StepResult:
        """Step every env once with ``actions`` [n, A]; ``step0`` is the global step before this call.

        Env i's step is global step step0 + i + 1 (envs are stepped in turn). Finished episodes are
        reset at once; ``self.obs`` / ``self.episode_start`` then describe the next step.
        """
        noise = self.noise * self.noise_rng.standard_normal((1, self.n, self.obs_dim)) if self.noise > 0 else None
        steps = _Steps(1, self.n, self.obs_dim, self.dtype, noise)
        steps.obs[0], steps.starts[0] = self.obs, self.episode_start
        acts = np.minimum(np.maximum(actions, self.low), self.high)
        self._advance(steps, 0, acts, step0)
        self._check_finite(steps, 1, acts[None], step0)
        self.obs, self.episode_start = steps.obs[1].copy(), steps.starts[1].copy()
        return StepResult(steps.obs[1].copy(), steps.rewards[0], steps.terminated[0], steps.truncated[0],
                          steps.next_obs()[0], steps.episodes)

    def _reset(self, i: int, seed=None) -> np.ndarray:
        """Reset env i (with ``seed`` if given); its first observation, checked (``EnvFault`` if the
        env raises or returns what gymnasium's API does not: ``envs.checked_reset``)."""
        try:
            out = self.envs[i].reset() if seed is None else self.envs[i].reset(seed=seed)
        except Exception as e:                                 # the env's own failure: one line naming it
            raise env_fault(self.env_id, "reset", e) from e
        raw = checked_reset(self.env_id, out, (self.obs_dim,))
        if not np.isfinite(raw).all():
            raise EnvFault(f"env {self.env_id!r}: reset returned a non-finite observation, expected finite numbers")
        return raw

    def _check_finite(self, steps: _Steps, T: int, acts: np.ndarray, step0: int) -> None:
        """``EnvFault`` if an env returned a non-finite observation or reward for a finite action in
        the T steps of ``steps`` (the first such step named); a non-finite action is the policy's
        (a divergence, which the training loop reports)."""
        bad_obs = ~np.isfinite(steps.obs[1:T + 1]).all(axis=2)             # [T, n]: obs after step t
        done = steps.terminated[:T] | steps.truncated[:T]
        bad_final = done & ~np.isfinite(steps.final_obs[:T]).all(axis=2)
        bad_reward = ~np.isfinite(steps.rewards[:T])
        bad = bad_obs | bad_final | bad_reward
        if not bad.any():
            return
        t, i = divmod(int(np.flatnonzero(bad)[0]), self.n)
        if not np.isfinite(acts[:t + 1]).all():
            return
        what = "reward" if bad_reward[t, i] else "observation"
        raise EnvFault(f"env {self.env_id!r}: step returned a non-finite {what} at step "
                       f"{int(step0) + self.n * t + i + 1} (after a finite action), expected finite numbers")

    def _advance(self, steps: _Steps, t: int, acts: np.ndarray, step0: int) -> list:
        """Step env i with the clipped action acts[i], each in turn: step t of ``steps`` (its obs row
        t + 1 is written); an ended episode is recorded and its env reset at once. Env i's step is
        global step step0 + n t + i + 1. Returns the envs whose episode ended, in order. An env that
        raises, or returns an observation of another shape, is an ``EnvFault``."""
        nxt, rewards, scaler, norm, ended = steps.obs[t + 1], steps.rewards[t], self.rew_scale, self.obs_norm, []
        noise = None if steps.noise is None else steps.noise[t]
        ep_return, ep_length, returns, shape = self.ep_return, self.ep_length, self.returns, (self.obs_dim,)
        for i, env in enumerate(self.envs):
            try:
                out = env.step(acts[i])
            except Exception as e:                             # the env's own failure: one line naming it
                raise env_fault(self.env_id, "step", e) from e
            try:
                raw, r, te, tr, _ = out
                usual = (raw.__class__ is np.ndarray and raw.shape == shape and raw.dtype.kind == "f"
                         and r.__class__ in _REWARDS and te.__class__ in _FLAGS and tr.__class__ in _FLAGS)
            except (TypeError, ValueError, AttributeError):
                usual = False
            if not usual:                                      # check it (``envs.checked_step``)
                raw, r, te, tr = checked_step(self.env_id, out, shape)
            ep_return[i] += r
            ep_length[i] += 1
            scaler.ret = returns[i]
            rewards[i] = scaler(r, te)
            returns[i] = scaler.ret
            z = norm(raw)
            if noise is not None:
                z += noise[i]
            if te or tr:
                ended.append(i)
                steps.final_obs[t, i] = z
                steps.terminated[t, i], steps.truncated[t, i] = te, tr
                steps.episodes.append((int(step0) + self.n * t + i + 1, float(ep_return[i]), ep_length[i]))
                ep_return[i], ep_length[i] = 0.0, 0
                nxt[i] = norm(self._reset(i))                  # an episode's first obs: no noise
                steps.starts[t + 1, i] = True
            else:
                nxt[i] = z
        return ended

    def collect(self, policy: Policy, num_steps: int, rng: np.random.Generator, step0: int = 0,
                state=None) -> Rollout:
        """The one collect loop: ``policy`` (a ``Policy``) for ``num_steps`` steps of every env.

        a_t = mu_t + sigma * eps_t, eps from ``rng`` (one [T, n, A] draw); the envs step with
        clip(a_t). ``state`` is a recurrent policy's state entering the first step (None for a
        feed-forward one); the rollout records it at every step and after the last. The critic's
        heads come with the action, or after the loop (``Policy.values_after``); ``step0`` is the
        global step before the rollout.
        """
        T, n, A, dt = int(num_steps), self.n, self.act_dim, self.dtype
        policy.begin()
        log_std = np.array(policy.log_std)
        scaled = rng.standard_normal((T, n, A)).astype(dt) * np.exp(log_std)
        noise = self.noise * self.noise_rng.standard_normal((T, n, self.obs_dim)) if self.noise > 0 else None
        steps = _Steps(T, n, self.obs_dim, dt, noise)
        steps.obs[0], steps.starts[0] = self.obs, self.episode_start
        means, actions = np.empty((T, n, A), dt), np.empty((T, n, A), dt)
        heads = np.empty((T, n, policy.n_heads), dt)
        next_heads = np.empty_like(heads)
        states = None if state is None else np.empty((T, *np.shape(state)), dt)
        with_action, act, advance = not policy.values_after, policy.act, self._advance
        low, high = np.broadcast_to(self.low, (n, A)).copy(), np.broadcast_to(self.high, (n, A)).copy()
        obs, starts = steps.obs, steps.starts
        for t in range(T):
            if states is not None:
                states[t] = state
            mu, hd, state = act(obs[t], starts[t], state)
            means[t] = mu
            if with_action:
                heads[t] = hd
            a = np.add(mu, scaled[t], out=actions[t])
            ended = advance(steps, t, np.minimum(np.maximum(a, low), high), step0)
            if ended and with_action:                   # V of the true final observations
                next_heads[t, ended] = policy.heads(steps.final_obs[t, ended])
        self._check_finite(steps, T, actions, step0)
        self._next_heads(policy, steps, heads, next_heads, with_action)
        self.obs, self.episode_start = steps.obs[T].copy(), steps.starts[T].copy()
        logp = gaussian_log_prob(actions.reshape(T * n, A), means.reshape(T * n, A), log_std)[0].reshape(T, n)
        return Rollout(steps.obs[:T], actions, means, logp, steps.rewards, steps.terminated, steps.truncated,
                       steps.starts[:T], heads, next_heads, steps.episodes, states, state)

    @staticmethod
    def _next_heads(policy: Policy, steps: _Steps, heads: np.ndarray, next_heads: np.ndarray,
                    with_action: bool) -> None:
        """The heads at s'_t after the loop: those of step t+1 inside an episode, the policy's on the
        observation after the last step (on every env at once); with ``values_after`` also the heads
        of every state, in one batch, and of the final observations, in another."""
        T = heads.shape[0]
        done = steps.terminated | steps.truncated
        last = steps.obs[T]
        if with_action:
            inside = ~done[:-1]
            next_heads[:-1][inside] = heads[1:][inside]
            tail = ~done[-1]
            if tail.any():
                next_heads[-1][tail] = policy.heads(last)[tail]
            return
        heads[...] = policy.heads(steps.obs[:T].reshape(T * last.shape[0], -1)).reshape(heads.shape)
        next_heads[:-1] = heads[1:]
        next_heads[-1] = policy.heads(last)
        if done.any():
            next_heads[done] = policy.heads(steps.final_obs[done])

    def close(self, quiet: bool = False) -> None:
        """Close every env; the first env whose ``close`` raises is an ``EnvFault`` afterwards (none
        with ``quiet``: the runner is closed while another error is on its way)."""
        fault = None
        for env in self.envs:
            try:
                env.close()
            except Exception as e:                             # the env's own failure: one line naming it
                fault = fault or env_fault(self.env_id, "close", e)
        if fault is not None and not quiet:
            raise fault

    # checkpointing ------------------------------------------------------------------------------
    def state(self) -> tuple[dict, dict]:
        """(JSON-able meta, arrays) to continue exactly, including each env's simulator if MuJoCo."""
        snaps = [env_state(env) for env in self.envs]
        exact = all(sn is not None for sn in snaps)
        meta = {"obs_count": self.obs_norm.rms.count, "reward": self.rew_scale.state(),
                "returns": list(self.returns), "episode_start": self.episode_start.tolist(),
                "ep_return": list(self.ep_return), "ep_length": list(self.ep_length),
                "noise_rng": self.noise_rng.bit_generator.state, "env_exact": exact,
                "env": [sn[0] for sn in snaps] if exact else None}
        arrays = {"streams_obs": self.obs, "obs_mean": self.obs_norm.rms.mean, "obs_var": self.obs_norm.rms.var}
        if exact:
            arrays.update({f"env_blob_{i}": sn[1] for i, sn in enumerate(snaps)})
        return meta, arrays

    def load(self, meta: dict, arrays: dict) -> None:
        """Restore ``state()`` (or the one-env format of earlier PPO checkpoints, ``runner_obs``); a
        non-MuJoCo env cannot be restored, so every env then starts a fresh episode."""
        if "runner_obs" in arrays:                             # one env, written before the runners merged
            meta = {**meta, "returns": [meta["reward"]["ret"]], "episode_start": [meta["episode_start"]],
                    "ep_return": [meta["ep_return"]], "ep_length": [meta["ep_length"]],
                    "env": [meta["env"]] if meta["env_exact"] else None}
            arrays = {**arrays, "streams_obs": np.asarray(arrays["runner_obs"])[None]}
            if meta["env_exact"]:
                arrays["env_blob_0"] = arrays["env_blob"]
        if len(meta["returns"]) != self.n:
            raise ValueError(f"the checkpoint's runner has {len(meta['returns'])} envs, this one {self.n}")
        self.obs_norm.rms.load({"mean": arrays["obs_mean"], "var": arrays["obs_var"], "count": meta["obs_count"]})
        self.rew_scale.load(meta["reward"])
        self.returns = [float(x) for x in meta["returns"]]
        self.noise_rng.bit_generator.state = meta["noise_rng"]
        if meta["env_exact"]:
            for i, env in enumerate(self.envs):
                set_env_state(env, meta["env"][i], arrays[f"env_blob_{i}"])
            self.obs = np.asarray(arrays["streams_obs"], dtype=self.dtype).copy()
            self.episode_start = np.asarray(meta["episode_start"], bool)
            self.ep_return = [float(x) for x in meta["ep_return"]]
            self.ep_length = [int(x) for x in meta["ep_length"]]
        else:
            for i in range(self.n):
                self.obs[i] = self.obs_norm(self._reset(i))
            self.episode_start = np.ones(self.n, bool)
            self.ep_return, self.ep_length = [0.0] * self.n, [0] * self.n


class PolicyEpisode:
    """One episode of the deterministic policy a = clip(mu), to iterate over step by step.

    Iterating yields ``(t, z_t, mu_t, heads_t)`` with the env still in state s_t: z_t the
    observation the networks see (normalised with frozen statistics, plus sensor noise
    sigma * N(0, 1) from ``rng`` except on the first observation, as in training), mu_t [A] the
    action mean and heads_t [H] the critic's outputs (None for a ``values_after`` policy). The env
    then steps with clip(mu_t). A recurrent policy starts from its initial state. Afterwards
    ``rewards``, ``total``, ``length`` and ``terminated`` describe the episode. The env is reset with
    ``seed`` and not closed.
    """

    def __init__(self, env, policy: Policy, obs_norm: ObservationNormalizer, seed: int, noise: float = 0.0,
                 rng: Optional[np.random.Generator] = None, max_steps: Optional[int] = None):
        if noise > 0 and rng is None:
            raise ValueError("rng must be a numpy Generator when noise > 0")
        self.env, self.policy, self.norm = env, policy, obs_norm
        self.seed, self.noise, self.rng, self.max_steps = int(seed), float(noise), rng, max_steps
        self.rewards, self.total, self.length, self.terminated = [], 0.0, 0, False

    def __iter__(self):
        env, policy, norm = self.env, self.policy, self.norm
        dt = policy.params.dtype
        low, high = env.action_space.low, env.action_space.high
        env_id, shape = getattr(env.spec, "id", None) or type(env).__name__, env.observation_space.shape
        policy.begin()
        state = policy.initial_state(1)
        raw = self._call(env_id, "reset", shape, env.reset, seed=self.seed)[0]
        done = False
        while not done and (self.max_steps is None or self.length < self.max_steps):
            z = norm(raw)
            if self.noise > 0 and self.length > 0:
                z += self.noise * self.rng.standard_normal(z.shape)
            mu, heads, state = policy.act(z.astype(dt)[None], np.array([self.length == 0]), state)
            yield self.length, z, mu[0], None if heads is None else heads[0]
            raw, r, term, trunc = self._call(env_id, "step", shape, env.step, np.clip(mu[0], low, high))
            self.rewards.append(float(r))
            self.total += r
            self.length += 1
            self.terminated = bool(term)
            done = term or trunc

    @staticmethod
    def _call(env_id: str, method: str, shape: tuple, fn, *args, **kwargs) -> tuple:
        """``fn(*args, **kwargs)`` (the env's step or reset): (obs, reward, terminated, truncated) or
        (obs,), checked (``envs.checked_step`` / ``checked_reset``, finite numbers for a finite action);
        ``EnvFault`` if it raises or returns what gymnasium's API does not."""
        try:
            out = fn(*args, **kwargs)
        except Exception as e:                                 # the env's own failure: one line naming it
            raise env_fault(env_id, method, e) from e
        got = checked_step(env_id, out, shape) if method == "step" else (checked_reset(env_id, out, shape),)
        finite = not args or np.isfinite(args[0]).all()
        for what, x in zip(("observation", "reward"), got[:2]):
            if finite and not np.isfinite(x).all():
                raise EnvFault(f"env {env_id!r}: {method} returned a non-finite {what}, expected finite numbers")
        return got


def evaluate_policy(env, policy: Policy, obs_norm: ObservationNormalizer, episodes: int, seed: int,
                    noise: float = 0.0, noise_rng: Optional[np.random.Generator] = None):
    """(returns, lengths) of ``episodes`` episodes of the deterministic policy a = clip(mu) (``PolicyEpisode``).

    Observation statistics are frozen at their training values; sensor noise, if any, is applied as
    in training. Episode i resets ``env`` with seed ``seed + i``.
    """
    norm = frozen_copy(obs_norm)
    returns, lengths = [], []
    for i in range(episodes):
        ep = PolicyEpisode(env, policy, norm, int(seed) + i, noise, noise_rng)
        for _ in ep:
            pass
        returns.append(float(ep.total))
        lengths.append(ep.length)
    return returns, lengths
