"""Rollouts: the one environment runner of every trainer, and episodes of a trained policy.

``EnvRunner`` plays ``n`` envs (one for PPO) with CleanRL's wrappers done by hand (clip action,
normalise observation, scale reward) plus sensor noise; ``EnvRunner.collect`` returns PPO's typed
``Rollout``, ``EnvRunner.step`` one ``StepResult`` of every env. ``PolicyEpisode``
plays one episode of the deterministic policy a = clip(mu(s)) and lets the caller look at the
simulator before every step (``experiments.mujoco_beta`` records the gait that way);
``evaluate_policy`` runs several.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .distributions import gaussian_log_prob
from .common import frozen_copy
from .envs import env_state, make_env, set_env_state
from .normalize import ObservationNormalizer, RewardScaler

__all__ = ["Rollout", "StepResult", "EnvRunner", "PolicyEpisode", "evaluate_policy"]


@dataclass
class Rollout:
    """One rollout of T steps. obs are what the networks saw (normalised, clipped, plus noise)."""
    obs: np.ndarray            # [T, obs_dim]
    actions: np.ndarray        # [T, A] unclipped samples
    means: np.ndarray          # [T, A] mu(s_t) at sampling time
    logp: np.ndarray           # [T] log pi_old(a_t | s_t)
    rewards: np.ndarray        # [T] scaled rewards (float64)
    terminated: np.ndarray     # [T] bool
    truncated: np.ndarray      # [T] bool
    episode_start: np.ndarray  # [T] bool: s_t is the first observation of an episode
    heads: np.ndarray          # [T, H] critic nets' outputs at s_t
    next_heads: np.ndarray     # [T, H] critic nets' outputs at the true next observation s'_t
    episodes: list = field(default_factory=list)   # (step, raw return, length) finished in this rollout


@dataclass
class StepResult:
    """What one step of every env returns (arrays over the ``n`` envs)."""
    obs: np.ndarray          # [n, D] next observation each env's policy sees (first obs of a new episode after a reset)
    rewards: np.ndarray      # [n] scaled rewards (float64)
    terminated: np.ndarray   # [n] bool
    truncated: np.ndarray    # [n] bool
    final_obs: np.ndarray    # [n, D] the true next observation s' (differs from obs only where the episode ended)
    episodes: list           # (global step, raw return, length) of episodes finished in this step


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
    block per vector step. ``obs`` [n, D] and ``episode_start`` [n] describe the current step; the
    episode statistics are kept between rollouts. ``step`` steps every env once; ``collect`` runs
    PPO's rollout of one env with the fused forward. ``envs[0]`` (``env``) is where the trained
    policy is evaluated. Built once per run (``from_config``).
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
        self.n = int(n_envs)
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
        for i, env in enumerate(self.envs):
            raw, _ = env.reset(seed=int(seeds[i]))
            self.obs[i] = self.obs_norm(raw)                   # an episode's first obs: no noise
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
        n, D = self.n, self.obs_dim
        acts = np.minimum(np.maximum(actions, self.low), self.high)
        noise = self.noise * self.noise_rng.standard_normal((n, D)) if self.noise > 0 else None
        obs = np.empty((n, D), self.dtype)
        final = np.empty((n, D), self.dtype)
        rewards = np.empty(n, np.float64)
        term = np.zeros(n, bool)
        trunc = np.zeros(n, bool)
        starts = np.zeros(n, bool)
        episodes = []
        scaler = self.rew_scale
        for i, env in enumerate(self.envs):
            raw, r, te, tr, _ = env.step(acts[i])
            self.ep_return[i] += r
            self.ep_length[i] += 1
            scaler.ret = self.returns[i]
            rewards[i] = scaler(r, te)
            self.returns[i] = scaler.ret
            z = self.obs_norm(raw)
            if noise is not None:
                z += noise[i]
            final[i] = z
            if te or tr:
                term[i], trunc[i] = te, tr
                episodes.append((int(step0) + i + 1, float(self.ep_return[i]), self.ep_length[i]))
                self.ep_return[i], self.ep_length[i] = 0.0, 0
                raw, _ = env.reset()
                obs[i] = self.obs_norm(raw)                    # an episode's first obs: no noise
                starts[i] = True
            else:
                obs[i] = z
        self.obs, self.episode_start = obs, starts
        return StepResult(obs.copy(), rewards, term, trunc, final, episodes)

    def collect(self, agent, num_steps: int, rng: np.random.Generator, step0: int = 0) -> Rollout:
        """PPO's rollout: the current policy for ``num_steps`` steps of the one env (n = 1), with the
        fused forward (refreshed first) giving mu and the critic's heads in one pass per step.

        The arithmetic is ``step``'s for n = 1 (the same normaliser, scaler and noise stream), one
        observation vector at a time.
        """
        if self.n != 1:
            raise ValueError(f"collect steps one env; this runner has n_envs={self.n} (use step)")
        T, A, H = num_steps, self.act_dim, agent.n_heads
        dt = self.dtype
        fused = agent.fused
        fused.refresh()
        env, obs_norm, rew_scale = self.envs[0], self.obs_norm, self.rew_scale
        low, high = self.low, self.high
        log_std = agent.actor.log_std.copy()
        eps = rng.standard_normal((T, A)).astype(dt)
        scaled = eps * np.exp(log_std)                         # a_t = mu(s_t) + sigma * eps_t
        noisy = self.noise > 0
        noise = self.noise * self.noise_rng.standard_normal((T, self.obs_dim)) if noisy else None

        obs_buf = np.empty((T, self.obs_dim), dt)
        act_buf = np.empty((T, A), dt)
        mean_buf = np.empty((T, A), dt)
        heads = np.empty((T, H), dt)
        next_heads = np.empty((T, H), dt)
        rewards = np.empty(T, np.float64)
        terms = np.zeros(T, bool)
        truncs = np.zeros(T, bool)
        starts = np.zeros(T, bool)
        episodes = []
        obs = self.obs[0]
        starts[0] = self.episode_start[0]
        ep_ret, ep_len = self.ep_return[0], self.ep_length[0]
        rew_scale.ret = self.returns[0]
        for t in range(T):
            out = fused.forward1(obs)
            obs_buf[t] = obs
            mu = out[:A]
            mean_buf[t] = mu
            heads[t] = out[A:]
            a = mu + scaled[t]
            act_buf[t] = a
            raw, r, term, trunc, _ = env.step(np.minimum(np.maximum(a, low), high))
            ep_ret += r
            ep_len += 1
            rewards[t] = rew_scale(r, term)
            z = obs_norm(raw)
            if noisy:
                z += noise[t]
            obs = z.astype(dt)
            if term or trunc:
                terms[t], truncs[t] = term, trunc
                next_heads[t] = fused.forward1(obs)[A:]        # V of the true final observation
                episodes.append((step0 + t + 1, float(ep_ret), ep_len))
                ep_ret, ep_len = 0.0, 0
                raw, _ = env.reset()
                obs = obs_norm(raw).astype(dt)                 # an episode's first obs: no noise
                if t + 1 < T:
                    starts[t + 1] = True
        done = terms | truncs
        next_heads[:-1][~done[:-1]] = heads[1:][~done[:-1]]
        if not done[-1]:
            next_heads[-1] = fused.forward1(obs)[A:]
        self.obs, self.episode_start = obs[None].copy(), np.array([done[-1]])
        self.ep_return[0], self.ep_length[0], self.returns[0] = ep_ret, ep_len, rew_scale.ret
        logp, _ = gaussian_log_prob(act_buf, mean_buf, log_std)
        return Rollout(obs_buf, act_buf, mean_buf, logp, rewards, terms, truncs, starts, heads,
                       next_heads, episodes)

    def close(self) -> None:
        for env in self.envs:
            env.close()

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
            for i, env in enumerate(self.envs):
                raw, _ = env.reset()
                self.obs[i] = self.obs_norm(raw)
            self.episode_start = np.ones(self.n, bool)
            self.ep_return, self.ep_length = [0.0] * self.n, [0] * self.n


class PolicyEpisode:
    """One episode of the deterministic policy a = clip(mu(s)), to iterate over step by step.

    Iterating yields ``(t, z_t, out_t)`` with the env still in state s_t: z_t the observation the
    networks see (normalised with frozen statistics, plus sensor noise sigma * N(0, 1) from ``rng``
    except on the first observation, as in training) and out_t the fused outputs (mu, then the
    critic's heads). The env then steps with clip(mu). Afterwards ``rewards``, ``total``, ``length``
    and ``terminated`` describe the episode. The env is reset with ``seed`` and not closed.
    """

    def __init__(self, env, agent, obs_norm: ObservationNormalizer, seed: int, noise: float = 0.0,
                 rng: Optional[np.random.Generator] = None, max_steps: Optional[int] = None):
        if noise > 0 and rng is None:
            raise ValueError("rng must be a numpy Generator when noise > 0")
        self.env, self.agent, self.norm = env, agent, obs_norm
        self.seed, self.noise, self.rng, self.max_steps = int(seed), float(noise), rng, max_steps
        self.rewards, self.total, self.length, self.terminated = [], 0.0, 0, False

    def __iter__(self):
        env, agent, norm = self.env, self.agent, self.norm
        dt, A = agent.params.dtype, agent.act_dim
        low, high = env.action_space.low, env.action_space.high
        agent.fused.refresh()
        raw, _ = env.reset(seed=self.seed)
        done = False
        while not done and (self.max_steps is None or self.length < self.max_steps):
            z = norm(raw)
            if self.noise > 0 and self.length > 0:
                z += self.noise * self.rng.standard_normal(z.shape)
            out = agent.fused.forward1(z.astype(dt))
            yield self.length, z, out
            raw, r, term, trunc, _ = env.step(np.clip(out[:A], low, high))
            self.rewards.append(float(r))
            self.total += r
            self.length += 1
            self.terminated = bool(term)
            done = term or trunc


def evaluate_policy(env, agent, obs_norm: ObservationNormalizer, episodes: int, seed: int,
                    noise: float = 0.0, noise_rng: Optional[np.random.Generator] = None):
    """(returns, lengths) of ``episodes`` episodes of the deterministic policy a = clip(mu(s)).

    Observation statistics are frozen at their training values; sensor noise, if any, is applied as
    in training. Episode i resets ``env`` with seed ``seed + i``.
    """
    norm = frozen_copy(obs_norm)
    returns, lengths = [], []
    for i in range(episodes):
        ep = PolicyEpisode(env, agent, norm, int(seed) + i, noise, noise_rng)
        for _ in ep:
            pass
        returns.append(float(ep.total))
        lengths.append(ep.length)
    return returns, lengths
