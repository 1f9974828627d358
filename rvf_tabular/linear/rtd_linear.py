"""RTD(0) with a linear value and a linear-sigmoid emphasis, as one pure step function over a batch.

``V(s) = theta . x(s)`` and ``beta(s) = sigmoid(omega . x(s))`` on the same features. The step is
Algorithm 1 (Recurrent Temporal Difference(0)) with the eligibility trace of Eq. (trace) for theta
and the matching recursive trace of ``d V^beta / d omega`` for omega.

Written for the CartPole experiment (issue 5) because ``rvf_tabular.rtd`` (issue 3) has per-equation
pieces and episode drivers over tabular ``Episodes`` but no step function over a stream of feature
vectors; it follows the same conventions (``beta_0 := 1`` at an episode start, so
``V^beta(s_0) = V(s_0)``), and a test checks that under one-hot features it reproduces
``rvf_tabular.rtd.rtd(..., lam=0, bootstrap="v")`` when that module is present. A candidate to merge
into ``rvf_tabular.rtd``.
"""
from __future__ import annotations

import numpy as np
from scipy.special import expit

__all__ = ["BOOTSTRAPS", "rtd0_linear_step", "rvf_recursion"]

BOOTSTRAPS = ("v", "vbeta")


def _dot(w, x):
    return np.einsum("bf,bf->b", w, x)


def rtd0_linear_step(theta, omega, e_theta, e_omega, vbeta_prev, x, r, discount, x_next, alpha,
                     alpha_beta, start, active, bootstrap="v"):
    """One step of RTD(0), Algorithm 1, for every row of the batch (``(B, F)`` arrays, ``(B,)`` scalars).

    ``V_t = theta . x_t``,  ``beta_t = sigmoid(omega . x_t)`` (``beta_t := 1`` on ``start`` rows);
    ``V^beta_t = beta_t V_t + (1 - beta_t) V^beta_{t-1}``                               Eq. (value)
    ``e_t = beta_t x_t + (1 - beta_t) e_{t-1}``                                        Eq. (trace)
    ``eps_t = beta_t (1 - beta_t) (V_t - V^beta_{t-1}) x_t + (1 - beta_t) eps_{t-1}``  (d V^beta_t / d omega)
    ``delta_t = r_{t+1} + discount V(s_{t+1}) - V^beta_t``                            (TD(0) target)
    ``theta <- theta + alpha delta_t e_t``;  ``omega <- omega + alpha_beta delta_t eps_t`` (active rows).

    Target: ``bootstrap="v"`` (default) bootstraps on the plain ``V(s_{t+1})``, the error of the
    paper's convergence section (Eq. (decompose)): in a fully observed task such as CartPole the
    plain V is the estimate of the next state's value that does not depend on the path, and it keeps
    RTD(0)'s target the same as TD(0)'s, so the two differ only in what is updated.
    ``bootstrap="vbeta"`` uses ``V^beta(s_{t+1}) = beta_{t+1} V_{t+1} + (1 - beta_{t+1}) V^beta_t``
    with the current parameters (the default of ``rvf_tabular.rtd``, needed under aliasing).
    ``discount`` is ``gamma``, or 0 where ``s_{t+1}`` is terminal (``x_next`` is then ignored).

    Returns ``(theta, omega, e_theta, e_omega, vbeta, beta)``.
    """
    v = _dot(theta, x)
    beta = np.where(start, 1.0, expit(_dot(omega, x)))
    prev = np.where(start, v, vbeta_prev)
    vbeta = beta * v + (1.0 - beta) * prev
    e_theta = beta[:, None] * x + (1.0 - beta)[:, None] * e_theta
    e_omega = (beta * (1.0 - beta) * (v - prev))[:, None] * x + (1.0 - beta)[:, None] * e_omega
    v_next = _dot(theta, x_next)
    if bootstrap == "v":
        target_next = v_next
    elif bootstrap == "vbeta":
        b1 = expit(_dot(omega, x_next))
        target_next = b1 * v_next + (1.0 - b1) * vbeta
    else:
        raise ValueError(f"bootstrap must be one of {list(BOOTSTRAPS)}, got {bootstrap!r}")
    delta = np.where(active, r + discount * target_next - vbeta, 0.0)
    theta = theta + (alpha * delta)[:, None] * e_theta
    omega = omega + (alpha_beta * delta)[:, None] * e_omega
    return theta, omega, e_theta, e_omega, vbeta, beta


def rvf_recursion(v, beta, valid):
    """Eq. (value) along ``(..., L)`` windows: ``V^beta_l = beta_l V_l + (1 - beta_l) V^beta_{l-1}``,
    restarted (``V^beta_l = V_l``) at the first valid position of each window.

    ``valid (..., L)`` must be a contiguous block ending at ``L - 1`` (``OnPolicyStates``); returns
    ``V^beta`` at the last position, ``(...)``, and the weight that position's ``V^beta`` puts on the
    window's first value, ``prod_{l=1}^{L-1} (1 - beta_l)`` where the window is full (0 where the
    episode starts inside the window): the part a truncated window misattributes.
    """
    v, beta = np.broadcast_arrays(v, beta)
    valid = np.broadcast_to(valid, v.shape)
    vb = v[..., 0].copy()
    w0 = np.where(valid[..., 0], 1.0, 0.0)
    for l in range(1, v.shape[-1]):
        first = valid[..., l] & ~valid[..., l - 1]
        b = beta[..., l]
        vb = np.where(first, v[..., l], b * v[..., l] + (1.0 - b) * vb)
        w0 = np.where(first, 0.0, w0 * (1.0 - b))
    return vb, w0
