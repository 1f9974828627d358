"""One entry point over every learner: ``evaluate(mdp, method, episodes=, seeds=, seed=, **hyper)``.

``evaluate`` samples ``episodes`` episodes for each of ``seeds`` independent streams spawned from
``seed``, runs the learner on all seeds in lock-step and returns an ``EvaluationResult``.

Methods (``METHODS``): ``"td0"``, ``"td_lambda"`` (``trace="accumulating" | "replacing"``),
``"true_online_td_lambda"``, ``"lambda_return"``. Later modules add theirs with ``register_method``.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import td
from .mdp import TabularMDP
from .sampling import Episodes, sample_episodes, seed_streams

__all__ = ["evaluate", "EvaluationResult", "METHODS", "register_method", "initial_weights"]


@dataclass
class EvaluationResult:
    """The outcome of ``evaluate``.

    ``values[b, k, s]`` is seed ``b``'s estimate of state ``s`` before the first episode (``k = 0``)
    and after episode ``k``; aliased states get the estimate of their shared observation.
    ``weights`` is the learner's parameter history ``(seeds, episodes + 1, F)``.
    """

    method: str
    values: np.ndarray
    weights: np.ndarray
    true_values: np.ndarray
    episodes: Episodes
    config: dict
    diverged_at: np.ndarray
    extras: dict = field(default_factory=dict)

    def rms_error(self, state_weights=None) -> np.ndarray:
        """``(seeds, episodes + 1)`` RMS error ``sqrt(sum_s mu(s) (V(s) - v_pi(s))^2)``.

        ``state_weights`` ``mu`` defaults to uniform over the states.
        """
        n = self.true_values.shape[0]
        mu = np.full(n, 1.0 / n) if state_weights is None else np.asarray(state_weights, dtype=np.float64)
        if mu.shape != (n,) or np.any(mu < 0) or not np.isclose(mu.sum(), 1.0):
            raise ValueError(f"state_weights must be a probability vector of length {n}")
        return np.sqrt(((self.values - self.true_values) ** 2) @ mu)


# name -> (learner function, set of hyper-parameters it needs from the MDP, e.g. {"gamma"})
METHODS: dict[str, Callable] = {}


def register_method(name: str, fn: Callable) -> None:
    """Make ``fn(episodes, phi, w0, **hyper) -> LearnerOutput`` available as ``evaluate(method=name)``.

    If ``fn`` takes a ``gamma`` keyword, ``evaluate`` passes the MDP's discount; if it takes ``mdp``,
    the MDP itself.
    """
    METHODS[name] = fn


register_method("td0", td.td0)
register_method("td_lambda", td.td_lambda)
register_method("true_online_td_lambda", td.true_online_td_lambda)
register_method("lambda_return", td.lambda_return)


def initial_weights(mdp: TabularMDP, phi: np.ndarray, v0) -> np.ndarray:
    """Initial weights: for one-hot features ``v0`` is a scalar or one value per observation; for
    other features a scalar (every weight) or an ``(F,)`` weight vector."""
    v0 = np.asarray(v0, dtype=np.float64)
    F = phi.shape[1]
    if v0.ndim == 0:
        if not np.isfinite(v0):
            raise ValueError(f"v0 must be finite, got {float(v0)}")
        return np.full(F, float(v0))
    if v0.shape != (F,):
        raise ValueError(f"v0 must be a scalar or have shape ({F},), got {v0.shape}")
    if not np.all(np.isfinite(v0)):
        raise ValueError("v0 must be finite")
    return v0


def evaluate(mdp: TabularMDP, method: str, *, episodes: int = 100, seeds: int = 1, seed: int = 0,
             alpha: float = 0.1, lam: float | None = None, v0=0.0, features=None,
             on_divergence: str = "raise", **hyper) -> EvaluationResult:
    """Run ``method`` on ``mdp`` for ``episodes`` episodes and ``seeds`` seeds in lock-step.

    Args:
        mdp: the process to evaluate.
        method: a key of ``METHODS``.
        episodes, seeds, seed: episodes per seed; number of seeds; the one integer seed from which
            every seed's stream is spawned (``seed_streams``). Seed ``i`` gives the same result
            whatever ``seeds`` is.
        alpha, lam: step size (>= 0) and trace / lambda-return parameter in [0, 1] (methods that
            use it; default 0.9 for those).
        v0: initial value (scalar or per observation for one-hot features; see ``initial_weights``).
        features: ``(n_states + 1, F)`` feature table with a zero last row; default one-hot of the
            observation.
        on_divergence: ``"raise"`` (``DivergenceError`` naming method, seed and episode) or
            ``"mark"`` (record ``diverged_at`` per seed and go on).
        **hyper: method-specific options (e.g. ``trace="replacing"``).
    """
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    fn = METHODS[method]
    phi = mdp.one_hot_features() if features is None else np.asarray(features, dtype=np.float64)
    w0 = initial_weights(mdp, phi, v0)
    params = inspect.signature(fn).parameters
    kwargs = dict(hyper, alpha=alpha, on_divergence=on_divergence)
    if "lam" in params:
        kwargs["lam"] = 0.9 if lam is None else lam
    elif lam is not None:
        raise ValueError(f"method {method!r} takes no lam, got lam={lam!r}")
    if "gamma" in params:
        kwargs["gamma"] = mdp.gamma
    if "mdp" in params:
        kwargs["mdp"] = mdp
    unknown = set(kwargs) - set(params)
    if unknown and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        raise ValueError(f"method {method!r} does not take {sorted(unknown)}; it takes "
                         f"{sorted(k for k in params if k not in ('episodes', 'phi', 'w0'))}")
    batch = sample_episodes(mdp, seed_streams(seed, seeds), episodes)
    out = fn(batch, phi, w0, **kwargs)
    values = out.weights @ phi[: mdp.n_states].T
    config = dict(method=method, episodes=episodes, seeds=seeds, seed=seed, alpha=alpha,
                  lam=kwargs.get("lam"), v0=np.asarray(v0).tolist(), **hyper)
    return EvaluationResult(method, values, out.weights, mdp.true_values(), batch, config,
                            out.diverged_at, out.extras)


# Recurrent learners (issue 3): RTD with a learned beta, O-RTD with a fixed beta, the GRU baseline.
from . import rtd as _rtd  # noqa: E402  (registered after the core methods)
from . import gru as _gru  # noqa: E402

register_method("rtd", _rtd.rtd)
register_method("ortd", _rtd.ortd)
register_method("gru", _gru.gru)
