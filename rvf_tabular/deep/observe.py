"""What the agent observes: the full observation, or only its joint positions or only its velocities.

The standard partially observable MuJoCo benchmark (the "-P" / "-V" tasks) hides the joint
velocities from the policy, so that it must infer them from the history of positions. This module
names the components of the gymnasium observation of each supported task and selects them with an
observation wrapper, before normalisation and sensor noise (so ``--observe`` composes with ``--noise``).

    observe = "all"         the env's own observation (no wrapper: bit for bit the unmasked runs)
              "positions"   every component but the joint velocities
              "velocities"  the joint velocities only

The layouts below are gymnasium's defaults (``exclude_current_positions_from_observation=True``),
checked against the simulator's ``qpos`` / ``qvel`` in the tests:

    task                     obs  positions                         velocities
    Hopper v4/v5              11  0-4   qpos[1:6]  (z, angles)       5-10  qvel[0:6] (clipped to +-10)
    Walker2d v4/v5            17  0-7   qpos[1:9]                    8-16  qvel[0:9] (clipped to +-10)
    HalfCheetah v4/v5         17  0-7   qpos[1:9]                    8-16  qvel[0:9]
    Swimmer v4/v5              8  0-2   qpos[2:5]                    3-7   qvel[0:5]
    InvertedDoublePendulum v4 11  0-4   x, sin, cos of the angles;   5-7   qvel[0:3] (clipped to +-10)
                                  8-10  constraint forces (kept: they are not velocities)
    InvertedDoublePendulum v5  9  0-4, 8 (as v4, one constraint force) 5-7

Every other task refuses an ``observe`` other than "all" with one line.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

__all__ = ["OBSERVATIONS", "LAYOUTS", "observation_indices", "check_observe", "ObservationSubset",
           "select_observation"]

OBSERVATIONS = ("all", "positions", "velocities")

# task family -> {observation size: (number of components, velocity component indices)}
LAYOUTS = {
    "Hopper": {11: (11, range(5, 11))},
    "Walker2d": {17: (17, range(8, 17))},
    "HalfCheetah": {17: (17, range(8, 17))},
    "Swimmer": {8: (8, range(3, 8))},
    "InvertedDoublePendulum": {11: (11, range(5, 8)), 9: (9, range(5, 8))},
}


def _family(env_id: str) -> str:
    """'Hopper' from 'Hopper-v4' (and from 'module:Hopper-v4')."""
    return env_id.split(":")[-1].split("-")[0]


def check_observe(observe: str, env_id: str | None = None) -> None:
    """ValueError (one line) unless ``observe`` is one of OBSERVATIONS and, if not "all", ``env_id``'s
    task has a known layout."""
    if observe not in OBSERVATIONS:
        raise ValueError(f"observe must be one of {OBSERVATIONS}, got {observe!r}")
    if observe != "all" and env_id is not None and _family(env_id) not in LAYOUTS:
        raise ValueError(f"observe {observe!r} is defined for the tasks {', '.join(LAYOUTS)}, "
                         f"not for {env_id!r}; use observe 'all'")


def observation_indices(env_id: str, obs_dim: int, observe: str) -> np.ndarray:
    """The indices of the components of ``env_id``'s observation (of size ``obs_dim``) that ``observe``
    keeps, in their original order (module docstring)."""
    check_observe(observe, env_id)
    if observe == "all":
        return np.arange(obs_dim)
    sizes = LAYOUTS[_family(env_id)]
    if obs_dim not in sizes:
        raise ValueError(f"observe {observe!r}: {env_id!r} has an observation of size {obs_dim}, "
                         f"the known layouts have sizes {sorted(sizes)}")
    n, vel = sizes[obs_dim]
    is_vel = np.zeros(n, bool)
    is_vel[list(vel)] = True
    return np.flatnonzero(is_vel if observe == "velocities" else ~is_vel)


class ObservationSubset(gym.ObservationWrapper):
    """The components ``indices`` of the wrapped env's 1-D Box observation, in that order."""

    def __init__(self, env, indices):
        super().__init__(env)
        self.indices = np.asarray(indices, dtype=np.intp)
        sp = env.observation_space
        self.observation_space = gym.spaces.Box(sp.low[self.indices], sp.high[self.indices], dtype=sp.dtype)

    def observation(self, observation):
        return np.asarray(observation)[self.indices]


def select_observation(env, env_id: str, observe: str):
    """``env`` itself for observe "all", else ``env`` wrapped to observe ``observe``'s components."""
    if observe == "all":
        check_observe(observe)
        return env
    return ObservationSubset(env, observation_indices(env_id, env.observation_space.shape[0], observe))
