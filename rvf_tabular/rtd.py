"""Recurrent Value Functions and Recurrent TD (paper, section "Recurrent Value Functions (RVFs)").

The recurrent value of the step ``t`` of a trajectory is (Eq. (value))

    V^beta(s_t) = beta(s_t) V(s_t) + (1 - beta(s_t)) V^beta(s_{t-1}),   V^beta(s_0) = V(s_0),

with a linear value ``V(s) = theta . x(s)`` (tabular: one-hot of the observation) and an emphasis
``beta(s) = sigmoid(omega . x_beta(s))`` (tabular: one omega per observation), or a fixed ``beta`` per
observation (O-RTD). ``V^beta(s_0) = V(s_0)`` is implemented as ``beta_0 := 1`` at every episode start.

Pure functions over arrays (time last, batch first), each naming its equation:

* ``rvf_values``            Eq. (value), along whole trajectories;
* ``rvf_weights``           the eligibilities ``c_{t,k} = beta_{t-k} prod_{j<k} (1 - beta_{t-j})`` of the
                            convergence section: ``V^beta(s_t) = sum_k c_{t,k} V(s_{t-k})``;
* ``rvf_trace_step``        Eq. (trace), ``e_t = beta_t x_t + (1 - beta_t) e_{t-1}``;
* ``omega_trace_step``      the matching trace of ``d V^beta(s_t) / d omega``;
* ``omega_local_gradient``  appendix "Derivation of beta update rule";
* ``rvf_backward``          Eq. (grad_rvf), backpropagation through an episode;
* ``rtd_td_error``          the TD error on the RVF, TD(0) or lambda backward view.

Learners (``rtd``, ``ortd``), all seeds in lock-step with per-row step sizes, return a
``LearnerOutput`` whose ``weights`` are theta (so ``evaluate``'s ``values`` are the plain ``V``) and
whose ``extras`` hold omega, beta and ``V^beta`` along trajectories and probe paths.

Bootstrapping. ``bootstrap="vbeta"`` (default) bootstraps the targets on ``V^beta(s_{t+1})``;
``bootstrap="v"`` on the plain ``V(s_{t+1})`` as in the convergence section. The aliased Y-chain needs
``"vbeta"``: the plain value of the aliased observation is the average of the two branches (about
0) and, with beta -> 0 on that observation, it receives almost no update, so a target that bootstraps
on it is biased towards 0 for the state before it; the recurrent value ``V^beta`` of the aliased
state carries the branch from the earlier states and is the quantity being learned.
"""
from __future__ import annotations

import numpy as np

from .errors import DivergenceMonitor
from .returns import lambda_returns
from .sampling import Episodes
from .td import LearnerOutput, _dot, _setup, check_rate

__all__ = ["sigmoid", "rvf_values", "rvf_weights", "rvf_trace_step", "omega_trace_step",
           "omega_local_gradient", "rvf_backward", "rtd_td_error", "rtd", "ortd",
           "GRADS", "VIEWS", "BOOTSTRAPS"]

GRADS = ("trace", "exact")
VIEWS = ("online", "offline")
BOOTSTRAPS = ("vbeta", "v")


# ---- pure functions -------------------------------------------------------------------------------
def sigmoid(x):
    """``1 / (1 + exp(-x))``, computed without overflow; ``sigmoid(x) == 1.0`` exactly for ``x >= 37``."""
    x = np.asarray(x, dtype=np.float64)
    ex = np.exp(-np.abs(x))
    return np.where(x >= 0, 1.0 / (1.0 + ex), ex / (1.0 + ex))


