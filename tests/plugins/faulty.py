"""Learners that break their contract, one way each, for the tests: every experiment must stop with one
line naming the learner, this file and what was expected, and exit status 1 (``--debug``: the
traceback). Each takes ``alpha`` and ``lam`` (so the random walk's sweep accepts it) and runs on any
stream (so the CartPole and task experiments do); ``nan_at_lam1`` is well-behaved but its values are
NaN at lambda 1 (a divergence, reported, not a fault)."""
from dataclasses import dataclass

import numpy as np

from rvf_tabular.learners import Kernel, Learner, LearnerOutput, register_learner
from rvf_tabular.learners.settings import Real

ALLOWED = {"alpha": Real(0.0), "lam": Real(0.0, 1.0)}
DEFAULTS = {"alpha": 0.1, "lam": 0.5}


@dataclass
class Carry:
    theta: np.ndarray


def td0_factory(hyper, B, gamma):
    """TD(0) as a step factory (the well-behaved base of the faults below)."""
    alpha = hyper["alpha"]

    def step(c, x, r, d, xn, start, active):
        delta = r + d * np.einsum("bf,bf->b", c.theta, xn) - np.einsum("bf,bf->b", c.theta, x)
        c.theta = np.where(active[:, None], c.theta + (alpha * delta)[:, None] * x, c.theta)
        return c
    return (lambda th, om: Carry(th)), step


def step_returns_none(hyper, B, gamma):
    init, step = td0_factory(hyper, B, gamma)
    return init, lambda c, x, r, d, xn, start, active: None


def step_raises(hyper, B, gamma):
    init, _ = td0_factory(hyper, B, gamma)

    def step(c, x, r, d, xn, start, active):
        raise RuntimeError("the step went wrong")
    return init, step


def init_wrong_shape(hyper, B, gamma):
    _, step = td0_factory(hyper, B, gamma)
    return (lambda th, om: Carry(th[:, :1])), step


def factory_returns_one_function(hyper, B, gamma):
    return td0_factory(hyper, B, gamma)[1]


def nan_at_lam1(hyper, B, gamma):
    init, step = td0_factory(hyper, B, gamma)
    nan = hyper["lam"] >= 1.0

    def nan_step(c, x, r, d, xn, start, active):
        c = step(c, x, r, d, xn, start, active)
        c.theta = np.where(nan[:, None], np.nan, c.theta)
        return c
    return init, nan_step


def _kernel(run):
    return Kernel("whole", lambda inp: None, run)


def _rows(inp):
    return inp.n_rows, inp.stream.n_episodes + 1


def wrong_shape_run(inp):
    B, K = _rows(inp)
    return LearnerOutput(np.zeros((B, K, 97)), np.full(B, -1))         # 97 features, whatever the input has


def wrong_type_run(inp):
    B, K = _rows(inp)
    return np.zeros((B, K, 1))                                          # weights, not a LearnerOutput


def kernel_raises_run(inp):
    raise KeyError("no such column")


for name, kw in {
    "step_none": dict(stream=step_returns_none, stream_hyper=("alpha", "lam")),
    "step_raises": dict(stream=step_raises, stream_hyper=("alpha", "lam")),
    "init_bad": dict(stream=init_wrong_shape, stream_hyper=("alpha", "lam")),
    "factory_bad": dict(stream=factory_returns_one_function, stream_hyper=("alpha", "lam")),
    "nan_at_lam1": dict(stream=nan_at_lam1, stream_hyper=("alpha", "lam")),
    "wrong_shape": dict(kernels=(_kernel(wrong_shape_run),)),
    "wrong_type": dict(kernels=(_kernel(wrong_type_run),)),
    "kernel_raises": dict(kernels=(_kernel(kernel_raises_run),)),
}.items():
    register_learner(Learner(name, name.replace("_", " "), defaults=dict(DEFAULTS), allowed=dict(ALLOWED),
                             search={"alpha": (0.1,), "lam": (0.5,)}, description=f"a learner that breaks: {name}",
                             **kw))
