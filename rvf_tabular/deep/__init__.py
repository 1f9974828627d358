"""NumPy deep RL: tanh MLPs with manual backprop, Adam, a Gaussian policy, running normalisers, PPO.

Modules: ``nn`` (flat parameters, MLP, fused rollout forward), ``optim`` (Adam with parameter groups,
global-norm clipping), ``distributions`` (diagonal Gaussian), ``normalize`` (gymnasium-identical
observation / reward normalisation), ``envs`` (env construction, exact MuJoCo snapshots), ``ppo``
(the config, agent and update; ``loop`` trains every algorithm, ``algos`` names them). No autograd: every gradient is written by hand and checked
against finite differences in tests/test_deep_*.py.
"""
from .critics import MLPCritic
from .ppo import PPOConfig, make_agent, train

__all__ = ["PPOConfig", "MLPCritic", "make_agent", "train"]
