"""NumPy deep RL: tanh MLPs and a GRU with manual backprop, Adam / RMSprop, Gaussian policies, running
normalisers, PPO, R-PPO, the GRU-policy PPOs, A2C and R-A2C.

Layers, each importing only those before it: ``nn``, ``optim``, ``distributions``, ``normalize``,
``envs`` / ``observe`` (the building blocks); ``losses``, ``common``, ``critics``, ``rppo`` (the
critics); ``rollout`` (the one collector and the evaluation), ``resume`` / ``checkpoint``, ``loop``
(the one training loop); the algorithms ``ppo``, ``recurrent_policy``, ``a2c`` and ``capacity``;
``algos``, the table that names them (``algos.train`` is the one entry into training); ``runs``
and ``report``, a run's folder and the report of finished runs. No autograd: every gradient is
written by hand and checked against finite differences in tests/test_deep_*.py.
"""
from .algos import train
from .critics import MLPCritic
from .ppo import PPOConfig, make_agent

__all__ = ["PPOConfig", "MLPCritic", "make_agent", "train"]
