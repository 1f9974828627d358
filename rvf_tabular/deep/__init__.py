"""NumPy deep RL: tanh MLPs with manual backprop, Adam, a Gaussian policy, running normalisers, PPO.

Modules: ``nn`` (flat parameters, MLP, fused rollout forward), ``optim`` (Adam with parameter groups,
global-norm clipping), ``distributions`` (diagonal Gaussian), ``normalize`` (gymnasium-identical
observation / reward normalisation), ``envs`` (env construction, exact MuJoCo snapshots), ``ppo``
(GAE, losses, update, training loop). No autograd: every gradient is written by hand and checked
against finite differences in tests/test_deep_*.py.
"""
from .ppo import PPOConfig, MLPCritic, make_agent, train

__all__ = ["PPOConfig", "MLPCritic", "make_agent", "train"]
