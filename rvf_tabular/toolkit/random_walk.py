"""The protocol of Sutton & Barto's 19-state random-walk sweep (Figures 12.3, 12.6 and 12.8), shared by
``experiments.random_walk`` and the benchmarks that time its work.

Every (lambda, alpha) learns from the same sampled episodes (common random numbers): ``runs`` seeds
spawned from ``seed``, ``episodes`` each. The whole grid is one batch of learner rows, lambda
outermost, then alpha, then the run: row ``(i * len(alphas) + k) * runs + j`` is lambda ``i``, alpha
``k`` on run ``j``, reading run ``j``'s episodes (``rows``)."""
from __future__ import annotations

import numpy as np

from ..core.errors import value_bound
from ..processes.envs import random_walk
from ..processes.sampling import Episodes, sample_episodes, seed_streams

__all__ = ["DEFAULT_LAMBDAS", "DEFAULT_ALPHAS", "DEFAULT_RUNS", "DEFAULT_EPISODES", "N_STATES", "alpha_grid",
           "CHECK_EVERY", "sample", "bound", "grid_rows"]

DEFAULT_LAMBDAS = (0.0, 0.4, 0.8, 0.9, 0.95, 0.975, 0.99, 1.0)
DEFAULT_ALPHAS = 21          # alphas on a grid over [0, 1]
DEFAULT_RUNS, DEFAULT_EPISODES = 100, 10
N_STATES = 19
#: transitions between two checks of the divergence rule in the sweep (``learners.run``'s ``check_every``):
#: the cadence its committed results were made with
CHECK_EVERY = 32


def alpha_grid(n: int = DEFAULT_ALPHAS) -> np.ndarray:
    """``n`` step sizes evenly spaced over [0, 1]."""
    return np.linspace(0.0, 1.0, n)


def sample(runs: int = DEFAULT_RUNS, episodes: int = DEFAULT_EPISODES, seed: int = 0,
           n_states: int = N_STATES) -> Episodes:
    """The ``runs`` x ``episodes`` episodes of ``seed`` on the ``n_states``-state walk."""
    return sample_episodes(random_walk(n_states), seed_streams(seed, runs), episodes)


def bound(gamma: float = 1.0) -> float:
    """The divergence bound of the sweep: one reward of +-1 per episode, so ``|G| <= 1``, times ten."""
    return value_bound(1.0, gamma, horizon=1)


def grid_rows(lambdas, alphas, runs: int) -> dict:
    """``learners.run``'s keywords for the grid: ``alpha``, ``lam`` and ``rows`` of every learner row
    (module docstring), and the sweep's ``check_every`` (``CHECK_EVERY``)."""
    alpha_rows = np.repeat(np.asarray(alphas, dtype=np.float64), runs)
    return dict(alpha=np.tile(alpha_rows, len(lambdas)),
                lam=np.repeat(np.asarray(lambdas, dtype=np.float64), alpha_rows.size),
                rows=np.tile(np.arange(runs), len(lambdas) * len(alphas)), check_every=CHECK_EVERY)
