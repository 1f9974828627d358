"""Constant-alpha every-visit Monte Carlo as your own learner: a plugin for every experiment.

Offline every-visit MC updates once per episode, with the weights held fixed during it,
``w <- w + alpha sum_t (G_t - w . x_t) x_t``. As a step learner it needs no look-ahead:
``sum_t G_t x_t = sum_k r_{k+1} z_k`` with the trace ``z_k = gamma z_{k-1} + x_k``, and
``sum_t (w . x_t) x_t`` accumulates as the episode runs, so each step adds to two sums and the
transition that ends an episode applies the update. The one step driver
(``rvf_tabular.learners.run``) runs it on every seed at once, tabular or with the noisy
observations of the PTD tasks, and owns the checkpoints and the divergence rule.

    python -m experiments.suite --plugin examples/every_visit_mc.py --methods mc,ptd,rtd --tasks ychain:5 --seeds 3
    python -m experiments.ychain --plugin examples/every_visit_mc.py --methods td0,mc

or, in Python, ``import examples.every_visit_mc`` and then ``evaluate(mdp, "mc", alpha=0.05)``.
"""
from dataclasses import dataclass

import numpy as np

from rvf_tabular.learners import Learner, register_learner


@dataclass
class MCCarry:
    theta: np.ndarray    # (B, F) the weights
    z: np.ndarray        # (B, F) gamma-discounted sum of the features so far in the episode
    g: np.ndarray        # (B, F) sum_k r_{k+1} z_k: sum_t G_t x_t so far
    h: np.ndarray        # (B, F) sum_t (w . x_t) x_t so far (w fixed during the episode)


def every_visit_mc(hyper, B, gamma):
    """The step factory: ``hyper["alpha"]`` is a ``(B,)`` array (one step size per row)."""
    alpha = hyper["alpha"]

    def init(theta0, omega0):
        return MCCarry(theta0, np.zeros_like(theta0), np.zeros_like(theta0), np.zeros_like(theta0))

    def step(c, x, r, discount, x_next, start, active, end):
        fresh = start[:, None]
        z = np.where(fresh, 0.0, gamma * c.z) + x
        on = active[:, None]
        c.z = np.where(on, z, c.z)
        c.g = np.where(on, np.where(fresh, 0.0, c.g) + r[:, None] * z, c.g)
        v = np.einsum("bf,bf->b", c.theta, x)
        c.h = np.where(on, np.where(fresh, 0.0, c.h) + v[:, None] * x, c.h)
        done = (end & active)[:, None]
        c.theta = np.where(done, c.theta + alpha[:, None] * (c.g - c.h), c.theta)
        return c

    return init, step


register_learner(Learner("mc", "every-visit MC", stream=every_visit_mc, defaults={"alpha": 0.1},
                         stream_hyper=("alpha",), search={"alpha": (0.003, 0.01, 0.03, 0.1, 0.3)},
                         description="constant-alpha every-visit Monte Carlo, one update per episode"))
