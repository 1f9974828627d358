"""A tiny continuous-action task registered by a user's own module: a 1-D point mass to steer to 0.

Importing this module registers ``PointMass-v0`` with gymnasium, so ``--env tests.point_mass:PointMass-v0``
(or ``point_mass:PointMass-v0`` with this folder on the path) trains on it.
State (x, v); action a in [-1, 1] is a force: v <- 0.9 v + 0.1 a, x <- x + 0.1 v; reward -x^2 - 0.01 a^2.
An episode ends when |x| > 2 (terminated) or after 50 steps (the TimeLimit: truncated).
"""
import gymnasium as gym
import numpy as np


class PointMassEnv(gym.Env):
    """The point mass of the module docstring; observation (x, v), action a (float32 boxes)."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.state = np.zeros(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-1.0, 1.0, size=2)
        return self.state.astype(np.float32), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        x, v = self.state
        v = 0.9 * v + 0.1 * a
        x = x + 0.1 * v
        self.state = np.array([x, v])
        return self.state.astype(np.float32), -x * x - 0.01 * a * a, bool(abs(x) > 2.0), False, {}


if "PointMass-v0" not in gym.registry:
    gym.register(id="PointMass-v0", entry_point=PointMassEnv, max_episode_steps=50)
