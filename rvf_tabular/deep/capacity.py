"""Parameter counts of the deep agents, and the width of a PPO with about R-PPO's count ("larger PPO").

The paper checks that R-PPO's gain is not just its extra parameters (the beta network) by comparing
with "a larger network for PPO"; ``matching_ppo_width`` picks the H of a PPO with H-H actor and critic
whose count is nearest R-PPO's (actor + V + beta, each 64-64), and ``large_ppo_config`` sets it in a
config (the ``ppo_large`` algorithm). Counts are of the real agents, built with the same
constructors as training (``ppo.make_agent``, ``recurrent_policy.make_recurrent_agent``), so they
include every weight, bias and the log std.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .envs import make_env
from .ppo import PPOConfig, make_agent
from .recurrent_policy import RecurrentPPOConfig, make_recurrent_agent
from .rppo import RecurrentCritic

__all__ = ["COUNTED", "param_count", "matching_ppo_width", "large_ppo_config", "env_dims"]

# the agents counted, by the algorithm names that train them (A2C's are PPO's, R-A2C's R-PPO's)
_AGENTS = {"ppo": "mlp", "a2c": "mlp", "rppo": "beta", "ra2c": "beta", "ppo_large": "large",
           "gru_ppo_window": "gru", "gru_ppo_episode": "gru"}
COUNTED = tuple(_AGENTS)


def param_count(obs_dim: int, act_dim: int, algo: str = "ppo", hidden=(64, 64), gru_hidden: int = 64) -> int:
    """Number of trained parameters of ``algo``'s agent (one of ``COUNTED``): actor + V for ppo / a2c,
    actor + V + beta for rppo / ra2c (each MLP of widths ``hidden``), the GRU actor of width
    ``gru_hidden`` + an MLP V of ``hidden`` for the GRU-policy PPOs, and for ppo_large the PPO of
    ``large_ppo_config``'s widths (``hidden`` unused)."""
    if algo not in COUNTED:
        raise ValueError(f"algo must be one of {COUNTED}, got {algo!r}")
    rng, kind = np.random.default_rng(0), _AGENTS[algo]
    if kind == "gru":
        cfg = RecurrentPPOConfig(hidden=tuple(hidden), gru_hidden=int(gru_hidden))
        return make_recurrent_agent(obs_dim, act_dim, cfg, rng).params.size
    cfg = PPOConfig(hidden=tuple(hidden))
    if kind == "large":
        cfg = large_ppo_config(cfg, obs_dim, act_dim)
    if kind == "beta":
        return make_agent(obs_dim, act_dim, cfg, rng, RecurrentCritic).params.size
    return make_agent(obs_dim, act_dim, cfg, rng).params.size


def matching_ppo_width(obs_dim: int, act_dim: int, target: int) -> int:
    """The H >= 1 whose PPO (H-H actor and critic) count 2H^2 + (2D + A + 5)H + 2A + 1 is nearest ``target``.

    D = obs_dim, A = act_dim (the closed form is checked against ``param_count``); ties go to the
    smaller H.
    """
    if isinstance(target, bool) or not isinstance(target, (int, np.integer)) or target < 1:
        raise ValueError(f"target must be a positive integer parameter count, got {target!r}")
    count = lambda H: 2 * H * H + (2 * obs_dim + act_dim + 5) * H + 2 * act_dim + 1   # noqa: E731
    H = 1
    while count(H + 1) <= target:
        H += 1
    return H if target - count(H) <= count(H + 1) - target else H + 1


def large_ppo_config(cfg, obs_dim: int, act_dim: int):
    """``cfg`` with H-H hidden layers, H the ``matching_ppo_width`` of R-PPO's count at these dims."""
    H = matching_ppo_width(obs_dim, act_dim, param_count(obs_dim, act_dim, "rppo"))
    return dataclasses.replace(cfg, hidden=(H, H))


def env_dims(env_id: str, observe: str = "all") -> tuple[int, int]:
    """(observation size, action size) of a gymnasium env id, observing ``observe`` (``make_env``)."""
    env = make_env(env_id, observe)
    dims = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    return dims
