"""Rollouts: the environment runner that collects PPO's batch, and episodes of a trained policy.

``EnvRunner`` plays one env with CleanRL's wrappers done by hand (clip action, normalise
observation, scale reward) plus sensor noise, and returns a typed ``Rollout``. ``PolicyEpisode``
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
from .envs import env_state, set_env_state
from .normalize import ObservationNormalizer, RewardScaler

__all__ = ["Rollout", "EnvRunner", "PolicyEpisode", "evaluate_policy"]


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


class EnvRunner:
    """One env with CleanRL's wrappers done by hand: clip action, normalise obs, scale reward, + noise.

    Sensor noise sigma * N(0, 1) is added after normalisation and clipping to every observation an
    env step returns, not to the first observation of an episode (as the authors' code does); the
    normaliser's statistics come from the clean observations. Keeps the current observation and
    episode statistics between rollouts (like a vector env).
    """

    def __init__(self, env, cfg, env_seed: int, noise_rng: np.random.Generator):
        self.env, self.cfg = env, cfg
        self.obs_dim = env.observation_space.shape[0]
        self.act_dim = env.action_space.shape[0]
        self.low = env.action_space.low.astype(cfg.dtype)
        self.high = env.action_space.high.astype(cfg.dtype)
        self.obs_norm = ObservationNormalizer((self.obs_dim,), clip=cfg.obs_clip)
        self.rew_scale = RewardScaler(cfg.gamma, clip=cfg.reward_clip)
        self.noise_rng = noise_rng
        self.dtype = np.dtype(cfg.dtype)
        raw, _ = env.reset(seed=int(env_seed))
        self.obs = self._observe(raw, None)                    # an episode's first obs: no noise
        self.episode_start = True
        self.ep_return, self.ep_length = 0.0, 0

    def _noise(self, n: int) -> np.ndarray:
        return self.cfg.noise * self.noise_rng.standard_normal((n, self.obs_dim))

    def _observe(self, raw, noise) -> np.ndarray:
        z = self.obs_norm(raw)
        if noise is not None:
            z += noise
        return z.astype(self.dtype)

    def collect(self, agent, num_steps: int, rng: np.random.Generator, step0: int = 0) -> Rollout:
        """Run the current policy for ``num_steps`` env steps (the fused forward is refreshed first)."""
        T, A, H = num_steps, self.act_dim, agent.n_heads
        dt = self.dtype
        fused = agent.fused
        fused.refresh()
        env, obs_norm, rew_scale = self.env, self.obs_norm, self.rew_scale
        low, high = self.low, self.high
        log_std = agent.actor.log_std.copy()
        eps = rng.standard_normal((T, A)).astype(dt)
        scaled = eps * np.exp(log_std)                         # a_t = mu(s_t) + sigma * eps_t
        noisy = self.cfg.noise > 0
        noise = self._noise(T) if noisy else None              # one per env step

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
        obs = self.obs
        starts[0] = self.episode_start
        ep_ret, ep_len = self.ep_return, self.ep_length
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
        self.obs, self.episode_start = obs, bool(done[-1])
        self.ep_return, self.ep_length = ep_ret, ep_len
        logp, _ = gaussian_log_prob(act_buf, mean_buf, log_std)
        return Rollout(obs_buf, act_buf, mean_buf, logp, rewards, terms, truncs, starts, heads,
                       next_heads, episodes)

    def close(self) -> None:
        self.env.close()

    # checkpointing ------------------------------------------------------------------------------
    def state(self) -> tuple[dict, dict]:
        """(JSON-able meta, arrays) of everything needed to continue, including the env if MuJoCo."""
        meta = {"obs_count": self.obs_norm.rms.count, "reward": self.rew_scale.state(),
                "episode_start": self.episode_start, "ep_return": self.ep_return,
                "ep_length": self.ep_length, "noise_rng": self.noise_rng.bit_generator.state}
        arrays = {"runner_obs": self.obs, "obs_mean": self.obs_norm.rms.mean,
                  "obs_var": self.obs_norm.rms.var}
        snap = env_state(self.env)
        meta["env_exact"] = snap is not None
        if snap is not None:
            meta["env"] = snap[0]
            arrays["env_blob"] = snap[1]
        return meta, arrays

    def load(self, meta: dict, arrays: dict) -> None:
        self.obs_norm.rms.load({"mean": arrays["obs_mean"], "var": arrays["obs_var"],
                                "count": meta["obs_count"]})
        self.rew_scale.load(meta["reward"])
        self.noise_rng.bit_generator.state = meta["noise_rng"]
        if meta["env_exact"]:
            set_env_state(self.env, meta["env"], arrays["env_blob"])
            self.obs = np.asarray(arrays["runner_obs"], dtype=self.dtype)
            self.episode_start = bool(meta["episode_start"])
            self.ep_return, self.ep_length = float(meta["ep_return"]), int(meta["ep_length"])
        else:                                    # cannot continue the episode: start a fresh one
            raw, _ = self.env.reset()
            self.obs = self._observe(raw, None)
            self.episode_start, self.ep_return, self.ep_length = True, 0.0, 0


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