def rvf_values(v_t, beta_t, r_t=None):
    """Eq. (value) along trajectories: ``V^beta_t = beta_t v_t + (1 - beta_t) (V^beta_{t-1} - r_{t-1})``.

    ``v_t``, ``beta_t``: ``(..., T)`` plain values and emphases along the trajectory; ``V^beta_0 = v_0``
    whatever ``beta_0`` (the episode start). ``r_t`` (optional, ``(..., T)``) turns on the
    reward-adjusted recursion of the discussion section, ``r_{t-1}`` being the reward received on the
    transition into ``s_t``; without it ``r = 0``.
    """
    v_t, beta_t = np.broadcast_arrays(np.asarray(v_t, dtype=np.float64), np.asarray(beta_t, dtype=np.float64))
    out = np.empty_like(v_t)
    out[..., 0] = v_t[..., 0]
    for t in range(1, v_t.shape[-1]):
        prev = out[..., t - 1] if r_t is None else out[..., t - 1] - r_t[..., t - 1]
        out[..., t] = beta_t[..., t] * v_t[..., t] + (1.0 - beta_t[..., t]) * prev
    return out


def rvf_weights(beta_t):
    """Eligibilities ``c[..., t, j] = beta_j prod_{i=j+1}^{t} (1 - beta_i)`` for ``j <= t`` (0 above),

    with ``beta_0 := 1``; in the convergence section's notation ``c_{t,k} = c[t, t - k]``. Then
    ``V^beta_t = sum_j c[t, j] v_j`` (Eq. (value) unrolled): each row is a convex combination
    (non-negative, summing to 1) of the values along the trajectory.
    """
    beta_t = np.asarray(beta_t, dtype=np.float64).copy()
    beta_t[..., 0] = 1.0
    T = beta_t.shape[-1]
    c = np.zeros(beta_t.shape + (T,))
    c[..., 0, 0] = 1.0
    for t in range(1, T):
        c[..., t, :] = (1.0 - beta_t[..., t, None]) * c[..., t - 1, :]
        c[..., t, t] = beta_t[..., t]
    return c


def rvf_trace_step(e, x, beta):
    """Eq. (trace): ``e_t = beta_t grad_theta V(s_t) + (1 - beta_t) e_{t-1}`` (linear V: ``grad = x_t``).

    ``e (B, F)``, ``x (B, F)``, ``beta (B,)``. With ``beta_0 = 1`` the trace restarts each episode.
    """
    return beta[:, None] * x + (1.0 - beta[:, None]) * e


def omega_trace_step(e_omega, x_beta, beta, v, vbeta_prev):
    """The omega trace: ``d V^beta_t/d omega = beta_t (1 - beta_t) (V(s_t) - V^beta_{t-1}) x_beta(s_t)
    + (1 - beta_t) d V^beta_{t-1}/d omega`` (Eq. (grad_rvf) for omega, beta = sigmoid(omega . x_beta)).

    ``vbeta_prev`` is the previous recurrent value as it enters Eq. (value) (minus the reward when the
    reward-adjusted recursion is on). Its first term is ``omega_local_gradient``.
    """
    return omega_local_gradient(beta, v, vbeta_prev)[:, None] * x_beta + (1.0 - beta[:, None]) * e_omega


def omega_local_gradient(beta, v, vbeta_prev):
    """Appendix "Derivation of beta update rule": ``d V^beta(s_t) / d omega_{s_t} = beta (1 - beta)
    (V(s_t) - V^beta(s_{t-1}))`` (tabular). A semi-gradient step on ``1/2 (target - V^beta)^2`` moves
    ``omega_{s_t}`` by ``alpha_beta (target - V^beta(s_t))`` times this: the paper's table of four cases
    (beta up iff the target and ``V(s_t)`` lie on the same side of ``V^beta(s_t)``, ``V^beta(s_{t-1})``).
    """
    return beta * (1.0 - beta) * (v - vbeta_prev)


