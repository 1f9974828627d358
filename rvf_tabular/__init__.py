"""rvf_tabular: tabular and linear policy evaluation with Recurrent Value Functions, in NumPy.

The pieces, each a small module: ``mdp`` (TabularMDP), ``envs`` (random walks, the aliased Y-chain,
a gymnasium wrapper), ``sampling`` (episodes for many seeds at once, state paths), ``returns``
(lambda-returns, GAE, ...), ``rvf`` (the RVF core: Eq. (value), its traces and backward pass),
``td`` (the classic TD learners), ``rtd`` (Recurrent TD), ``gru`` (GRU baseline), ``peers``
(Preferential TD, emphatic TD, LSTD as step functions), ``ptd_tasks`` (tasks with noisy observations), ``learners``
(the registry of every method and its drivers) and ``evaluate`` (one entry point over all
learners). ``rvf_tabular.linear`` holds CartPole's features and scoring, ``rvf_tabular.deep`` the NumPy PPO.
"""
from .mdp import TabularMDP
from .learners import Learner, LEARNERS, get_learner, register_learner
from .evaluate import evaluate, EvaluationResult

__version__ = "0.1.0"
__all__ = ["TabularMDP", "evaluate", "EvaluationResult", "Learner", "LEARNERS", "get_learner",
           "register_learner", "__version__"]
