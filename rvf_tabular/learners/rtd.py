"""Recurrent TD (paper, Algorithm 1) and O-RTD: a short driver over step functions, with a config object.

The recurrent value of step ``t`` of a trajectory is Eq. (value),
``V^beta(s_t) = beta(s_t) V(s_t) + (1 - beta(s_t)) V^beta(s_{t-1})``, ``V^beta(s_0) = V(s_0)``, with a
linear value ``V(s) = theta . x(s)`` (tabular: one-hot of the observation) and an emphasis
``beta(s) = sigmoid(omega . x_beta(s))`` (tabular: one omega per observation), or a fixed ``beta`` per
observation (O-RTD). The equations live in ``rvf_tabular.core.rvf`` (re-exported here); this module holds

* ``RTDConfig``      every option of RTD, validated once (one place for defaults);
* ``RTDState``       what a step carries: theta, omega, the traces and the last ``V^beta``;
* ``rtd_step``       one step of Algorithm 1 for every batch row (online or forward-view target);
* ``rtd_exact_update`` one episode with Eq. (grad_rvf) by backpropagation (``grad="exact"``);
* ``rtd`` / ``ortd`` the episode drivers over an ``Episodes`` batch; ``rtd_stream`` the same over a
  ``TransitionStream`` of per-visit features (every option, the forward view included); ``rtd_steps``
  is the step factory (online view) that the one driver ``learners.run`` runs over any stream, and
  ``rtd_kernel`` the whole-episode kernel it picks for the other options;
* ``fused_step``, ``Stacked``  ``rtd_step``'s floats in fewer NumPy calls, in place (what the step factory
  and the kernel run; ``rtd_step`` stays the reference, and off-policy RTD's step).

Bootstrapping. ``bootstrap="vbeta"`` (default) bootstraps the targets on ``V^beta(s_{t+1})``;
``bootstrap="v"`` on the plain ``V(s_{t+1})`` as in the convergence section. The aliased Y-chain needs
``"vbeta"``: the plain value of the aliased observation is the average of the two branches (about
0) and, with beta -> 0 on that observation, it receives almost no update, so a target that bootstraps
on it is biased towards 0 for the state before it; the recurrent value ``V^beta`` of the aliased
state carries the branch from the earlier states and is the quantity being learned.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np

from ..core.errors import DivergenceMonitor
from ..core.returns import lambda_returns
from ..core.rvf import (BOOTSTRAPS, rvf_window_recursion, omega_trace_step, rtd_td_error, rvf_backward, rvf_trace_step, rvf_value_step,
                        rvf_values, rvf_weights, sigmoid, omega_local_gradient)
from ..core.checks import check_rate
from ..processes.sampling import Episodes, as_paths, check_paths, per_visit
from .inputs import check_episode_inputs, holds_negative_zero, one_hot_columns, visit_columns
from .output import LearnerOutput
from .registry import Kernel
from .settings import Boolean, Choice, Optional, PerState, Real, Table
from .td import dot

__all__ = ["RTDConfig", "RTDState", "RTDStepInput", "rtd_step", "rtd_exact_update", "rtd", "ortd", "rtd_stream",
           "rtd_steps", "ortd_steps", "needs_episodes", "rtd_kernel", "fused_step", "fusable", "step_betas", "Stacked",
           "episode_slots", "episode_arrays", "check_options", "window_values",
           "GRADS", "VIEWS", "BOOTSTRAPS", "sigmoid", "rvf_values", "rvf_weights", "rvf_trace_step",
           "omega_trace_step", "omega_local_gradient", "rvf_backward", "rtd_td_error", "rtd_allowed", "step_input", "RTDCarry"]

GRADS = ("trace", "exact")
VIEWS = ("online", "offline")


def _choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")


def _scalar(name, value, lo, hi=None):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v < lo or (hi is not None and v > hi):
        allowed = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValueError(f"{name} must be in {allowed}, got {value!r}")
    return v


@dataclass(frozen=True)
class RTDConfig:
    """Every option of RTD / O-RTD. Scalars are checked here; per-row arrays by ``for_batch``.

    Fields:
        alpha, alpha_beta: step sizes of theta and omega (scalar or one per batch row, >= 0).
        lam: the target. ``lam = 0``: TD(0), ``r + gamma V^beta(s_{t+1})``; ``lam > 0``: the
            lambda-return (RTD(lambda)). Scalar or per row, in [0, 1].
        gamma: the discount (``evaluate`` passes the MDP's).
        beta: ``None`` to learn omega; an ``(n_obs,)`` array in [0, 1] fixes beta per observation (O-RTD).
        omega0: initial omega, scalar or ``(F_beta,)`` (0 gives beta = 0.5).
        grad: ``"trace"``, Eq. (trace) for theta and ``omega_trace_step`` for omega, updated as the
            episode runs; ``"exact"``, Eq. (grad_rvf) by backpropagation through the episode with its
            starting parameters, one update at the episode's end.
        view: for ``grad="trace"``: ``"online"`` (default), an update every step, the lambda target by
            a gamma*lambda trace of the beta-traces (backward view); ``"offline"``, the forward view:
            the lambda-returns from the episode's starting parameters, updates for t = 0..T-1 at its
            end. ``grad="exact"`` is always offline.
        bootstrap: ``"vbeta"`` or ``"v"``: what the targets bootstrap on (module docstring).
        threshold: ``C`` in [0, 1]: the update of theta from step t to ``s_{t-k}`` is skipped when its
            eligibility ``c_{t,k} < C`` (convergence section); 0 keeps every update.
        beta_reg: ``kappa >= 0`` of the appendix's regulariser ``kappa beta(s_t)`` (pushes beta down).
        reward_adjust: ``V^beta_t = beta V_t + (1 - beta)(V^beta_{t-1} - r_{t-1})`` (discussion,
            "Adjusting for the reward"); off by default.
    """

    alpha: object = 0.5
    lam: object = 0.0
    gamma: float = 1.0
    alpha_beta: object = 1.0
    beta: object = None
    omega0: object = 0.0
    grad: str = "trace"
    view: str | None = None
    bootstrap: str = "vbeta"
    threshold: float = 0.0
    beta_reg: float = 0.0
    reward_adjust: bool = False

    def __post_init__(self):
        _choice("grad", self.grad, GRADS)
        view = self.view if self.view is not None else ("offline" if self.grad == "exact" else "online")
        _choice("view", view, VIEWS)
        if self.grad == "exact" and view == "online":
            raise ValueError("view must be 'offline' with grad='exact' (backpropagation through the episode "
                             "updates at its end), got view='online'")
        _choice("bootstrap", self.bootstrap, BOOTSTRAPS)
        if not isinstance(self.reward_adjust, (bool, np.bool_)):
            raise ValueError(f"reward_adjust must be True or False, got {self.reward_adjust!r}")
        object.__setattr__(self, "view", view)
        object.__setattr__(self, "threshold", _scalar("threshold", self.threshold, 0.0, 1.0))
        object.__setattr__(self, "beta_reg", _scalar("beta_reg", self.beta_reg, 0.0))
        object.__setattr__(self, "gamma", _scalar("gamma", self.gamma, 0.0, 1.0))

    @property
    def learn_beta(self) -> bool:
        """True when omega is learned (``beta is None``)."""
        return self.beta is None

    def for_batch(self, B: int) -> "RTDConfig":
        """The same config with ``alpha``, ``alpha_beta``, ``lam`` as checked ``(B,)`` arrays."""
        return replace(self, alpha=check_rate("alpha", self.alpha, B), lam=check_rate("lam", self.lam, B, upper=1.0),
                       alpha_beta=check_rate("alpha_beta", self.alpha_beta, B) if self.learn_beta else np.zeros(B))


CONFIG_FIELDS = tuple(f.name for f in fields(RTDConfig))


class RTDState(NamedTuple):
    """What one step of RTD carries for every row (``(B, F)`` / ``(B, F_beta)`` / ``(B,)`` arrays).

    ``e_theta``, ``e_omega``: Eq. (trace) and the omega trace; ``z_theta``, ``z_omega``: their
    gamma*lambda traces (online view); ``vbeta``: the last ``V^beta``.
    """

    theta: np.ndarray
    omega: np.ndarray
    e_theta: np.ndarray
    e_omega: np.ndarray
    z_theta: np.ndarray
    z_omega: np.ndarray
    vbeta: np.ndarray

    @classmethod
    def start(cls, theta, omega) -> "RTDState":
        """Zero traces around the given parameters."""
        B = theta.shape[0]
        return cls(theta, omega, np.zeros_like(theta), np.zeros_like(omega), np.zeros_like(theta),
                   np.zeros_like(omega), np.zeros(B))


class RTDStepInput(NamedTuple):
    """One time step for every row. ``beta`` / ``beta_next``: emphases of ``s_t`` and ``s_{t+1}``
    (``beta`` is taken as 1 where ``first``); ``r_prev``: reward into ``s_t`` (reward-adjusted
    recursion); ``target``: the forward-view target ``G_t`` (None: online backward view);
    ``grad_theta``: a replacement for Eq. (trace) (the thresholded trace), or None."""

    x: np.ndarray
    xb: np.ndarray
    beta: np.ndarray
    x_next: np.ndarray
    beta_next: np.ndarray
    r: np.ndarray
    r_prev: np.ndarray
    discount: np.ndarray
    first: np.ndarray
    active: np.ndarray
    target: np.ndarray | None = None
    grad_theta: np.ndarray | None = None


def rtd_step(s: RTDState, inp: RTDStepInput, cfg: RTDConfig):
    """One step of Algorithm 1 for every row, ``cfg`` from ``RTDConfig.for_batch``.

    ``V^beta_t = beta_t V_t + (1 - beta_t) V^beta_{t-1}`` (Eq. (value), ``beta_t := 1`` at an episode
    start); ``e_t`` by Eq. (trace); ``delta_t = target - V^beta_t`` (``rtd_td_error`` online);
    ``theta += alpha delta_t z_t``, ``omega += alpha_beta delta_t z^omega_t`` (active rows), where
    ``z = e`` in the forward view and ``z_t = gamma lambda z_{t-1} + e_t`` online.
    Returns ``(state, beta_t, delta_t)``.
    """
    first, active = inp.first, inp.active
    bt = np.where(first, 1.0, inp.beta)
    v = dot(s.theta, inp.x)
    prev = np.where(first, v, s.vbeta - inp.r_prev if cfg.reward_adjust else s.vbeta)
    vb = rvf_value_step(v, bt, prev)                                  # Eq. (value)
    e_th = rvf_trace_step(np.where(first[:, None], 0.0, s.e_theta), inp.x, bt)   # Eq. (trace)
    grad_th = e_th if inp.grad_theta is None else inp.grad_theta
    e_om = s.e_omega
    if cfg.learn_beta:
        e_om = omega_trace_step(np.where(first[:, None], 0.0, e_om), inp.xb, bt, v, prev)
    if inp.target is None:                                            # online: backward view
        decay = cfg.gamma * cfg.lam
        z_th = decay[:, None] * np.where(first[:, None], 0.0, s.z_theta) + grad_th
        z_om = decay[:, None] * np.where(first[:, None], 0.0, s.z_omega) + e_om
        v1 = dot(s.theta, inp.x_next)
        b1 = inp.beta_next
        vb1 = rvf_value_step(v1, b1, vb - inp.r if cfg.reward_adjust else vb)
        delta = rtd_td_error(inp.r, inp.discount, v1, vb1, vb, cfg.lam, cfg.bootstrap)
    else:                                                             # forward view
        z_th, z_om = grad_th, e_om
        delta = inp.target - vb
    d = np.where(active, delta, 0.0)
    theta = s.theta + (cfg.alpha * d)[:, None] * z_th
    omega = s.omega
    if cfg.learn_beta:
        omega = omega + (cfg.alpha_beta * d)[:, None] * z_om
        if cfg.beta_reg > 0.0:
            reg = cfg.alpha_beta * cfg.beta_reg * np.where(active & ~first, bt * (1.0 - bt), 0.0)
            omega = omega - reg[:, None] * inp.xb
    return RTDState(theta, omega, e_th, e_om, z_th, z_om, vb), bt, delta


def rtd_exact_update(theta, omega, X, XB, beta_t, R, D, M, cfg: RTDConfig):
    """One episode of RTD with Eq. (grad_rvf): forward pass and lambda-returns with the episode's
    starting parameters, backpropagation of ``1/2 sum_t (G_t - V^beta_t)^2 (+ kappa sum_t beta_t)``
    through the episode, one semi-gradient step (targets held fixed).

    ``X (B, L+1, F)``, ``XB (B, L+1, F_beta)``, ``beta_t (B, L+1)``, ``R, D, M (B, L)``. Returns ``(theta, omega)``.
    """
    L = R.shape[1]
    v = np.einsum("bkf,bf->bk", X, theta)
    bt = beta_t.copy()
    bt[:, 0] = 1.0
    adjust = R if cfg.reward_adjust else None
    vb = rvf_values(v, bt, adjust)
    G = lambda_returns(R, D, (vb if cfg.bootstrap == "vbeta" else v)[:, 1:], cfg.lam.reshape(-1, 1))
    g_direct = np.where(M, -(G - vb[:, :L]), 0.0)
    g_v, g_b = rvf_backward(g_direct, v[:, :L], bt[:, :L], vb[:, :L], adjust)
    if cfg.threshold > 0.0:
        c = rvf_weights(bt[:, :L])                           # (B, L, L)
        c = np.where(c >= cfg.threshold, c, 0.0)
        grad_th = np.einsum("bt,btj,bjf->bf", g_direct, c, X[:, :L])
    else:
        grad_th = np.einsum("bt,btf->bf", g_v, X[:, :L])
    theta = theta - cfg.alpha[:, None] * grad_th
    if cfg.learn_beta:
        dsig = bt[:, :L] * (1.0 - bt[:, :L])
        g_om = g_b * dsig
        if cfg.beta_reg > 0.0:
            g_om = g_om + cfg.beta_reg * np.where(M, dsig, 0.0) * (np.arange(L) > 0)
        omega = omega - cfg.alpha_beta[:, None] * np.einsum("bt,btf->bf", g_om, XB[:, :L])
    return theta, omega


def _thresholded_trace(elig, X, t, C):
    """``sum_{j<=t} c_{t,t-j} [c_{t,t-j} >= C] x_j``: Eq. (trace) with the updates below ``C`` skipped."""
    c = elig[:, : t + 1]
    return np.einsum("bj,bjf->bf", np.where(c >= C, c, 0.0), X[:, : t + 1])


def _trace_episode(state, X, XB, Bt, R, D, M, L, G, cfg):
    """One episode of Algorithm 1 by ``rtd_step`` (``G`` given: forward view)."""
    B = X.shape[0]
    state = RTDState.start(state.theta, state.omega)
    elig = np.zeros((B, L)) if cfg.threshold > 0.0 else None
    zeros = np.zeros(B)
    for t in range(L):
        first = np.full(B, t == 0)
        grad_th = None
        beta_t = np.ones(B) if t == 0 else Bt(state.omega, t)
        if elig is not None:
            elig[:, :t] *= (1.0 - beta_t)[:, None]
            elig[:, t] = beta_t
            grad_th = _thresholded_trace(elig, X, t, cfg.threshold)
        online = G is None
        inp = RTDStepInput(X[:, t], XB[:, t], beta_t, X[:, t + 1], Bt(state.omega, t + 1) if online else zeros,
                           R[:, t], R[:, t - 1] if t > 0 else zeros, D[:, t], first,
                           M[:, t], None if online else G[:, t], grad_th)
        state = rtd_step(state, inp, cfg)[0]
    return state


# ---- fused steps: rtd_step's floats in a few NumPy calls on the whole batch, traces and parameters in place ----
def fused_step(s: RTDState, x, xn, xb, b, b1, r, discount, first, active, cfg: RTDConfig):
    """``rtd_step``'s online view (no threshold, no reward adjustment) with the same floats in fewer calls;
    ``s``'s traces and parameters are updated in place (it must own them). ``b``, ``b1``: beta of
    ``s_t`` and ``s_{t+1}``; ``xb``: ``x_beta(s_t)``. With ``beta_t := 1`` where ``first``:

        V^beta_t = beta_t V_t + (1 - beta_t) V^beta_{t-1},   e_t = beta_t x_t + (1 - beta_t) e_{t-1},
        z_t = gamma lambda z_{t-1} + e_t,   theta += alpha delta_t z_t,   omega += alpha_beta delta_t z^omega_t.

    Returns ``(state, beta_t)``."""
    bt = np.where(first, 1.0, b)
    v, v1 = dot(s.theta, x), dot(s.theta, xn)
    prev = np.where(first, v, s.vbeta)
    omb = 1.0 - bt
    vb = bt * v + omb * prev                                          # Eq. (value)
    fc, ombc, decay = first[:, None], omb[:, None], (cfg.gamma * cfg.lam)[:, None]
    _trace_in_place(s.e_theta, s.z_theta, bt[:, None] * x, ombc, decay, fc)
    if cfg.learn_beta:
        lg = bt * omb * (v - prev)                                    # omega_local_gradient
        _trace_in_place(s.e_omega, s.z_omega, lg[:, None] * xb, ombc, decay, fc)
    vb1 = b1 * v1 + (1.0 - b1) * vb
    d = np.where(active, rtd_td_error(r, discount, v1, vb1, vb, cfg.lam, cfg.bootstrap), 0.0)
    _update_in_place(s, d, bt, active & ~first, xb, cfg, s.z_theta, s.z_omega)
    return s._replace(vbeta=vb), bt


def _trace_in_place(e, z, new, ombc, decay, fc):
    """Eq. (trace) and the lambda trace in place, restarted where ``fc``: ``e <- new + (1 - beta) e``,
    ``z <- decay z + e`` (``new = beta x``, or the omega trace's local term; ``rvf_trace_step``'s floats)."""
    if fc is not None:
        np.copyto(e, 0.0, where=fc)
    e *= ombc
    e += new
    if z is not None:
        np.copyto(z, 0.0, where=fc)
        z *= decay
        z += e


def _update_in_place(s: RTDState, d, bt, live, xb, cfg: RTDConfig, z_th, z_om):
    """``theta += (alpha d) z_theta``; learned beta: ``omega += (alpha_beta d) z_omega``, then the
    regulariser ``omega -= alpha_beta kappa beta_t (1 - beta_t) x_beta`` on the ``live`` rows."""
    theta, omega = s.theta, s.omega
    theta += (cfg.alpha * d)[:, None] * z_th
    if cfg.learn_beta:
        omega += (cfg.alpha_beta * d)[:, None] * z_om
        if cfg.beta_reg > 0.0:
            reg = cfg.alpha_beta * cfg.beta_reg * np.where(live, bt * (1.0 - bt), 0.0)
            omega -= reg[:, None] * xb


def _forward_step(s: RTDState, x, xb, bt, r_prev, target, active, cfg: RTDConfig):
    """``rtd_step``'s forward view at a step past the start (threshold 0), in place, the same floats:
    ``V^beta_t = beta_t V_t + (1 - beta_t)(V^beta_{t-1} - r_{t-1})`` (``r_prev`` None: no adjustment),
    Eq. (trace), ``delta_t = G_t - V^beta_t``, ``theta += alpha delta_t e_t``,
    ``omega += alpha_beta delta_t e^omega_t``."""
    v = dot(s.theta, x)
    prev = s.vbeta if r_prev is None else s.vbeta - r_prev
    omb = 1.0 - bt
    vb = bt * v + omb * prev
    ombc = omb[:, None]
    _trace_in_place(s.e_theta, None, bt[:, None] * x, ombc, None, None)
    if cfg.learn_beta:
        _trace_in_place(s.e_omega, None, (bt * omb * (v - prev))[:, None] * xb, ombc, None, None)
    d = np.where(active, target - vb, 0.0)
    _update_in_place(s, d, bt, active, xb, cfg, s.e_theta, s.e_omega)
    return s._replace(vbeta=vb)


class Stacked:
    """A learned beta on the value's own features (``x_beta = x``): theta and omega side by side in
    ``P (B, 2, F)``, their traces in ``E`` and ``Z`` the same way, so that one call serves both:

        [V_t, omega . x_t] = P x_t,   E <- (1 - beta_t) E + [beta_t, g_t] x_t,   Z <- gamma lambda Z + E,
        P += [alpha, alpha_beta] delta_t Z     (g_t = beta_t (1 - beta_t)(V_t - V^beta_{t-1}))

    element by element the operations of ``fused_step`` / ``_forward_step``, so the same floats."""

    def __init__(self, s: RTDState, cfg: RTDConfig):
        B = s.theta.shape[0]
        self.cfg, self.K, self.D = cfg, np.empty((B, 2)), np.empty((B, 2, 2))
        self.A = np.stack([cfg.alpha, cfg.alpha_beta], axis=1)
        self.decay = (cfg.gamma * cfg.lam)[:, None, None]
        self.load(s)

    def load(self, s: RTDState):
        """Take the parameters, traces and ``V^beta`` of ``s`` (copied)."""
        self.P = np.stack([s.theta, s.omega], axis=1)
        self.E = np.stack([s.e_theta, s.e_omega], axis=1)
        self.Z = np.stack([s.z_theta, s.z_omega], axis=1)
        self.vbeta = s.vbeta

    def state(self) -> RTDState:
        """The state as an ``RTDState`` of views."""
        P, E, Z = self.P, self.E, self.Z
        return RTDState(P[:, 0], P[:, 1], E[:, 0], E[:, 1], Z[:, 0], Z[:, 1], self.vbeta)

    def online(self, x, xn, r, discount, first, active):
        """``fused_step`` with ``beta = sigmoid(omega . x)``; returns ``beta_t``."""
        D, cfg = self.D, self.cfg
        np.einsum("bjf,bf->bj", self.P, x, out=D[:, 0])
        np.einsum("bjf,bf->bj", self.P, xn, out=D[:, 1])
        b = sigmoid(D[:, :, 1])                                        # beta of s_t and s_{t+1}
        v, v1 = D[:, 0, 0], D[:, 1, 0]
        bt = np.where(first, 1.0, b[:, 0])
        prev = np.where(first, v, self.vbeta)
        omb = 1.0 - bt
        vb = bt * v + omb * prev
        fc = first[:, None, None]
        np.copyto(self.E, 0.0, where=fc)
        self._traces(x, bt, omb, v, prev)
        np.copyto(self.Z, 0.0, where=fc)
        self.Z *= self.decay
        self.Z += self.E
        vb1 = b[:, 1] * v1 + (1.0 - b[:, 1]) * vb
        d = np.where(active, rtd_td_error(r, discount, v1, vb1, vb, cfg.lam, cfg.bootstrap), 0.0)
        self._update(d, bt, active & ~first, x, self.Z)
        self.vbeta = vb
        return bt

    def forward(self, x, r_prev, target, active):
        """``_forward_step`` with ``beta = sigmoid(omega . x)``."""
        vl = np.einsum("bjf,bf->bj", self.P, x)
        v, bt = vl[:, 0], sigmoid(vl[:, 1])
        prev = self.vbeta if r_prev is None else self.vbeta - r_prev
        omb = 1.0 - bt
        self.vbeta = vb = bt * v + omb * prev
        self._traces(x, bt, omb, v, prev)
        self._update(np.where(active, target - vb, 0.0), bt, active, x, self.E)

    def _traces(self, x, bt, omb, v, prev):
        K, E = self.K, self.E
        K[:, 0] = bt
        np.multiply(bt * omb, v - prev, out=K[:, 1])                  # omega_local_gradient
        E *= omb[:, None, None]
        E += K[:, :, None] * x[:, None, :]

    def _update(self, d, bt, live, x, Z):
        self.P += (self.A * d[:, None])[:, :, None] * Z
        if self.cfg.beta_reg > 0.0:
            reg = self.cfg.alpha_beta * self.cfg.beta_reg * np.where(live, bt * (1.0 - bt), 0.0)
            self.P[:, 1] -= reg[:, None] * x


class Indexed:
    """RTD's forward view for one-hot features ``x_t = 1_{c_t}``, by state index: theta and, with a learned
    beta, omega side by side in ``P (B, n, W)`` (``n`` 2 or 1, ``W = max(F, F_beta) + 2``), their traces in
    ``E`` the same way. ``positions`` turns columns into flat positions: the read of ``c_t`` (column ``F``
    / ``F_beta``, a zero feature vector's, stays 0) and the trace's write (column ``W - 1`` takes a zero
    vector's and is never read). A step is ``Stacked.forward``'s (``_forward_step``'s, ``_forward_fixed``'s)::

        [V_t, omega . x_beta] = P[c_t, c^beta_t],   E <- (1 - beta_t) E + [beta_t, g_t] 1_{c_t},
        P += [alpha, alpha_beta] (G_t - V^beta_t) E      (g_t = beta_t (1 - beta_t)(V_t - V^beta_{t-1}))

    Its parameters are the dense path's bit for bit while they are finite, given theta and omega
    without -0.0 at the start (w0, omega0 holding -0.0 run densely; ``x + y`` is -0.0 only if both are,
    so no update makes one):

    * a dot product with a one-hot vector is its one product ``P[c] * 1``: ``einsum`` starts its sum at
      +0 and adds the other products, +-0, which leave a number that is not -0.0 as it is (a zero vector
      gives +0, the zero column's 0);
    * the dense trace adds ``K x_f = K * 0 = +-0`` to every other entry, which leaves it as it is except
      that ``-0 + (+0) = +0``: theta's entries are never -0.0 (sums and products of numbers >= +0 that
      are not -0), omega's can be (``1 - beta = +0`` once beta saturates at 1, or an underflow). A trace
      entry that differs from the dense one only in the sign of a zero stays so (``x * m``, ``x + y``
      with the same other operand) and reaches the parameters only as ``P + c * (+-0) = P`` (P is not
      -0.0; ``c`` not finite gives the same NaN): the parameters, V and V^beta are the dense ones;
    * the decay of the traces and ``P += ...`` stay dense.

    With a weight that is not finite a dense dot product is NaN (``0 * inf``) and this one need not be,
    and where ``g_t`` is not finite (``V^beta`` overflowed) the dense trace is NaN off ``c_t`` and this
    one is not: in both cases the row is non-finite on both paths (a sum with a non-finite term is not
    finite) up to the end of the episode, which is all ``_episode`` needs."""

    def __init__(self, s: RTDState, cfg: RTDConfig):
        (B, F), Fb = s.theta.shape, s.omega.shape[1]
        n, self.W = (2 if cfg.learn_beta else 1), max(F, Fb) + 2
        self.cfg, self.F, self.Fb, self.s = cfg, F, Fb, s
        self.P, self.E = np.zeros((B, n, self.W)), np.zeros((B, n, self.W))
        for a, th, om in ((self.P, s.theta, s.omega), (self.E, s.e_theta, s.e_omega)):
            a[:, 0, :F] = th
            if n == 2:
                a[:, 1, :Fb] = om
        self.Pf, self.Ef = self.P.reshape(-1), self.E.reshape(-1)
        self.A = np.stack([cfg.alpha, cfg.alpha_beta][:n], axis=1)
        self.base = (np.arange(B)[:, None] * n + np.arange(n)) * self.W

    def positions(self, C, Cb):
        """``(read, write)``: flat positions ``(K, B, n)`` (time first) of columns ``C``, ``Cb (B, K)``."""
        n = self.P.shape[1]
        cols = np.stack([C, Cb][:n], axis=-1).transpose(1, 0, 2)
        return self.base + cols, self.base + np.where(cols == np.array([self.F, self.Fb][:n]), self.W - 1, cols)

    def state(self) -> RTDState:
        """The state as an ``RTDState`` (views; omega and its trace as given with a fixed beta, the lambda
        traces as given: the forward view does not use them)."""
        s, F, Fb = self.s, self.F, self.Fb
        two = self.P.shape[1] == 2
        return s._replace(theta=self.P[:, 0, :F], omega=self.P[:, 1, :Fb] if two else s.omega,
                          e_theta=self.E[:, 0, :F], e_omega=self.E[:, 1, :Fb] if two else s.e_omega,
                          vbeta=self.vbeta)

    def forward(self, at, put, bt, omb, r_prev, target, active):
        """One step at the positions ``at`` / ``put``; ``bt``, ``omb``: a fixed beta and ``1 - beta``
        (None: ``sigmoid(omega . x_beta)``)."""
        vl = self.Pf[at]
        v = vl[:, 0]
        if bt is None:
            bt = sigmoid(vl[:, 1])
            omb = 1.0 - bt
        prev = self.vbeta if r_prev is None else self.vbeta - r_prev
        self.vbeta = vb = bt * v + omb * prev
        self.E *= omb[:, None, None]
        a = self.Ef[put]                                              # E[c_t] += [beta_t, g_t]
        a[:, 0] += bt
        if a.shape[1] == 2:
            a[:, 1] += np.multiply(bt * omb, v - prev)               # omega_local_gradient
        self.Ef[put] = a
        self.P += (self.A * np.where(active, target - vb, 0.0)[:, None])[:, :, None] * self.E
        if self.cfg.beta_reg > 0.0:                                   # omega -= reg x_beta: one entry
            reg = self.cfg.alpha_beta * self.cfg.beta_reg * np.where(active, bt * (1.0 - bt), 0.0)
            self.Pf[put[:, 1]] -= reg


def _index_forward(s: RTDState, cols, Bt, R, M, L, G, cfg: RTDConfig):
    """The forward view's steps ``1 .. L - 1`` (``Stacked.forward``, ``_forward_step``, ``_forward_fixed``)
    by state index (``Indexed``): ``cols = (C, Cb)``, the columns ``(B, L + 1)`` of ``x_t`` and
    ``x_beta(s_t)``; ``Bt(omega, 0, L)``: a fixed beta."""
    ix = Indexed(s, cfg)
    ix.vbeta = s.vbeta
    at, put = ix.positions(cols[0][:, :L], cols[1][:, :L] if cfg.learn_beta else cols[0][:, :L])
    bt = omb = [None] * L
    if not cfg.learn_beta:
        bt = np.ascontiguousarray(Bt(s.omega, 0, L).T)
        omb = 1.0 - bt
    for t in range(1, L):
        ix.forward(at[t], put[t], bt[t], omb[t], R[:, t - 1] if cfg.reward_adjust else None, G[:, t], M[:, t])
    return ix.state()


def _forward_fixed(s: RTDState, X, Bt, R, M, L, G, cfg: RTDConfig):
    """``_forward_step`` for steps ``1 .. L - 1`` with beta fixed (``Bt (B, L)``): the parameter-free
    parts, ``beta_t x_t`` and ``1 - beta_t``, for the whole episode at once; then per step
    ``V^beta_t = beta_t V_t + (1 - beta_t) V^beta_{t-1}``, ``e_t = beta_t x_t + (1 - beta_t) e_{t-1}``,
    ``theta += alpha (G_t - V^beta_t) e_t`` (the same floats)."""
    BX, OMB = Bt[:, :, None] * X[:, :L], 1.0 - Bt
    theta, e, vb = s.theta, s.e_theta, s.vbeta
    for t in range(1, L):
        prev = vb if not cfg.reward_adjust else vb - R[:, t - 1]
        vb = Bt[:, t] * dot(theta, X[:, t]) + OMB[:, t] * prev
        e *= OMB[:, t, None]
        e += BX[:, t]
        theta += (cfg.alpha * np.where(M[:, t], G[:, t] - vb, 0.0))[:, None] * e
    return s._replace(vbeta=vb)


def _owned(s: RTDState) -> RTDState:
    """``s`` with its own copies of theta, omega and the traces (the fused steps update them in place)."""
    return RTDState(*(a.copy() for a in s[:6]), s.vbeta)


def _fused_episode(state, X, XB, Bt, R, D, M, L, G, cfg, cols=None):
    """``_trace_episode`` (threshold 0; the online view without reward adjustment) by the fused steps:
    step 0 by ``rtd_step``, the forward view's later steps by ``_forward_step`` (``_index_forward`` with
    one-hot columns ``cols``), the online view's by ``fused_step``. ``Bt(omega, t, k)``: beta at steps
    ``t .. t + k - 1``, ``(B, k)``."""
    B = X.shape[0]
    s = RTDState.start(state.theta, state.omega)
    stack = cfg.learn_beta and XB is X
    if G is None and stack:
        st = Stacked(s, cfg)
        for t in range(L):
            st.online(X[:, t], X[:, t + 1], R[:, t], D[:, t], np.full(B, t == 0), M[:, t])
        return st.state()
    if G is None:
        s = _owned(s)
        for t in range(L):
            b = Bt(s.omega, t, 2)
            s = fused_step(s, X[:, t], X[:, t + 1], XB[:, t], np.ones(B) if t == 0 else b[:, 0], b[:, 1],
                           R[:, t], D[:, t], np.full(B, t == 0), M[:, t], cfg)[0]
        return s
    zeros = np.zeros(B)
    inp = RTDStepInput(X[:, 0], XB[:, 0], np.ones(B), X[:, 1], zeros, R[:, 0], zeros, D[:, 0], np.ones(B, bool),
                       M[:, 0], G[:, 0])
    s = rtd_step(s, inp, cfg)[0]
    if cols is not None:
        return _index_forward(s, cols, Bt, R, M, L, G, cfg)
    if stack:
        st = Stacked(s, cfg)
        for t in range(1, L):
            st.forward(X[:, t], R[:, t - 1] if cfg.reward_adjust else None, G[:, t], M[:, t])
        return st.state()
    s = _owned(s)
    if not cfg.learn_beta:
        return _forward_fixed(s, X, Bt(s.omega, 0, L), R, M, L, G, cfg)
    for t in range(1, L):
        s = _forward_step(s, X[:, t], XB[:, t], Bt(s.omega, t, 1)[:, 0], R[:, t - 1] if cfg.reward_adjust else None,
                          G[:, t], M[:, t], cfg)
    return s


def fusable(cfg: RTDConfig) -> bool:
    """Whether ``_fused_episode`` runs an episode of ``cfg`` (else ``_trace_episode``): the trace
    gradient with threshold 0, and the forward view or the online view without reward adjustment."""
    return cfg.grad == "trace" and cfg.threshold == 0.0 and (cfg.view == "offline" or not cfg.reward_adjust)


def rtd(episodes: Episodes, phi, w0=0.0, config: RTDConfig | None = None, *, gamma=None, beta_features=None,
        probe=None, mdp=None, on_divergence="raise", method_name=None, **options) -> LearnerOutput:
    """Recurrent TD (Algorithm 1) with a learned emphasis ``beta = sigmoid(omega . x_beta)``, or O-RTD.

    theta <- theta + alpha delta_t grad_theta V^beta(s_t);  omega <- omega + alpha_beta delta_t grad_omega V^beta(s_t).

    Args:
        episodes, phi, w0: the episode batch, ``(n_states + 1, F)`` features of V (zero last row) and
            the initial theta (scalar or ``(F,)``).
        gamma: the discount (``evaluate`` and the drivers pass the MDP's); default the config's.
        config: an ``RTDConfig``; ``**options`` (its field names: ``alpha``, ``lam``,
            ``alpha_beta``, ``beta``, ``omega0``, ``grad``, ``view``, ``bootstrap``, ``threshold``,
            ``beta_reg``, ``reward_adjust``) override its fields.
        beta_features: ``(n_states + 1, F_beta)`` features of beta (default ``phi``: per-observation omega).
        probe: optional state paths (a ``Paths``, or ``(P, L)`` states padded with ``n_states`` after
            each path's end); extras ``probe_predictions (B, E + 1, P, L)``: V^beta along each path
            with the parameters before the first episode and after each (NaN after a path's end).
            A fixed beta needs ``mdp`` (its observation map); with ``mdp`` the paths are checked
            (start state, feasible moves; ``sampling.check_paths``).
        on_divergence: ``"raise"`` or ``"mark"`` (``DivergenceMonitor``).
        method_name: the name used in divergence reports (default ``"rtd"``, or ``"ortd"`` with a fixed beta).

    Returns ``LearnerOutput(weights = theta (B, E + 1, F), diverged_at, extras)``; extras:
    ``omega (B, E + 1, F_beta)`` (learned beta only), ``beta_states (B, E + 1, n_states)``,
    ``beta_obs (B, E + 1, n_obs)`` (when ``mdp`` is given), ``vbeta (B, E, T)`` (V^beta along each
    episode with the parameters after it; 0 on padded steps) and ``probe_predictions``.
    """
    if gamma is not None:
        options["gamma"] = gamma
    unknown = sorted(set(options) - set(CONFIG_FIELDS))
    if unknown:
        raise TypeError(f"rtd got unknown options {unknown}; RTDConfig takes {list(CONFIG_FIELDS)}")
    if config is not None and not isinstance(config, RTDConfig):
        raise TypeError(f"config must be an RTDConfig, got {type(config).__name__}")
    cfg = replace(config, **options) if config is not None else RTDConfig(**options)
    name = method_name or ("ortd" if not cfg.learn_beta else "rtd")
    phi, theta, W = check_episode_inputs(episodes, phi, w0)
    B, E, T = episodes.shape
    cfg = cfg.for_batch(B)
    em = Emphasis(cfg, phi, beta_features, episodes, mdp)
    paths = None if probe is None else as_paths(probe, episodes.n_states)
    if paths is not None and mdp is not None:
        check_paths(paths, mdp)
    if paths is not None and not cfg.learn_beta and mdp is None:
        raise ValueError("probe with a fixed beta needs mdp= (the observation of each probe state)")
    monitor = DivergenceMonitor(name, B, on_divergence)
    Om = np.empty((B, E + 1) + em.omega0.shape)
    Om[:, 0] = omega = np.broadcast_to(em.omega0, (B,) + em.omega0.shape)
    vbeta_hist = np.zeros((B, E, T))
    probe_pred = None if paths is None else np.empty((B, E + 1) + paths.states.shape)
    if paths is not None:
        probe_pred[:, 0] = _path_vbeta(paths, phi, theta, omega, em, cfg)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(E):
            S, Ob = episodes.states[:, e], episodes.observations[:, e]          # (B, T + 1)
            X = phi[S]
            XB = X if em.table is phi else em.table[S]
            R, D, M = episodes.rewards[:, e], episodes.discounts[:, e], episodes.mask[:, e]
            th, om = _episode(theta, omega, X, XB, Ob, R, D, M & monitor.alive[:, None],
                              int(episodes.lengths[:, e].max()), cfg, em)
            # One check over (theta, omega), the bound on theta, omega finite (as the step driver):
            # a diverged row gets both back from before the episode.
            both = np.concatenate([th, om], axis=1)
            monitor.check(e, both, np.concatenate([W[:, e], Om[:, e]], axis=1), finite_only=om.shape[1])
            theta, omega = both[:, : th.shape[1]], both[:, th.shape[1]:]
            W[:, e + 1], Om[:, e + 1] = theta, omega
            vb_post = rvf_values(np.einsum("bkf,bf->bk", X, theta), em.of(omega, XB, Ob),
                                 R if cfg.reward_adjust else None)
            vbeta_hist[:, e] = np.where(M, vb_post[:, :T], 0.0)
            if paths is not None:
                probe_pred[:, e + 1] = _path_vbeta(paths, phi, theta, omega, em, cfg)
    extras = em.extras(Om, mdp, episodes.n_states, episodes.n_obs)
    extras["vbeta"] = vbeta_hist
    if probe_pred is not None:
        extras["probe_predictions"] = probe_pred
    return LearnerOutput(W, monitor.diverged_at, extras)


class Emphasis:
    """beta of every state: learned, ``sigmoid(omega . x_beta(s))`` on the table ``table``
    (``beta_features``, default ``phi``), or fixed per observation (O-RTD; ``table`` is a dummy
    ``(n + 1, 1)`` zero table and omega a dummy zero). ``cols``, ``beta_cols``: for one-hot features of
    the value and of beta, the column of each state (``visit_columns``; None: dense dot products)."""

    cols = beta_cols = None

    def __init__(self, cfg: RTDConfig, phi, beta_features, episodes: Episodes, mdp=None):
        n = episodes.n_states
        self.learn = cfg.learn_beta
        if self.learn:
            self.table = phi if beta_features is None else _feature_table("beta_features", beta_features, n)
            self.omega0 = _omega0(cfg, self.table.shape[1])
        else:
            if beta_features is not None:
                raise ValueError("beta_features only applies to a learned beta; got a fixed beta as well")
            self.beta_tab = np.append(_check_beta_array(cfg.beta, episodes.n_obs), 1.0)  # n_obs: terminal pad
            self.table, self.omega0 = np.zeros((n + 1, 1)), np.zeros(1)
        self.obs_table = None if mdp is None else np.append(np.asarray(mdp.obs), episodes.n_obs)

    def of(self, omega, XB, Ob):
        """``(B, K)`` beta from ``XB (B, K, F_beta)`` features (learned) or ``Ob (B, K)`` observations."""
        if not self.learn:
            return self.beta_tab[Ob]
        return sigmoid(np.einsum("bkf,bf->bk", XB, omega) if self.beta_cols is None else
                       _at_columns(omega, self.beta_cols[Ob]))

    def extras(self, Om, mdp, n, n_obs) -> dict:
        """``omega`` (learned beta), ``beta_states (B, K, n)`` and, with ``mdp``, ``beta_obs (B, K, n_obs)``."""
        B, K = Om.shape[:2]
        out = {}
        if self.learn:
            out["omega"] = Om
            out["beta_states"] = sigmoid(np.einsum("sf,bkf->bks", self.table[:n], Om))
        else:
            row = self.beta_tab[self.obs_table[:n]] if mdp is not None else np.full(n, np.nan)
            out["beta_states"] = np.broadcast_to(row, (B, K, n)).copy()
        if mdp is not None:
            obs = np.asarray(mdp.obs)
            first = np.array([np.flatnonzero(obs == o)[0] if np.any(obs == o) else 0 for o in range(n_obs)])
            out["beta_obs"] = out["beta_states"][:, :, first]
        return out


def _path_vbeta(paths, phi, theta, omega, em: Emphasis, cfg):
    """``(B, P, L)`` V^beta (Eq. (value)) along the probe paths, NaN after each path's end."""
    v = np.einsum("plf,bf->bpl", phi[paths.states], theta)
    if em.learn:
        bt = sigmoid(np.einsum("plf,bf->bpl", em.table[paths.states], omega))
    else:
        bt = np.broadcast_to(em.beta_tab[em.obs_table[paths.states]], v.shape)
    vb = rvf_values(v, bt, np.broadcast_to(paths.rewards, v.shape) if cfg.reward_adjust else None)
    return np.where(paths.valid, vb, np.nan)


def _at_columns(w, C):
    """``w . x`` for one-hot ``x = 1_C`` (``C (B, K)``; column ``F``: a zero vector) with its floats while
    ``w (B, F)`` is finite and holds no -0.0 (``Indexed``): ``w[b, C]``, +0 for column ``F``."""
    return np.concatenate([w, np.zeros((w.shape[0], 1))], axis=1)[np.arange(w.shape[0])[:, None], C]


def _episode(theta, omega, X, XB, Ob, R, D, M, L, cfg, em: Emphasis):
    """One episode of RTD for every row: ``(theta, omega)`` after it (``grad`` / ``view`` of ``cfg``).

    With one-hot features (``em.cols``) the forward view's values and steps go by state index
    (``_at_columns``, ``Indexed``). Every row starts an episode with finite parameters without -0.0
    (the divergence check after each episode restores a bad row), so an episode's floats are the
    dense path's up to a row's first non-finite weight; from there that row stays non-finite on
    both (a sum with a non-finite term is not finite), so the check restores it the same."""
    if cfg.grad == "exact":
        bt = em.of(omega, XB, Ob)[:, : L + 1]
        return rtd_exact_update(theta, omega, X[:, : L + 1], XB[:, : L + 1], bt, R[:, :L], D[:, :L], M[:, :L], cfg)
    G = None
    if cfg.view == "offline":                                # forward view: lambda-returns at the start
        v = np.einsum("bkf,bf->bk", X, theta) if em.cols is None else _at_columns(theta, em.cols[Ob])
        vb = rvf_values(v, em.of(omega, XB, Ob), R if cfg.reward_adjust else None)
        G = lambda_returns(R, D, (vb if cfg.bootstrap == "vbeta" else v)[:, 1:], cfg.lam.reshape(-1, 1))
    start = RTDState.start(theta, omega)
    if fusable(cfg):
        cols = None if em.cols is None or G is None or not _one_hot_episode(X, XB, em) else \
            (em.cols[Ob], None if em.beta_cols is None else em.beta_cols[Ob])
        s = _fused_episode(start, X, XB, lambda om, t, k: em.of(om, XB[:, t:t + k], Ob[:, t:t + k]), R, D, M, L, G,
                           cfg, cols)
    else:
        s = _trace_episode(start, X, XB, lambda om, t: em.of(om, XB[:, t:t + 1], Ob[:, t:t + 1])[:, 0],
                           R, D, M, L, G, cfg)
    return s.theta, s.omega


def _one_hot_episode(X, XB, em: Emphasis) -> bool:
    """Whether an episode's steps can go by index: a learned beta needs its columns and features without
    -0.0 (omega's trace adds ``g x``, whose sign a -0.0 would flip)."""
    return not em.learn or (em.beta_cols is not None and (XB is not X or not holds_negative_zero(X)))


def ortd(episodes: Episodes, phi, w0=0.0, config: RTDConfig | None = None, *, beta=None, gamma=None, probe=None,
         mdp=None, on_divergence="raise", **options) -> LearnerOutput:
    """O-RTD: RTD with beta fixed per observation (``beta``: ``(n_obs,)`` in [0, 1]); omega not learned.

    The Y-chain's "optimal" beta is ``envs.Y_CHAIN_ORTD_BETA``. Same options as ``rtd`` (``gamma``
    defaults to the config's).
    """
    beta = beta if beta is not None else (config.beta if config is not None else None)
    if beta is None:
        raise ValueError("beta must be an (n_obs,) array of fixed emphases in [0, 1] for ortd, got None")
    if gamma is not None:
        options["gamma"] = gamma
    return rtd(episodes, phi, w0, config, beta=np.asarray(beta, dtype=np.float64), probe=probe, mdp=mdp,
               on_divergence=on_divergence, method_name="ortd", **options)


def _omega0(cfg: RTDConfig, F_b: int) -> np.ndarray:
    """``cfg.omega0`` as a finite ``(F_b,)`` vector (a scalar is broadcast); one ``ValueError`` otherwise."""
    om = np.asarray(cfg.omega0, dtype=np.float64)
    if om.ndim > 1 or (om.ndim == 1 and om.shape != (F_b,)) or not np.all(np.isfinite(om)):
        raise ValueError(f"omega0 must be a finite scalar or have shape ({F_b},), got {cfg.omega0!r}")
    return np.broadcast_to(om, (F_b,)).copy()


def _check_beta_array(beta, n_obs):
    arr = np.asarray(beta, dtype=np.float64)
    if arr.shape != (n_obs,):
        raise ValueError(f"beta must have shape (n_obs,) = ({n_obs},), one value per observation, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0) or np.any(arr > 1.0):
        raise ValueError(f"beta must hold values in [0, 1], got {arr.tolist()}")
    return arr


def _feature_table(name, table, n):
    arr = np.asarray(table, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != n + 1 or arr.shape[1] < 1:
        raise ValueError(f"{name} must have shape (n_states + 1, F) = ({n + 1}, F) with F >= 1, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got non-finite entries in rows "
                         f"{sorted(set(np.nonzero(~np.isfinite(arr))[0].tolist()))}")
    return arr


# ---- RTD on streams of per-visit features, whole episodes at a time (forward view, exact gradient) -------
def rtd_stream(stream, *, rows=None, on_divergence="raise", beta_features=None, **options) -> LearnerOutput:
    """RTD / O-RTD over a ``sampling.TransitionStream`` of per-visit features, one episode at a time, so
    every option of ``RTDConfig`` applies: ``view="offline"`` (the forward view: lambda-return targets
    from the episode's starting parameters) and ``grad="exact"`` included (``_episode``, as ``rtd``).

    ``beta_features``: None (beta learned on the value's features at each visit), an
    ``(n_states + 1, F_beta)`` table indexed by state; ``beta``: a fixed emphasis per state (scalar or
    ``(n_states,)``, O-RTD). ``rows``: the stream row of each of the ``B`` rows (None: every row once),
    whose features are read in place: ``rtd_stream(stream.select(rows))``'s numbers. Returns
    ``LearnerOutput(weights (B, E + 1, F), diverged_at, extras)`` with ``omega (B, E + 1, F_beta)``
    (learned beta) and ``beta (B, K)``: the emphasis of each step with the parameters of its
    episode's start (1 at a start, 0 on padding).
    """
    options = {k: v for k, v in options.items() if k in CONFIG_FIELDS or k == "w0"}
    w0 = options.pop("w0", 0.0)
    if stream.gamma is not None:
        options.setdefault("gamma", stream.gamma)
    cfg = RTDConfig(**options)
    src, lengths = episode_slots(stream, rows)
    (B, E, T), F = src.shape, stream.n_features
    n = stream.n_states
    cfg = cfg.for_batch(B)
    theta = np.broadcast_to(np.asarray(w0, dtype=np.float64), (B, F)).copy()
    em = Emphasis.__new__(Emphasis)
    em.learn, em.obs_table = cfg.learn_beta, None
    if cfg.learn_beta:
        em.table = None if beta_features is None else _feature_table("beta_features", beta_features, n)
        em.omega0 = _omega0(cfg, F if em.table is None else em.table.shape[1])
    else:
        if beta_features is not None:
            raise ValueError("beta_features only applies to a learned beta; got a fixed beta as well")
        b = np.asarray(cfg.beta, dtype=np.float64)
        b = np.full(n, float(b)) if b.ndim == 0 else b
        em.beta_tab = np.append(_check_beta_array(b, n), 1.0)
        em.table, em.omega0 = None, np.zeros(0)
    em.cols, em.beta_cols = _stream_columns(stream, em, theta)
    monitor = DivergenceMonitor("rtd" if cfg.learn_beta else "ortd", B, on_divergence)
    W = np.empty((B, E + 1, F))
    W[:, 0] = theta
    Om = np.empty((B, E + 1, em.omega0.size))
    Om[:, 0] = omega = np.broadcast_to(em.omega0, (B, em.omega0.size)).copy()
    BT = np.zeros((B, E, T))
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(E):
            L = max(int(lengths[:, e].max()), 1)
            X, Ob, R, D, M = episode_arrays(stream, src[:, e], L, rows)
            XB = X if em.table is None else em.table[Ob]
            BT[:, e, :L] = np.where(np.arange(L) == 0, 1.0, em.of(omega, XB, Ob)[:, :L])
            th, om_ = _episode(theta, omega, X, XB, Ob, R, D, M & monitor.alive[:, None], L, cfg, em)
            both = np.concatenate([th, om_], axis=1)
            monitor.check(e, both, np.concatenate([W[:, e], Om[:, e]], axis=1), finite_only=om_.shape[1])
            theta, omega = both[:, :F], both[:, F:]
            W[:, e + 1], Om[:, e + 1] = theta, omega
    own = stream if rows is None else stream.select(rows, features=False)   # the rows' flags
    K = own.shape[1]
    idx = np.broadcast_to(np.arange(K), (B, K))
    pos = idx - np.maximum.accumulate(np.where(own.starts, idx, 0), axis=1)
    ep = np.maximum(own.episode, 0)
    beta = np.where(own.valid, BT[np.arange(B)[:, None], ep, np.minimum(pos, T - 1)], 0.0)
    extras = {"beta": beta}
    if cfg.learn_beta:
        extras["omega"] = Om
    return LearnerOutput(W, monitor.diverged_at, extras)


def _stream_columns(stream, em: Emphasis, theta):
    """``(cols, beta_cols)`` of ``Emphasis`` on a stream: the column of each state for one-hot per-visit
    features (``visit_columns``; the terminal state's is a zero vector's, as ``episode_arrays`` gives
    it) and beta's (the value's, or a one-hot ``beta_features`` table's without -0.0); None where the
    features are not one-hot, or the initial theta or omega hold -0.0."""
    cols = visit_columns(stream)
    if cols is None or holds_negative_zero(theta) or holds_negative_zero(em.omega0):
        return None, None
    cols = cols.copy()
    cols[stream.n_states] = stream.n_features
    if not em.learn or em.table is None:
        return cols, None if not em.learn else cols
    table = one_hot_columns(em.table)
    return cols, None if table is None or holds_negative_zero(em.table) else table


def episode_slots(stream, rows=None):
    """Where each row's episodes lie in ``stream``: ``src (B, E, T)``, the stream position of step ``t`` of
    episode ``e`` (-1 on padding; ``sampling.episodes_of``'s layout without copying the features) and
    ``lengths (B, E)``; with ``rows``, those of ``stream.select(rows)`` (row ``b`` lies in stream row
    ``rows[b]``, at the same positions)."""
    if stream.x is None or stream.n_states is None:
        raise ValueError("rtd_stream needs a stream of per-visit features (stream.x) and state indices")
    if rows is not None:
        stream = stream.select(rows, features=False)
    B, K = stream.shape
    idx = np.broadcast_to(np.arange(K), (B, K))
    pos = idx - np.maximum.accumulate(np.where(stream.starts, idx, 0), axis=1)
    v, ep = stream.valid, stream.episode
    b_idx = np.broadcast_to(np.arange(B)[:, None], (B, K))
    lengths = np.zeros((B, stream.n_episodes), dtype=np.int64)
    np.add.at(lengths, (b_idx[v], ep[v]), 1)
    src = np.full((B, stream.n_episodes, max(int(lengths.max()), 1)), -1, dtype=np.int64)
    src[b_idx[v], ep[v], pos[v]] = idx[v]
    return src, lengths


def episode_arrays(stream, src_e, L, rows=None):
    """One episode of every row from its slots ``src_e (B, T)`` (``episode_slots``): features ``X (B, L + 1, F)``
    and states ``Ob (B, L + 1)`` with the terminal state after the last step (zero features, ``n_states``),
    rewards, discounts and mask ``(B, L)`` (0 / False on padding): ``episodes_of``'s numbers. ``rows``:
    row ``b`` is read from stream row ``rows[b]`` (None: row ``b``)."""
    B = src_e.shape[0]
    k = np.concatenate([src_e[:, :L], np.full((B, 1), -1)], axis=1)
    m, b = k >= 0, (np.arange(B) if rows is None else np.asarray(rows, dtype=np.int64))[:, None]
    k = np.maximum(k, 0)
    f64 = lambda a: a.astype(np.float64, copy=False)  # noqa: E731
    X = f64(stream.x[b, k])                          # a new array: its padding is set to 0 in place
    X[~m] = 0.0
    Ob = np.where(m, stream.states[b, k], stream.n_states)
    m, k = m[:, :L], k[:, :L]
    return X, Ob, f64(np.where(m, stream.rewards[b, k], 0.0)), f64(np.where(m, stream.discounts[b, k], 0.0)), m


# ---- the step factory (online view) and the whole-episode kernel ---------------------------------------------
def needs_episodes(hyper: dict) -> bool:
    """RTD options that need whole episodes (the kernel): the forward view, the exact gradient, the
    threshold C, the reward-adjusted recursion."""
    return (hyper.get("view") == "offline" or hyper.get("grad") == "exact"
            or float(hyper.get("threshold") or 0.0) > 0.0 or bool(hyper.get("reward_adjust", False)))


@dataclass
class RTDCarry:
    """The carry of RTD's step path: the state ``s`` and the step's ``record`` (beta, V^beta)."""

    s: RTDState
    record: dict

    @property
    def theta(self):
        return self.s.theta

    @property
    def omega(self):
        return self.s.omega


@dataclass
class _StackedCarry:
    """The carry of a learned beta on the value's features: a ``Stacked``; ``s`` reads it as an
    ``RTDState`` and an assigned ``RTDState`` is copied in."""
    st: Stacked
    record: dict

    @property
    def s(self) -> RTDState:
        return self.st.state()

    @s.setter
    def s(self, value: RTDState):
        self.st.load(value)

    @property
    def theta(self):
        return self.st.P[:, 0]

    @property
    def omega(self):
        return self.st.P[:, 1]


def rtd_steps(hyper, B, gamma):
    """RTD / O-RTD as a step factory: ``rtd_step``'s floats (Algorithm 1, online view; run as ``fused_step``,
    or ``Stacked.online`` for a learned beta on the value's features) with ``V = theta . x``
    and ``beta = sigmoid(omega . x_beta)`` learned (``x_beta``: the value's features at this visit,
    or the per-state table ``beta_features``), or ``beta`` given per state (O-RTD). ``lam`` is the
    target (0: TD(0)'s, > 0: the lambda-return by the backward view). Records ``beta`` and ``vbeta``."""
    if needs_episodes(hyper):
        raise ValueError("RTD's step path runs the online view (grad='trace', view='online', threshold 0, "
                         "no reward adjustment); the other options run on its whole-episode kernel")
    fixed, table = hyper.get("beta"), hyper.get("beta_features")
    if fixed is not None and table is not None:
        raise ValueError("beta_features only applies to a learned beta; got a fixed beta as well")
    if table is not None:
        table = _feature_table("beta_features", table, np.asarray(table).shape[0] - 1)
    cfg = RTDConfig(alpha=hyper["alpha"], alpha_beta=hyper.get("alpha_beta", 0.0) if fixed is None else 0.0,
                    lam=hyper["lam"], gamma=gamma, bootstrap=hyper.get("bootstrap", "vbeta"),
                    beta=None if fixed is None else "per-state", beta_reg=hyper.get("beta_reg", 0.0)).for_batch(B)
    r_ = np.arange(B)

    def init(th, om):
        Fb = 0 if fixed is not None else (th.shape[1] if table is None else table.shape[1])
        o = np.asarray(hyper.get("omega0", 0.0), dtype=np.float64)
        if o.ndim > 1 or (o.ndim == 1 and o.shape != (Fb,)) or not np.all(np.isfinite(o)):
            raise ValueError(f"omega0 must be a finite scalar or have shape ({Fb},), got {hyper.get('omega0')!r:.60}")
        start = RTDState.start(th.copy(), np.broadcast_to(o, (B, Fb)).copy())
        return _StackedCarry(Stacked(start, cfg), {}) if stack else RTDCarry(start, {})

    def step(c, x, r, d, xn, start, active, s, s_next):
        if stack:
            c.record = {"beta": c.st.online(x, xn, r, d, start, active)}
            c.record["vbeta"] = c.st.vbeta
            return c
        xb, b, b1 = step_betas(c.s.omega, x, xn, s, s_next, fixed, table, r_, buf)
        c.s, bt = fused_step(c.s, x, xn, xb, b, b1, r, d, start, active, cfg)
        c.record = {"beta": bt, "vbeta": c.s.vbeta}
        return c
    buf, stack = np.empty((B, 2)), fixed is None and table is None
    return init, step


def step_betas(omega, x, xn, s, s_next, fixed, table, r_, buf):
    """``(x_beta(s_t), beta_t, beta_{t+1})`` of ``step_input`` with the two dot products of a learned beta
    in ``buf (B, 2)`` and one ``sigmoid`` over both."""
    if fixed is not None:
        return np.zeros((x.shape[0], 0)), fixed[r_, s], fixed[r_, s_next]
    xb, xbn = (x, xn) if table is None else (table[s], table[s_next])
    np.einsum("bf,bf->b", omega, xb, out=buf[:, 0])
    np.einsum("bf,bf->b", omega, xbn, out=buf[:, 1])
    b = sigmoid(buf)
    return xb, b[:, 0], b[:, 1]


def step_input(omega, x, r, d, xn, start, active, s, s_next, fixed, table, zeros, r_) -> RTDStepInput:
    """One step's ``RTDStepInput`` of every row (``r_ = arange(B)``, ``zeros (B,)``): ``beta_t`` and
    ``beta_{t+1}`` given per state (``fixed``, ``(B, n_states + 1)``), or learned, ``sigmoid(omega .
    x_beta)`` with ``x_beta`` the value's features at this visit or the per-state table ``table``."""
    if fixed is not None:
        xb = np.zeros((x.shape[0], 0))
        b, b1 = fixed[r_, s], fixed[r_, s_next]
    else:
        xb, xbn = (x, xn) if table is None else (table[s], table[s_next])
        b, b1 = sigmoid(dot(omega, xb)), sigmoid(dot(omega, xbn))
    return RTDStepInput(x, xb, b, xn, b1, r, zeros, d, start, active)


def ortd_steps(hyper, B, gamma):
    """O-RTD as a step factory: ``rtd_steps`` with ``beta`` given per state (required)."""
    if hyper.get("beta") is None:
        raise ValueError("beta must be given for ortd: the fixed emphasis of each state (scalar or (n_states,) "
                         "in [0, 1]; on a task, its beta)")
    return rtd_steps(hyper, B, gamma)


def check_options(settings: dict) -> None:
    """A combination of RTD settings ``RTDConfig`` refuses (e.g. ``grad='exact'`` with ``view='online'``)
    is one ``ValueError``."""
    RTDConfig(**{k: v for k, v in settings.items() if k in CONFIG_FIELDS and k not in ("alpha", "alpha_beta", "lam",
                                                                                  "beta", "omega0")})


def _accepts(inp):
    if inp.checkpoints is not None:
        return "it records per episode (checkpoints=None)"
    if inp.episodes is not None or needs_episodes(inp.hyper):
        return None
    return "the online view on a stream runs on the step path"


def _run(inp, learned: bool) -> LearnerOutput:
    """``rtd`` (``learned``) / ``ortd`` on an ``Episodes`` batch (every option, probes), ``rtd_stream`` on a stream."""
    h = {k: v for k, v in inp.hyper.items() if k in CONFIG_FIELDS}
    if inp.episodes is not None:
        inp = inp.selected()                                    # an Episodes batch: each learner row's own
        kw = dict(gamma=inp.gamma, probe=inp.probe, mdp=inp.mdp, on_divergence=inp.on_divergence)
        if learned:
            return rtd(inp.episodes, inp.features, inp.w0, beta_features=inp.hyper.get("beta_features"), **kw,
                       **{k: v for k, v in h.items() if k != "beta"})
        return ortd(inp.episodes, inp.features, inp.w0, **kw, **h)
    if not learned and h.get("beta") is None:
        ortd_steps(inp.hyper, 0, inp.gamma)                     # the one message for a missing beta
    stream = per_visit(inp.stream, inp.features)
    return rtd_stream(stream, rows=inp.rows, on_divergence=inp.on_divergence,
                      beta_features=inp.hyper.get("beta_features"), w0=inp.w0, **{**h, "gamma": inp.gamma})


def rtd_kernel(learned: bool) -> Kernel:
    """RTD's (``learned``) or O-RTD's whole-episode kernel: every option (the forward view, the exact
    gradient, the threshold, the reward-adjusted recursion), and on an ``Episodes`` batch the
    predictions along probe paths. It reads shared rows (``inp.rows``) of a stream in place."""
    return Kernel("whole episodes", _accepts, lambda inp: _run(inp, learned), rows=True)


def window_values(out: LearnerOutput, X, valid):
    """RTD's V^beta at the end of feature windows (Eq. (value) restarted at each window's first valid
    step, ``rvf_window_recursion``) with ``V = theta . x`` and ``beta = sigmoid(omega . x)`` of every
    checkpoint of ``out``: ``X (P, L, F)``, ``valid (P, L)``; returns ``(V^beta (B K, P), weight (B K, P))``."""
    from scipy.special import expit   # scipy.special takes 0.2 s to import: only CartPole's scoring needs it

    B, K, F = out.weights.shape
    P, L = valid.shape
    Xh = X.reshape(P * L, F)
    v = (Xh @ out.weights.reshape(B * K, F).T).reshape(P, L, B * K).transpose(2, 0, 1)
    beta = expit(Xh @ out.omegas.reshape(B * K, F).T).reshape(P, L, B * K).transpose(2, 0, 1)
    return rvf_window_recursion(v, beta, valid[None])


def rtd_allowed(learned: bool, keys=None) -> dict:
    """The allowed values of RTD's settings (``learned``: RTD, else O-RTD with its fixed ``beta``), for a
    registration; ``keys``: only those settings, in this order."""
    kinds = dict(alpha=Real(0.0).about("value step size"), lam=Real(0.0, 1.0).about("lambda of the target, 0: TD(0)"),
                 grad=Choice(*GRADS).about("gradient of V^beta"),
                 view=Optional(Choice(*VIEWS)).about("online backward view or offline forward view"),
                 bootstrap=Choice(*BOOTSTRAPS).about("bootstrap on V^beta or V"),
                 threshold=Real(0.0, 1.0).about("skip updates with eligibility below C"),
                 reward_adjust=Boolean().about("reward-adjusted recursion"))
    if learned:
        kinds.update(alpha_beta=Real(0.0).about("beta step size"), beta_reg=Real(0.0).about("beta regulariser"),
                     omega0=Real().about("initial omega (0: beta = 0.5)"),
                     beta_features=Optional(Table(("observation_type",))).about("features of beta"))
    else:
        kinds["beta"] = Optional(PerState(1.0, ("beta",))).about("the fixed emphasis")
    return kinds if keys is None else {k: kinds[k] for k in keys if k in kinds}