def rvf_backward(g_vbeta, v_t, beta_t, vbeta_t, r_t=None):
    """Eq. (grad_rvf) by backpropagation through the episode.

    Given ``g_vbeta[..., t] = dL/dV^beta_t`` (the direct part, e.g. ``-(target_t - V^beta_t)``) for a loss
    ``L``, returns ``(g_v, g_beta)``: ``dL/dv_t`` and ``dL/dbeta_t`` along the trajectory, from the
    backward recursion ``G_t = g_vbeta_t + (1 - beta_{t+1}) G_{t+1}``,
    ``dL/dv_t = beta_t G_t``, ``dL/dbeta_t = G_t (v_t - (V^beta_{t-1} - r_{t-1}))`` (0 at ``t = 0``,
    where ``beta_0 := 1``). Chain to parameters: ``grad_theta = sum_t g_v_t x_t``,
    ``grad_omega = sum_t g_beta_t beta_t (1 - beta_t) x_beta_t``.
    """
    g_vbeta = np.asarray(g_vbeta, dtype=np.float64)
    beta_t = np.asarray(beta_t, dtype=np.float64).copy()
    beta_t[..., 0] = 1.0
    T = g_vbeta.shape[-1]
    G = np.empty_like(g_vbeta)
    acc = np.zeros(g_vbeta.shape[:-1])
    for t in range(T - 1, -1, -1):
        acc = g_vbeta[..., t] + (acc * (1.0 - beta_t[..., t + 1]) if t + 1 < T else 0.0)
        G[..., t] = acc
    prev = np.zeros_like(vbeta_t)
    prev[..., 1:] = vbeta_t[..., :-1] if r_t is None else vbeta_t[..., :-1] - r_t[..., :-1]
    g_beta = G * (v_t - prev)
    g_beta[..., 0] = 0.0
    return beta_t * G, g_beta


def rtd_td_error(r, discount, v_next, vbeta_next, vbeta, lam, bootstrap="vbeta"):
    """TD error on the RVF. ``bootstrap="vbeta"``: ``delta = r + discount V^beta(s_{t+1}) - V^beta(s_t)``;
    ``"v"``: ``delta = r + discount (V(s_{t+1}) + lambda (V^beta(s_{t+1}) - V(s_{t+1}))) - V^beta(s_t)``.

    The second is the backward-view error whose discounted sum ``sum_k (gamma lambda)^k delta_{t+k}``
    equals ``G^lambda_t - V^beta(s_t)`` for the lambda-return that bootstraps on ``V``; for
    ``lambda = 0`` it is ``r + discount V(s_{t+1}) - V^beta(s_t)`` (the convergence section's error).
    """
    if bootstrap == "vbeta":
        return r + discount * vbeta_next - vbeta
    return r + discount * (v_next + lam * (vbeta_next - v_next)) - vbeta


# ---- validation helpers ---------------------------------------------------------------------------
def _check_choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")


