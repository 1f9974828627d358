r"""The expected update ``w <- w + alpha (b - A w)`` of linear TD(lambda), ETD(lambda) and PTD.

For a fixed-policy chain (``TabularMDP``: ``P`` among non-terminal states, start distribution
``mu``, discount ``gamma``), features with per-state mean ``m(s)`` (rows of ``Mf``) and covariance
``Sigma(s)`` (0 for fixed features; ``sigma^2 I`` for a state that shows fresh Gaussian noise on each
visit, as in ``rvf_tabular.processes.tasks``) and per-state parameters, the expected sum of one episode's
updates (or, for a continuing chain, of one step under the stationary distribution) is
``b - A w`` with

    A = E[sum_t e_t (x_t - gamma x_{t+1})^T],   b = E[sum_t e_t r_{t+1}].

Every method here has a trace of the form ``e_t = c(S_t) e_{t-1} + g_t x_t`` with a state-dependent
decay ``c`` and a scalar weight ``g_t`` that depends on the state path only (not on the features):

    TD(lambda):  c = gamma lambda(s),      g = 1
    ETD(lambda): c = gamma lambda(s),      g = M_t = lambda(s) i(s) + (1 - lambda(s)) F_t   (emphasis)
    PTD:         c = gamma (1 - beta(s)),  g = beta(s)

Let ``d`` be the expected visits per episode, ``d^T = mu^T (I - P)^{-1}`` (stationary distribution
for a continuing chain), ``kappa(s) = E[sum_t 1{S_t = s} g_t]`` (``d`` for TD, ``beta d`` for PTD,
``lambda i d + (1 - lambda) f`` for ETD with the expected follow-on ``f = (I - gamma P^T)^{-1} (i d)``).
The expected trace summed over the visits of ``s`` is ``u(s) = c(s) (P^T U)(s) + kappa(s) m(s)``, so

    U = (I - C P^T)^{-1} K Mf,    A = U^T (I - gamma P) Mf + sum_s kappa(s) Sigma(s),    b = U^T rbar

(``C = diag(c)``, ``K = diag(kappa)``): a fresh feature vector is independent of the trace before it,
so its noise enters only through ``E[x_t x_t^T]``. For fixed features this is the familiar
``A = Mf^T K (I - P C)^{-1} (I - gamma P) Mf``. The expected update is stable (converges for small
enough steps) iff every eigenvalue of ``A`` has a positive real part.
"""
from __future__ import annotations

import inspect

import numpy as np

from rvf_tabular.core.checks import PER_STATE_UPPER
from rvf_tabular.learners import LEARNERS, get_learner
from rvf_tabular.processes.mdp import TabularMDP

__all__ = ["visits", "trace_decay_and_weight", "a_matrix", "expected_update", "expected_update_task",
           "trace_methods"]


def trace_methods() -> list[str]:
    """The registered learners whose expected trace is declared (``Learner.expected``): TD(lambda),
    TD(lambda) with a state-dependent lambda, ETD(lambda), PTD, and any plugin that declares one."""
    return [k for k, v in LEARNERS.items() if v.expected is not None]


def visits(mdp: TabularMDP) -> np.ndarray:
    """``(n,)`` expected visits per episode ``mu^T (I - P)^{-1}`` (unnormalised), or the stationary
    distribution (sums to 1) when the chain does not terminate."""
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    if mdp._terminates_surely():
        return np.linalg.solve((np.eye(mdp.n_states) - mdp.P).T, mdp.start)
    return mdp.visit_distribution()


def _per_state(name, value, n, upper=1.0):
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (upper is not None and np.any(arr > upper)):
        allowed = f"[0, {upper:g}]" if upper is not None else ">= 0"
        raise ValueError(f"{name} must be a scalar or ({n},) array with values in {allowed}, got {np.asarray(value).tolist()!r}")
    return arr


def trace_decay_and_weight(method: str, P: np.ndarray, gamma: float, d: np.ndarray, **params) -> tuple[np.ndarray, np.ndarray]:
    """``(c, kappa)``: each state's trace decay and expected trace weight per episode (module docstring),
    for transitions ``P`` (n, n), discount ``gamma`` and visits ``d``: the learner's declared expected
    trace (``Learner.expected``), its per-state settings (``lam``, ``beta``, ``interest``) as scalars or
    ``(n,)`` arrays checked here; settings the learner does not take are ignored."""
    if method not in trace_methods():
        raise ValueError(f"method must be one of {trace_methods()}, got {method!r}")
    fn = get_learner(method).expected
    names = set(inspect.signature(fn).parameters) - {"P", "gamma", "d"}
    n = P.shape[0]
    kw = {k: _per_state(k, params.get(k), n, PER_STATE_UPPER.get(k, 1.0)) for k in names}
    return fn(P, float(gamma), d, **kw)


def expected_update(method: str, mdp: TabularMDP, features, *, feature_cov=None, lam=None, beta=None,
                    interest=None) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` of the expected update of ``method`` (one of ``trace_methods()``).

    ``features``: ``(n, F)`` per-state mean feature vectors (``(n + 1, F)`` with a zero terminal row is
    accepted); ``feature_cov``: optional ``(n, F, F)`` per-state covariances; ``lam``, ``beta``,
    ``interest``: scalars or ``(n,)`` arrays (ETD: lambda and interest; PTD: beta; TD: lambda).
    """
    n = mdp.n_states
    Mf = np.asarray(features, dtype=np.float64)
    if Mf.ndim != 2 or Mf.shape[0] not in (n, n + 1):
        raise ValueError(f"features must have shape ({n}, F) or ({n + 1}, F), got {Mf.shape}")
    Mf = Mf[:n]
    c, kappa = trace_decay_and_weight(method, mdp.P, mdp.gamma, visits(mdp), lam=lam, beta=beta, interest=interest)
    if feature_cov is not None:
        feature_cov = np.asarray(feature_cov, dtype=np.float64)
        if feature_cov.shape != (n, Mf.shape[1], Mf.shape[1]):
            raise ValueError(f"feature_cov must have shape ({n}, {Mf.shape[1]}, {Mf.shape[1]}), got {feature_cov.shape}")
    return a_matrix(mdp.P, mdp.gamma, Mf, c, kappa, feature_cov, mdp.expected_reward)


def a_matrix(P, gamma, Mf, c, kappa, feature_cov=None, rbar=None):
    """``U = (I - C P^T)^{-1} K Mf``, ``A = U^T (I - gamma P) Mf + sum_s kappa(s) Sigma(s)``, ``b = U^T rbar``
    (module docstring); returns ``(A, b)`` (``b`` None without ``rbar``)."""
    n = P.shape[0]
    U = np.linalg.solve(np.eye(n) - c[:, None] * P.T, kappa[:, None] * Mf)
    A = U.T @ (np.eye(n) - gamma * P) @ Mf
    if feature_cov is not None:
        A = A + np.einsum("s,sfg->fg", kappa, feature_cov)
    return A, (None if rbar is None else U.T @ rbar)


def expected_update_task(method: str, task, **params) -> tuple[np.ndarray, np.ndarray]:
    """``expected_update`` for a ``processes.tasks.NoisyTask`` (its mean features and noise covariance)."""
    cov = task.feature_second_moment() - np.einsum("sf,sg->sfg", task.expected_features()[:-1],
                                                   task.expected_features()[:-1])
    return expected_update(method, task.mdp, task.expected_features(), feature_cov=cov, **params)

