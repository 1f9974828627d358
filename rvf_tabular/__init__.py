"""rvf_tabular: tabular and linear policy evaluation with Recurrent Value Functions, in NumPy.

The pieces, each a small module: ``mdp`` (TabularMDP), ``envs`` (random walks, the aliased Y-chain,
a gymnasium wrapper), ``sampling`` (episodes for many seeds at once), ``returns`` (lambda-returns,
GAE, ...), ``td`` (the classic TD learners), ``rtd`` (Recurrent TD), ``gru`` (GRU baseline) and
``evaluate`` (one entry point over all learners). ``rvf_tabular.deep`` holds the NumPy PPO.
"""
from .mdp import TabularMDP
from .evaluate import evaluate, EvaluationResult, METHODS

__version__ = "0.1.0"
__all__ = ["TabularMDP", "evaluate", "EvaluationResult", "METHODS", "__version__"]
