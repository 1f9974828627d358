"""Several gymnasium envs stepped in turn, as one vector env, with PPO's normalisation and sensor noise.

``EnvStreams`` is what the A2C and recurrent-policy baselines step. It does what ``ppo.EnvRunner``
does for one env, for ``n`` envs at once:

* actions are clipped to the action box at the env only;
* observations are normalised with ONE running mean / variance shared by all envs (as the vector
  normaliser of the authors' A2C/PPO code), merged one observation at a time in env order, clipped at
  +-``obs_clip``;
* rewards are divided by the standard deviation of the discounted return, one return per env and one
  shared running variance (``normalize.RewardScaler``, its return swapped per env), clipped at
  +-``reward_clip``;
* sensor noise ``noise * N(0, 1)`` is added after normalisation to every observation an env step
  returns, never to an episode's first observation; the statistics come from the clean observations.

With ``n = 1`` the arithmetic is the same as ``ppo.EnvRunner``'s (same normaliser and scaler objects,
same order of operations).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .envs import env_state, make_env, set_env_state
from .normalize import ObservationNormalizer, RewardScaler

__all__ = ["EnvStreams", "StepResult"]


@dataclass
class StepResult:
    """What one vector step returns (arrays over the ``n`` envs)."""
    obs: np.ndarray          # [n, D] next observation each env's policy sees (first obs of a new episode after a reset)
    rewards: np.ndarray      # [n] scaled rewards (float64)
    terminated: np.ndarray   # [n] bool
    truncated: np.ndarray    # [n] bool
    final_obs: np.ndarray    # [n, D] the true next observation s' (differs from obs only where the episode ended)
    episodes: list           # (global step, raw return, length) of episodes finished in this step


class EnvStreams:
    """``n`` envs of ``env_id`` stepped one after another (see the module docstring).

    ``env_rng`` draws each env's reset seed once; ``noise_rng`` draws the sensor noise, one
    [n, D] block per vector step. ``obs`` [n, D] and ``episode_start`` [n] describe the current step.
    """

    def __init__(self, env_id: str, n_envs: int, *, gamma: float, obs_clip: float, reward_clip: float,
                 noise: float, dtype, env_rng: np.random.Generator, noise_rng: np.random.Generator,
                 observe: str = "all"):
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        self.envs = [make_env(env_id, observe) for _ in range(int(n_envs))]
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
        """Restore ``state()``; a non-MuJoCo env cannot be restored, so every env starts a fresh episode."""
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

    def close(self) -> None:
        for env in self.envs:
            env.close()
