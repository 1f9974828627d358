"""The classic TD learners as functions of an ``Episodes`` batch, for the tests: each is the one
driver (``rvf_tabular.learners.run``) with the learner's name. TD(0) and the offline lambda-return
read the stored discounts and need no gamma. ``rtd0_linear_step``: one step of RTD(0) with a linear V
and a linear-sigmoid beta on the same features, ``rtd_step`` at ``lam = 0`` with its arguments laid out
as the linear learners' tests give them."""
import numpy as np

from rvf_tabular.core.rvf import sigmoid
from rvf_tabular.learners import run
from rvf_tabular.learners.rtd import RTDConfig, RTDState, RTDStepInput, rtd_step
from rvf_tabular.learners.td import dot


def td0(episodes, phi, w0=0.0, *, alpha, on_divergence="raise", rows=None):
    return run("td0", episodes, phi, w0, gamma=1.0, alpha=alpha, on_divergence=on_divergence, rows=rows)


def td_lambda(episodes, phi, w0=0.0, *, alpha, lam, gamma, trace="accumulating", on_divergence="raise", rows=None):
    return run("td_lambda", episodes, phi, w0, gamma=gamma, alpha=alpha, lam=lam, trace=trace,
               on_divergence=on_divergence, rows=rows)


def true_online_td_lambda(episodes, phi, w0=0.0, *, alpha, lam, gamma, on_divergence="raise"):
    return run("true_online_td_lambda", episodes, phi, w0, gamma=gamma, alpha=alpha, lam=lam,
               on_divergence=on_divergence)


def lambda_return(episodes, phi, w0=0.0, *, alpha, lam, on_divergence="raise"):
    return run("lambda_return", episodes, phi, w0, gamma=1.0, alpha=alpha, lam=lam, on_divergence=on_divergence)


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
