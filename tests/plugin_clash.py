"""A broken plugin for the tests: registers a critic under the built-in name ``ppo``."""
from rvf_tabular.deep.algos import register_critic
from rvf_tabular.deep.critics import MLPCritic

register_critic("ppo", MLPCritic)
