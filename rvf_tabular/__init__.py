"""rvf_tabular: policy evaluation with Recurrent Value Functions, in NumPy.

The library is in layers; each imports only the ones listed before it:

* ``core``: pure maths on arrays: returns, the RVF core (Eq. (value), its traces and backward pass),
  statistics, the divergence rule, argument checks;
* ``processes``: ``TabularMDP``, example processes and gymnasium ids, tasks with noisy observations,
  sampling into ``Episodes`` / ``TransitionStream``;
* ``learners``: the registry of every method, method specs, plugins, the driver and the families
  (TD, RTD, the GRU, the trace learners, LSTD);
* ``evaluate`` (one entry point over every learner) and ``linear`` (CartPole's features and truth);
* ``toolkit``: what every experiment shares: command lines, searches on separate seeds, worker
  pools, progress, the results store, statistics over runs, figures;
* ``deep``: the NumPy PPO, R-PPO and the deep baselines.

``rvf_tabular.returns`` and ``rvf_tabular.envs`` name ``core.returns`` and ``processes.envs`` (the
gymnasium ids ``rvf_tabular.envs:rvf/YChain-v0`` and the like).
"""
import sys as _sys

from ._version import __version__
from .core import returns
from .processes import envs
from .processes.mdp import TabularMDP
from .learners import Learner, LEARNERS, get_learner, register_learner
from .evaluate import evaluate, EvaluationResult

_sys.modules[__name__ + ".returns"] = returns
_sys.modules[__name__ + ".envs"] = envs

__all__ = ["TabularMDP", "evaluate", "EvaluationResult", "Learner", "LEARNERS", "get_learner",
           "register_learner", "returns", "envs", "__version__"]
