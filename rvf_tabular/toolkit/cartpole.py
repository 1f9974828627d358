"""The command line shared by the CartPole experiments (``experiments.cartpole``, ``experiments.cartpole_po``):
their common arguments and the checks made before any expensive work."""
from __future__ import annotations

import argparse

from ..learners import LEARNERS, PluginError, load_plugin
from ..linear.cartpole import GAMMA
from .cli import add_plugin_argument, check_methods, finite_float, out_dir_problem, positive_int

__all__ = ["DEFAULT_METHODS", "MAX_MC_TAIL", "add_common_arguments", "validate_common", "select_methods"]

#: the paper's four methods; its paired comparisons are between them
DEFAULT_METHODS = ("td0", "td_lambda", "true_online_td_lambda", "rtd")
MAX_MC_TAIL = 0.1   # the smallest true value is 1: a neglected tail above 0.1 would bias it by > 10%


def add_common_arguments(p, default_out):
    """The arguments shared by ``experiments.cartpole`` and ``experiments.cartpole_po``."""
    p.add_argument("--out", default=default_out, help="output folder (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="the one integer seed of the run (default: 0)")
    p.add_argument("--samples", type=positive_int, default=40, help="independent samples (streams), >= 2 (40)")
    p.add_argument("--transitions", type=positive_int, default=5000, help="transitions per sample (5000)")
    p.add_argument("--gamma", type=finite_float, default=GAMMA, help=f"discount in [0, 1) ({GAMMA})")
    p.add_argument("--hidden", type=positive_int, default=32, help="network features: units per hidden layer (32)")
    p.add_argument("--mlp-states", type=positive_int, default=4000, help="network features: training states (4000)")
    p.add_argument("--mlp-rollouts", type=positive_int, default=20,
                   help="network features: MC rollouts per training state (20)")
    p.add_argument("--mlp-steps", type=positive_int, default=3000, help="network features: Adam steps (3000)")
    p.add_argument("--gt-states", type=positive_int, default=2000, help="ground-truth states (2000)")
    p.add_argument("--rollouts", type=positive_int, default=1000, help="MC rollouts per ground-truth state (1000)")
    p.add_argument("--mc-tail", type=finite_float, default=1e-4,
                   help=f"largest neglected discounted tail of a rollout, in (0, {MAX_MC_TAIL}] (1e-4)")
    p.add_argument("--window", type=positive_int, default=32,
                   help="trajectory window for V^beta along trajectories (32)")
    p.add_argument("--rtd-bootstrap", choices=("v", "vbeta"), default="v",
                   help="RTD(0) target: r + gamma V(s') (v, default) or r + gamma V^beta(s') (vbeta)")
    p.add_argument("--search-samples", type=positive_int, default=None,
                   help="separate samples for the grid search, >= 1 (default: --samples)")
    p.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                   help="comma-separated registered learners with a step driver over continuous states, or specs "
                        "name:key=value (a spec's settings win over the protocol's and --rtd-bootstrap) "
                        f"(default {','.join(DEFAULT_METHODS)}); the paired comparisons cover the paper's four")
    add_plugin_argument(p)


def validate_common(a):
    """Range checks of the shared arguments, and the output folder, before any expensive work."""
    if a.samples < 2:
        raise ValueError(f"--samples must be at least 2 (standard errors over samples), got {a.samples}")
    if a.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {a.seed}")
    if not 0.0 <= a.gamma < 1.0:
        raise ValueError(f"--gamma must be in [0, 1), got {a.gamma}")
    if not 0.0 < a.mc_tail <= MAX_MC_TAIL:
        raise ValueError(f"--mc-tail must be in (0, {MAX_MC_TAIL}] (the bias a cut rollout may add to a true "
                         f"value of at least 1), got {a.mc_tail:g}")
    a.methods_text, a.methods = a.methods, select_methods(a)   # note_aliases(a.methods_text) once all is checked
    problem = out_dir_problem(a.out)
    if problem:
        raise ValueError(problem)


def select_methods(a) -> list[str]:
    """Load ``--plugin`` modules, then the methods of ``--methods`` (ValueError naming the flag): names or
    specs ``name:key=value`` of learners with a step factory and no per-state setting (CartPole's states
    are continuous), each checked against the learner's allowed values (``cli.check_methods``)."""
    for source in a.plugin:
        try:
            load_plugin(source)
        except PluginError as exc:
            raise ValueError(f"--plugin: {exc}") from None
    usable = [k for k, v in LEARNERS.items() if v.stream is not None and not v.per_state]
    try:
        names = check_methods(str(a.methods).split(","), usable, what="learners with a step factory over continuous "
                              "states", why="it needs a step factory and no per-state setting: the states are continuous")
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"argument --methods: {exc}") from None
    return names
