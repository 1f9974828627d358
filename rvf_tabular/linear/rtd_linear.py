"""RTD(0) with a linear value and a linear-sigmoid emphasis, as one step over a batch of feature vectors.

``V(s) = theta . x(s)`` and ``beta(s) = sigmoid(omega . x(s))`` on the same features. The step is
``rvf_tabular.learners.rtd.rtd_step`` (Algorithm 1 with Eq. (trace) and the omega trace) at ``lam = 0``, in
the online view; this module only adapts its arguments to the stream learners' layout. The RVF
equations themselves live in ``rvf_tabular.core.rvf``.
"""
from __future__ import annotations

import numpy as np

from ..learners.rtd import RTDConfig, RTDState, RTDStepInput, rtd_step
from ..core.rvf import BOOTSTRAPS, sigmoid
from ..learners.td import dot

__all__ = ["BOOTSTRAPS", "rtd0_linear_step"]


def rtd0_linear_step(theta, omega, e_theta, e_omega, vbeta_prev, x, r, discount, x_next, alpha,
                     alpha_beta, start, active, bootstrap="vbeta"):
    """One step of RTD(0), Algorithm 1, for every row of the batch (``(B, F)`` arrays, ``(B,)`` scalars).

    ``V_t = theta . x_t``,  ``beta_t = sigmoid(omega . x_t)`` (``beta_t := 1`` on ``start`` rows);
    ``V^beta_t = beta_t V_t + (1 - beta_t) V^beta_{t-1}``                               Eq. (value)
    ``e_t = beta_t x_t + (1 - beta_t) e_{t-1}``                                        Eq. (trace)
    ``eps_t = beta_t (1 - beta_t) (V_t - V^beta_{t-1}) x_t + (1 - beta_t) eps_{t-1}``  (d V^beta_t / d omega)
    ``delta_t = r_{t+1} + discount T_{t+1} - V^beta_t``                                 (TD(0) target)
    ``theta <- theta + alpha delta_t e_t``;  ``omega <- omega + alpha_beta delta_t eps_t`` (active rows).

    Target ``T_{t+1}``: ``bootstrap="vbeta"`` (default, as everywhere in the library)
    ``V^beta(s_{t+1}) = beta_{t+1} V_{t+1} + (1 - beta_{t+1}) V^beta_t`` with the current parameters;
    ``"v"``: the plain ``V(s_{t+1})``, the error of the convergence section: in a fully observed task
    such as CartPole it keeps RTD(0)'s target the same as TD(0)'s, so the two differ only in what is
    updated. ``discount`` is ``gamma``, or 0 where ``s_{t+1}`` is terminal.

    Returns ``(theta, omega, e_theta, e_omega, vbeta, beta)``.
    """
    B = theta.shape[0]
    cfg = RTDConfig(alpha=alpha, alpha_beta=alpha_beta, lam=0.0, bootstrap=bootstrap).for_batch(B)
    state = RTDState(theta, omega, e_theta, e_omega, e_theta, e_omega, vbeta_prev)
    inp = RTDStepInput(x, x, sigmoid(dot(omega, x)), x_next, sigmoid(dot(omega, x_next)), r, np.zeros(B),
                       discount, np.asarray(start, dtype=bool), np.asarray(active, dtype=bool))
    s, beta, _ = rtd_step(state, inp, cfg)
    return s.theta, s.omega, s.e_theta, s.e_omega, s.vbeta, beta
