"""Parameter counts of the deep agents, and the width of a PPO with about R-PPO's count ("larger PPO").

The paper checks that R-PPO's gain is not just its extra parameters (the beta network) by comparing
with "a larger network for PPO"; ``matching_ppo_width`` picks the H of a PPO with H-H actor and critic
whose count is nearest R-PPO's (actor + V + beta, each 64-64). Counts are of the real agents, built
with the same constructors as training (``ppo.make_agent``, ``recurrent_policy.make_recurrent_agent``),
so they include every weight, bias and the log std. Train that PPO with ``PPOConfig(hidden=(H, H))``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["COUNTED", "param_count", "matching_ppo_width", "env_dims"]

COUNTED = ("ppo", "rppo", "gru_ppo")


def param_count(obs_dim: int, act_dim: int, algo: str = "ppo", hidden=(64, 64), gru_hidden: int = 64) -> int:
    """Number of trained parameters of ``algo``'s agent: "ppo" (actor + V), "rppo" (actor + V + beta),
    "gru_ppo" (GRU actor of width ``gru_hidden`` + MLP V of ``hidden``)."""
    from .ppo import PPOConfig, make_agent
    from .recurrent_policy import RecurrentPPOConfig, make_recurrent_agent
    from .rppo import RecurrentCritic

    if algo not in COUNTED:
        raise ValueError(f"algo must be one of {COUNTED}, got {algo!r}")
    rng = np.random.default_rng(0)
    if algo == "gru_ppo":
        cfg = RecurrentPPOConfig(hidden=tuple(hidden), gru_hidden=int(gru_hidden))
        return make_recurrent_agent(obs_dim, act_dim, cfg, rng).params.size
    cfg = PPOConfig(hidden=tuple(hidden))
    if algo == "rppo":
        return make_agent(obs_dim, act_dim, cfg, rng, RecurrentCritic).params.size
    return make_agent(obs_dim, act_dim, cfg, rng).params.size


def matching_ppo_width(obs_dim: int, act_dim: int, target: int) -> int:
    """The H >= 1 whose PPO (H-H actor and critic) count 2H^2 + (2D + A + 5)H + 2A + 1 is nearest ``target``.

    D = obs_dim, A = act_dim (the closed form is checked against ``param_count``); ties go to the
    smaller H.
    """
    if isinstance(target, bool) or not isinstance(target, (int, np.integer)) or target < 1:
        raise ValueError(f"target must be a positive integer parameter count, got {target!r}")
    count = lambda H: 2 * H * H + (2 * obs_dim + act_dim + 5) * H + 2 * act_dim + 1
    H = 1
    while count(H + 1) <= target:
        H += 1
    return H if target - count(H) <= count(H + 1) - target else H + 1


def env_dims(env_id: str, observe: str = "all") -> tuple[int, int]:
    """(observation size, action size) of a gymnasium env id, observing ``observe`` (``make_env``)."""
    from .envs import make_env

    env = make_env(env_id, observe)
    dims = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    return dims