def _check_beta_array(beta, n_obs):
    arr = np.asarray(beta, dtype=np.float64)
    if arr.shape != (n_obs,):
        raise ValueError(f"beta must have shape (n_obs,) = ({n_obs},), one value per observation, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0) or np.any(arr > 1.0):
        raise ValueError(f"beta must hold values in [0, 1], got {arr.tolist()}")
    return arr


def _check_probe(probe, n_states):
    p = np.asarray(probe)
    if p.ndim != 2 or p.shape[1] < 1 or not np.issubdtype(p.dtype, np.integer):
        raise ValueError(f"probe must be an integer array (paths, length) of state indices, got {p.dtype} {p.shape}")
    if p.min() < 0 or p.max() >= n_states:
        raise ValueError(f"probe states must be in [0, {n_states}), got range [{p.min()}, {p.max()}]")
    return p.astype(np.int64)


def _scalar(name, value, lo, hi=None):
    v = float(value)
    if not np.isfinite(v) or v < lo or (hi is not None and v > hi):
        allowed = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValueError(f"{name} must be in {allowed}, got {value!r}")
    return v


# ---- learners ---------------------------------------------------------------------------------------
def rtd(episodes: Episodes, phi, w0=0.0, *, alpha, lam, gamma, alpha_beta=1.0, beta=None, omega0=0.0,
        beta_features=None, grad="trace", view=None, bootstrap="vbeta", threshold=0.0, beta_reg=0.0,
        reward_adjust=False, probe=None, mdp=None, on_divergence="raise", method_name=None) -> LearnerOutput:
    """Recurrent TD (Algorithm 1) with a learned emphasis ``beta = sigmoid(omega . x_beta)``, or O-RTD.

    theta <- theta + alpha delta_t grad_theta V^beta(s_t);  omega <- omega + alpha_beta delta_t grad_omega V^beta(s_t).

    Args:
        episodes, phi, w0: the episode batch, ``(n_states + 1, F)`` features of V (zero last row) and
            the initial theta (scalar or ``(F,)``).
        alpha, alpha_beta: step sizes of theta and omega (scalar or one per row, >= 0).
        lam: the target. ``lam = 0``: TD(0), ``r + gamma V^beta(s_{t+1})``; ``lam > 0``: the
            lambda-return (RTD(lambda)). Scalar or per row, in [0, 1].
        gamma: the discount (``evaluate`` passes the MDP's).
        beta: ``None`` to learn omega; an ``(n_obs,)`` array in [0, 1] fixes beta per observation and
            omega is not learned (O-RTD; see ``ortd``).
        omega0, beta_features: initial omega (scalar or ``(F_beta,)``; 0 gives beta = 0.5) and the
            ``(n_states + 1, F_beta)`` features of beta (default ``phi``: per-observation omega).
        grad: ``"trace"``, the eligibility trace of Eq. (trace) for theta and ``omega_trace_step``
            for omega, updated as the episode runs; ``"exact"``, Eq. (grad_rvf) by backpropagation
            through the episode with the episode's starting parameters, one update at episode end.
        view: for ``grad="trace"``: ``"online"`` (default), an update every step; the lambda target
            uses a gamma*lambda trace of the beta-traces (backward view). ``"offline"``: the forward
            view; at episode end, the lambda-returns are computed with the episode's starting
            parameters and the updates applied for t = 0..T-1 in order (as ``td.lambda_return``).
            ``grad="exact"`` is always offline.
        bootstrap: ``"vbeta"`` or ``"v"``: what the targets bootstrap on (module docstring).
        threshold: ``C`` in [0, 1]: the update of theta from step t to the state ``s_{t-k}`` is skipped
            when its eligibility ``c_{t,k} < C`` (convergence section); 0 keeps every update.
        beta_reg: coefficient ``kappa >= 0`` of the appendix's regulariser ``kappa beta(s_t)`` added to the
            loss (pushes beta down); 0 by default.
        reward_adjust: use ``V^beta_t = beta V_t + (1 - beta)(V^beta_{t-1} - r_{t-1})`` (discussion,
            "Adjusting for the reward"); off by default.
        probe: optional ``(P, L)`` state paths from an episode start; the extras then hold
            ``probe_vbeta (B, E + 1, P, L)``: V^beta along each path with the parameters before the
            first episode and after each episode. Fixed beta needs ``mdp`` (its observation map).
        on_divergence: ``"raise"`` or ``"mark"`` (``DivergenceMonitor``).
        method_name: the name used in divergence reports (default ``"rtd"``, or ``"ortd"`` with a fixed beta).

    Returns ``LearnerOutput(weights = theta (B, E + 1, F), diverged_at, extras)``; extras:
    ``omega (B, E + 1, F_beta)`` (learned beta only), ``beta_states (B, E + 1, n_states)``,
    ``beta_obs (B, E + 1, n_obs)`` (when ``mdp`` is given), ``vbeta (B, E, T)`` (V^beta along each
    episode with the parameters after it; 0 on padded steps, see ``episodes.mask``) and ``probe_vbeta``.
    """
    name = method_name or ("ortd" if beta is not None else "rtd")
    _check_choice("grad", grad, GRADS)
    if view is None:
        view = "offline" if grad == "exact" else "online"
    _check_choice("view", view, VIEWS)
    if grad == "exact" and view == "online":
        raise ValueError("view must be 'offline' with grad='exact' (backpropagation through the episode "
                         "updates at its end), got view='online'")
    _check_choice("bootstrap", bootstrap, BOOTSTRAPS)
    C = _scalar("threshold", threshold, 0.0, 1.0)
    kappa = _scalar("beta_reg", beta_reg, 0.0)
    gamma = _scalar("gamma", gamma, 0.0, 1.0)
    if not isinstance(reward_adjust, (bool, np.bool_)):
        raise ValueError(f"reward_adjust must be True or False, got {reward_adjust!r}")
    phi, theta, alpha, lam, W = _setup(episodes, phi, w0, alpha, lam)
    B, E, T = episodes.shape
    n = episodes.n_states
    learn = beta is None
    if learn:
        xb_table = phi if beta_features is None else np.asarray(beta_features, dtype=np.float64)
        if xb_table.ndim != 2 or xb_table.shape[0] != n + 1:
            raise ValueError(f"beta_features must have shape (n_states + 1, F_beta) = ({n + 1}, F_beta), "
                             f"got {xb_table.shape}")
        omega = np.asarray(omega0, dtype=np.float64)
        if omega.ndim > 1 or (omega.ndim == 1 and omega.shape != (xb_table.shape[1],)) or not np.all(np.isfinite(omega)):
            raise ValueError(f"omega0 must be a finite scalar or have shape ({xb_table.shape[1]},), got {omega0!r}")
        omega = np.broadcast_to(omega, (B, xb_table.shape[1])).copy()
        alpha_b = check_rate("alpha_beta", alpha_beta, B)
        Om = np.empty((B, E + 1, omega.shape[1]))
        Om[:, 0] = omega
    else:
        if beta_features is not None:
            raise ValueError("beta_features only applies to a learned beta; got a fixed beta as well")
        beta_tab = np.append(_check_beta_array(beta, episodes.n_obs), 1.0)  # index n_obs: terminal pad
        xb_table = np.zeros((n + 1, 1))
        omega = np.zeros((B, 1))
        alpha_b = np.zeros(B)
    obs_map = None if mdp is None else np.asarray(mdp.obs)
    if probe is not None:
        probe = _check_probe(probe, n)
        if not learn and obs_map is None:
            raise ValueError("probe with a fixed beta needs mdp= (the observation of each probe state)")
    decay = gamma * lam
    adjust = bool(reward_adjust)
    monitor = DivergenceMonitor(name, B, on_divergence)
    vbeta_hist = np.zeros((B, E, T))
    extras_probe = None if probe is None else np.empty((B, E + 1) + probe.shape)

    def betas(om, xb, ob):
        """beta along steps: (B, K) from xb (B, K, F_beta) or the fixed table at observations ob (B, K)."""
        if learn:
            return sigmoid(np.einsum("bkf,bf->bk", xb, om))
        return beta_tab[ob]

    def trajectory_vbeta(th, om, X, XB, Ob, R):
        """Eq. (value) along (B, K) trajectories with fixed parameters."""
        v = np.einsum("bkf,bf->bk", X, th)
        bt = betas(om, XB, Ob)
        return v, bt, rvf_values(v, bt, R if adjust else None)

    def record_probe(k, th, om):
        if probe is None:
            return
        P, L = probe.shape
        X = np.broadcast_to(phi[probe], (B, P, L, phi.shape[1]))
        v = np.einsum("bplf,bf->bpl", X, th)
        if learn:
            bt = sigmoid(np.einsum("plf,bf->bpl", xb_table[probe], om))
        else:
            bt = np.broadcast_to(beta_tab[obs_map[probe]], (B, P, L))
        # Probe paths carry no rewards: the reward-adjusted recursion subtracts 0 along them unless the
        # path's rewards are known; the Y-chain's non-terminal rewards are 0, so this is exact there.
        extras_probe[:, k] = rvf_values(v, bt)

    record_probe(0, theta, omega)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(E):
            X = phi[episodes.states[:, e]]                       # (B, T + 1, F)
            XB = xb_table[episodes.states[:, e]]                 # (B, T + 1, F_beta)
            Ob = episodes.observations[:, e]                     # (B, T + 1)
            R, D, M = episodes.rewards[:, e], episodes.discounts[:, e], episodes.mask[:, e]
            M_live = M & monitor.alive[:, None]              # a diverged row is frozen
            L = int(episodes.lengths[:, e].max())
            if grad == "exact":
                theta, omega = _exact_episode(theta, omega, X, XB, Ob, R, D, M_live, L, alpha, alpha_b, lam,
                                              bootstrap, C, kappa, adjust, learn, betas)
            else:
                G = None
                if view == "offline":
                    v_s, _, vb_s = trajectory_vbeta(theta, omega, X, XB, Ob, R)
                    boot = vb_s if bootstrap == "vbeta" else v_s
                    G = lambda_returns(R, D, boot[:, 1:], lam.reshape(-1, 1))
                theta, omega = _trace_episode(theta, omega, X, XB, Ob, R, D, M_live, L, G, alpha, alpha_b, lam,
                                              decay, bootstrap, C, kappa, adjust, learn, betas)
            # One check over (theta, omega): a diverged row gets both back from before the episode.
            state = np.concatenate([theta, omega], axis=1)
            monitor.check(e, state, np.concatenate([W[:, e], Om[:, e] if learn else omega], axis=1))
            theta, omega = state[:, : theta.shape[1]], state[:, theta.shape[1]:]
            W[:, e + 1] = theta
            if learn:
                Om[:, e + 1] = omega
            _, _, vb_post = trajectory_vbeta(theta, omega, X, XB, Ob, R)
            vbeta_hist[:, e] = np.where(M, vb_post[:, :T], 0.0)
            record_probe(e + 1, theta, omega)

    extras = {"vbeta": vbeta_hist}
    if learn:
        extras["omega"] = Om
        extras["beta_states"] = sigmoid(np.einsum("sf,bkf->bks", xb_table[:n], Om))
    else:
        extras["beta_states"] = np.broadcast_to(beta_tab[obs_map] if obs_map is not None else np.full(n, np.nan),
                                                (B, E + 1, n)).copy()
    if obs_map is not None:
        first_state = np.array([np.flatnonzero(obs_map == o)[0] if np.any(obs_map == o) else 0
                                for o in range(episodes.n_obs)])
        extras["beta_obs"] = extras["beta_states"][:, :, first_state]
    if probe is not None:
        extras["probe_vbeta"] = extras_probe
    return LearnerOutput(W, monitor.diverged_at, extras)


def _thresholded_trace(elig, X, t, C):
    """``sum_{j<=t} c_{t,t-j} [c_{t,t-j} >= C] x_j``: Eq. (trace) with the updates below ``C`` skipped."""
    c = elig[:, : t + 1]
    return np.einsum("bj,bjf->bf", np.where(c >= C, c, 0.0), X[:, : t + 1])


def _trace_episode(theta, omega, X, XB, Ob, R, D, M, L, G, alpha, alpha_b, lam, decay, bootstrap, C, kappa,
                   adjust, learn, betas):
    """One episode of Algorithm 1 with the traces of Eq. (trace); ``G`` given: forward view."""
    B = theta.shape[0]
    e_th = np.zeros_like(theta)
    e_om = np.zeros_like(omega)
    z_th, z_om = np.zeros_like(theta), np.zeros_like(omega)
    vb_prev = np.zeros(B)
    elig = np.zeros((B, L)) if C > 0.0 else None
    for t in range(L):
        active = M[:, t]
        bt = np.ones(B) if t == 0 else betas(omega, XB[:, t:t + 1], Ob[:, t:t + 1])[:, 0]
        v = _dot(theta, X[:, t])
        prev = vb_prev - R[:, t - 1] if (adjust and t > 0) else vb_prev
        vb = bt * v + (1.0 - bt) * prev                      # Eq. (value)
        e_th = rvf_trace_step(e_th, X[:, t], bt)             # Eq. (trace)
        if elig is not None:
            elig[:, :t] *= (1.0 - bt)[:, None]
            elig[:, t] = bt
            grad_th = _thresholded_trace(elig, X, t, C)
        else:
            grad_th = e_th
        if learn:
            e_om = omega_trace_step(e_om, XB[:, t], bt, v, prev)
        if G is None:                                         # online: backward view of the target
            z_th = decay[:, None] * z_th + grad_th
            z_om = decay[:, None] * z_om + e_om
            b1 = betas(omega, XB[:, t + 1:t + 2], Ob[:, t + 1:t + 2])[:, 0]
            v1 = _dot(theta, X[:, t + 1])
            prev1 = vb - R[:, t] if adjust else vb
            vb1 = b1 * v1 + (1.0 - b1) * prev1
            delta = rtd_td_error(R[:, t], D[:, t], v1, vb1, vb, lam, bootstrap)
        else:                                                 # offline: forward view, lambda-return
            z_th, z_om = grad_th, e_om
            delta = G[:, t] - vb
        theta = theta + (alpha * np.where(active, delta, 0.0))[:, None] * z_th
        if learn:
            step = alpha_b * np.where(active, delta, 0.0)
            omega = omega + step[:, None] * z_om
            if kappa > 0.0 and t > 0:
                reg = alpha_b * kappa * np.where(active, bt * (1.0 - bt), 0.0)
                omega = omega - reg[:, None] * XB[:, t]
        vb_prev = vb
    return theta, omega


def _exact_episode(theta, omega, X, XB, Ob, R, D, M, L, alpha, alpha_b, lam, bootstrap, C, kappa, adjust,
                   learn, betas):
    """One episode of RTD with Eq. (grad_rvf): forward pass and lambda-returns with the episode's starting
    parameters, backpropagation through the episode of ``1/2 sum_t (G_t - V^beta_t)^2 (+ kappa sum_t
    beta_t)``, one semi-gradient step (targets held fixed)."""
    X, XB, Ob, R, D, M = X[:, : L + 1], XB[:, : L + 1], Ob[:, : L + 1], R[:, :L], D[:, :L], M[:, :L]
    v = np.einsum("bkf,bf->bk", X, theta)
    bt = betas(omega, XB, Ob)
    bt[:, 0] = 1.0
    vb = rvf_values(v, bt, R if adjust else None)
    boot = vb if bootstrap == "vbeta" else v
    G = lambda_returns(R, D, boot[:, 1:], lam.reshape(-1, 1))
    g_direct = np.where(M, -(G - vb[:, :L]), 0.0)
    g_v, g_b = rvf_backward(g_direct, v[:, :L], bt[:, :L], vb[:, :L], R if adjust else None)
    if C > 0.0:
        c = rvf_weights(bt[:, :L])                           # (B, L, L)
        c = np.where(c >= C, c, 0.0)
        grad_th = np.einsum("bt,btj,bjf->bf", g_direct, c, X[:, :L])
    else:
        grad_th = np.einsum("bt,btf->bf", g_v, X[:, :L])
    theta = theta - alpha[:, None] * grad_th
    if learn:
        dsig = bt[:, :L] * (1.0 - bt[:, :L])
        g_om = g_b * dsig
        if kappa > 0.0:
            g_om = g_om + kappa * np.where(M, dsig, 0.0) * (np.arange(L) > 0)
        omega = omega - alpha_b[:, None] * np.einsum("bt,btf->bf", g_om, XB[:, :L])
    return theta, omega


def ortd(episodes: Episodes, phi, w0=0.0, *, beta, alpha, lam, gamma, grad="trace", view=None,
         bootstrap="vbeta", threshold=0.0, reward_adjust=False, probe=None, mdp=None,
         on_divergence="raise") -> LearnerOutput:
    """O-RTD: RTD with beta fixed per observation (``beta``: ``(n_obs,)`` in [0, 1]); omega not learned.

    The Y-chain's "optimal" beta is ``envs.Y_CHAIN_ORTD_BETA``. Same options as ``rtd``.
    """
    if beta is None:
        raise ValueError("beta must be an (n_obs,) array of fixed emphases in [0, 1] for ortd, got None")
    return rtd(episodes, phi, w0, alpha=alpha, lam=lam, gamma=gamma, beta=beta, grad=grad, view=view,
               bootstrap=bootstrap, threshold=threshold, reward_adjust=reward_adjust, probe=probe, mdp=mdp,
               on_divergence=on_divergence, method_name="ortd")
