"""R-PPO: PPO whose critic estimates the recurrent value function V^beta (paper, "Deep Reinforcement Learning").

The critic, and how each choice compares with the authors' public PPO code (docs/authors_code.md
gives the full account):

* two separate tanh MLPs of the same shape (64-64): the value net V(s) and the emphasis net beta(s),
  beta = sigmoid(linear output). The beta net is initialised as the authors' is: orthogonal with
  gain 1 on every layer, biases 0 (beta(s) about 0.5 at the start).
* V^beta online along the rollout, Eq. (value): V^beta_t = beta_t V_t + (1 - beta_t) V^beta_{t-1},
  reset V^beta_t = V_t at an episode start, the last V^beta of a rollout carried into the next one.
* GAE (lambda-returns G_t) from the plain V; advantages A_t = G_t - V^beta_t; the clipped value loss on
  V^beta, clipped around the rollout's (old) V^beta.
* In the update, V^beta_t of each minibatch index is recomputed with the current parameters over the
  window of the N steps t-N+1..t, starting from the stored (detached) V^beta_{t-N}; a reset inside the
  window cuts it, and at the start of the rollout the window starts from the carried V^beta.
  Gradients flow through the window into both nets by hand (truncated BPTT, Eq. (grad_rvf)).
* beta's parameters are their own Adam group ("beta", lr 3e-4 by default). The gradient-norm clip
  is ``clip="joint"`` by default: one clip at 0.5 over actor + V + beta together, as the authors'
  code does. Because beta's gradient is a tiny share of the joint norm, the joint clip scales it
  down with the rest. ``clip="separate"`` clips actor + V and beta each on its own norm (beta at
  ``beta_max_grad_norm``), so beta's gradient is never scaled by the others'.
* ``beta_lr_schedule`` says what the linear lr decay does to beta's rate: ``"main"`` (default, the
  authors': every group follows the main group's schedule, so beta's rate is then lr x fraction),
  ``"own"`` (beta_lr x fraction), ``"constant"`` (beta_lr throughout).
* advantage normalisation and the time-limit treatment are PPO's (``PPOConfig.adv_norm``,
  ``PPOConfig.truncation``), shared by both algorithms so that only the critic differs.
* advantages are computed as A^GAE_t + (V_t - V^beta_t), algebraically G_t - V^beta_t, so that with
  beta = 1 they are bit-identical to PPO's (tested).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.rvf import (rvf_online, rvf_window_backward, rvf_window_coefficients, rvf_window_forward, sigmoid,
                        window_indices)
from ..core.returns import gae
from .common import SettingError
from .losses import clipped_value_loss
from .nn import MLP, SQRT2, FlatParams, ParamLayout
from .optim import SCHEDULES, ParamGroup

# the recursion and its gradients are the RVF core's (rvf_tabular.core.rvf), re-exported here
__all__ = ["RecurrentCritic", "BETA_INIT_GAIN", "CLIPS", "MAX_BETA_SETTING", "check_rppo_args", "sigmoid", "rvf_online",
           "rvf_window_forward", "rvf_window_backward", "rvf_window_coefficients", "window_indices"]

BETA_INIT_GAIN = 1.0          # orthogonal gain of every beta layer (the authors' init)
CLIPS = ("joint", "separate")


# ---------------------------------------------------------------------------------- the critic
class RecurrentCritic:
    """R-PPO's critic: V(s), beta(s) and the recurrent value V^beta (see the module docstring).

    Implements the ``critics.Critic`` protocol. ``backprop_steps`` is N (the truncation window),
    ``beta_lr`` the beta group's Adam learning rate, ``clip`` "joint" or "separate" (with
    ``beta_max_grad_norm`` the beta group's own clip, used only when separate),
    ``beta_lr_schedule`` one of ``optim.SCHEDULES``.
    """

    def __init__(self, layout: ParamLayout, obs_dim: int, cfg, backprop_steps: int = 5,
                 beta_lr: float = 3e-4, clip: str = "joint", beta_max_grad_norm: float = 0.5,
                 beta_lr_schedule: str = "main"):
        check_rppo_args(backprop_steps, beta_lr, beta_max_grad_norm, clip, beta_lr_schedule)
        self.n = int(backprop_steps)
        self.beta_lr = float(beta_lr)
        self.clip = clip
        self.beta_max_grad_norm = float(beta_max_grad_norm)
        self.beta_lr_schedule = beta_lr_schedule
        self.v = MLP(layout, "critic", [obs_dim, *cfg.hidden, 1], group="main")
        self.beta = MLP(layout, "beta", [obs_dim, *cfg.hidden, 1], group="beta")
        self.vb_last = 0.0              # V^beta of the previous rollout's last step
        self._vb_ext = None             # [T+1]: V^beta_{-1}, V^beta_0..V^beta_{T-1} of the current rollout
        self._stats = {}

    @staticmethod
    def check_args(**kwargs) -> None:
        """``check_rppo_args`` of the constructor's keyword arguments (``critics.Critic.check_args``)."""
        check_rppo_args(**kwargs)

    def bind(self, params: FlatParams):
        self.v.bind(params)
        self.beta.bind(params)
        self._grad = params.grad

    def init(self, rng: np.random.Generator):
        self.v.init(rng, [SQRT2] * (self.v.n_layers - 1) + [1.0])
        self.beta.init(rng, [BETA_INIT_GAIN] * self.beta.n_layers, bias=0.0)

    @property
    def nets(self) -> list:
        return [self.v, self.beta]      # heads[:, 0] = V(s), heads[:, 1] = beta's logit

    def param_groups(self, params: FlatParams, cfg) -> list:
        own_clip = self.beta_max_grad_norm if self.clip == "separate" else None
        return [ParamGroup("beta", params.group_slices["beta"], self.beta_lr, own_clip,
                           schedule=self.beta_lr_schedule)]

    def targets(self, ro, cfg):
        """V^beta online (Eq. (value)); G = GAE(V) + V; A = G - V^beta; predictions = V^beta.

        Stores V^beta for the update's windows and carries its last value to the next rollout.
        """
        v = ro.heads[:, 0].astype(np.float64)
        beta = sigmoid(ro.heads[:, 1].astype(np.float64))
        vb = rvf_online(v, beta, ro.episode_start, self.vb_last)
        if not np.all(np.isfinite(vb)):
            raise FloatingPointError("non-finite V^beta in the rollout")
        adv = gae(ro.rewards, v, ro.next_heads[:, 0], ro.terminated, ro.truncated,
                  cfg.gamma, cfg.gae_lambda, cfg.truncation)
        self._vb_ext = np.concatenate([[self.vb_last], vb])
        self.vb_last = float(vb[-1])
        self._stats = {"beta_mean": float(beta.mean()), "beta_std": float(beta.std()),
                       "vbeta_minus_v_abs": float(np.abs(vb - v).mean())}
        return adv + (v - vb), adv + v, vb

    @staticmethod
    def window_loss(v, beta, start, active, vb_init, loss_fn):
        """The loss on V^beta_t of windows [n, B] (Eq. (value) truncated, ``rvf_window_forward``, from
        the detached ``vb_init``) and its gradient by Eq. (grad_rvf) (``rvf_window_backward``).

        ``loss_fn(V^beta_t) -> (L, dL/dV^beta_t)``. Returns (L, V^beta_t [B], dL/dV [n, B], dL/dlogit
        [n, B]), the logit being beta's pre-sigmoid output.
        """
        a, c = rvf_window_coefficients(beta, start, active)
        vb, prev = rvf_window_forward(v, a, c, vb_init)
        loss, g = loss_fn(vb)
        dv, dbeta = rvf_window_backward(g, v, a, c, beta, start, active, prev)
        return loss, vb, dv, dbeta * beta * (1.0 - beta)         # sigmoid' = beta (1 - beta)

    def window_loss_and_grads(self, obs, starts, vb_ext, idx, loss_fn, scale: float):
        """R-PPO's minibatch loss on V^beta_t recomputed over each index's window (truncated BPTT).

        ``window_loss`` with ``loss_fn`` (PPO's: ``clipped_value_loss`` around V^beta_old_t, to G_t)
        on V^beta_t from the stored V^beta_{t-N} (V^beta_{-1} before the rollout); writes scale *
        dL/dtheta and scale * dL/domega into the grad views. One forward / backward of each net over
        all N*B window states. Returns (L, V^beta_t).
        """
        n, B = self.n, idx.shape[0]
        K, active = window_indices(idx, n)
        x = obs[K.reshape(-1)]                               # [n*B, obs_dim], block j = window step j
        split = (n - 1) * B                                  # the last block is the minibatch itself
        # V runs separately on the earlier steps and on the minibatch, so that its products on the
        # minibatch have exactly PPO's shapes: with beta = 1 the update is then PPO's bit for bit
        vout_c, vhs_c = self.v.forward(x[split:])
        if n > 1:
            vout_p, vhs_p = self.v.forward(x[:split])
            v = np.concatenate([vout_p[:, 0], vout_c[:, 0]]).reshape(n, B)
        else:
            v = vout_c[:, 0].reshape(1, B)
        bout, bhs = self.beta.forward(x)
        beta = sigmoid(bout[:, 0]).reshape(n, B)
        start = starts[K]
        k0 = np.maximum(idx - (n - 1), 0)
        vb_init = vb_ext[k0].astype(v.dtype)                 # stored V^beta_{k0-1}, detached
        loss, vb, dv, dlogit = self.window_loss(v, beta, start, active, vb_init, loss_fn)
        self.beta.backward(bhs, dlogit.reshape(-1, 1), scale=scale)
        gv = self._grad[self.v.slice]
        if n > 1:
            self.v.backward(vhs_p, dv[:-1].reshape(-1, 1), scale=scale)
            g_prev = gv.copy()
        self.v.backward(vhs_c, dv[-1].reshape(-1, 1), scale=scale)
        if n > 1:
            gv += g_prev
        return loss, vb

    def value_loss_and_grad(self, ro, idx, obs_mb, ret_mb, pred_old_mb, cfg, scale: float):
        """L^V of the minibatch on V^beta (``window_loss_and_grads``); grads into V and beta."""
        vb_ext = self._vb_ext
        if vb_ext is None or vb_ext.shape[0] != ro.obs.shape[0] + 1:
            raise RuntimeError("RecurrentCritic.targets must run on this rollout before the update")
        clipped = lambda vb: clipped_value_loss(vb, pred_old_mb, ret_mb, cfg.clip_coef, cfg.clip_vloss)  # noqa: E731
        loss, _ = self.window_loss_and_grads(ro.obs, ro.episode_start, vb_ext, np.asarray(idx), clipped, scale)
        return loss

    def stream_loss_and_grad(self, obs, starts, carry, loss_fn, scale: float):
        """R-A2C's loss on V^beta at every state of T steps of N streams (``window_loss``).

        V and beta run once over all M = T N states (``obs`` [M, D], time-major: element t N + e);
        V^beta online along each stream (Eq. (value), ``rvf_online``) from ``carry`` [N] (V^beta before
        the rollout, detached) gives each window's start; the window gradients are summed per state
        and backpropagated through V and beta once. Returns (L, V^beta [M], stats with "vb_last" [N],
        the V^beta to carry).
        """
        T, N = starts.shape
        M, n = T * N, min(self.n, T)
        dt = obs.dtype
        vout, vhs = self.v.forward(obs)
        bout, bhs = self.beta.forward(obs)
        v, beta = vout[:, 0], sigmoid(bout[:, 0])
        vb_online = rvf_online(v.reshape(T, N).T.astype(np.float64), beta.reshape(T, N).T.astype(np.float64),
                               starts.T, carry).T                       # [T, N]
        vb_ext = np.concatenate([np.asarray(carry, np.float64)[None], vb_online])   # [T+1, N]
        t_idx, e_idx = np.repeat(np.arange(T), N), np.tile(np.arange(N), T)
        Kt, active = window_indices(t_idx, n)                           # [n, M] rollout steps of each window
        Kf = Kt * N + e_idx[None, :]
        vb_init = vb_ext[np.maximum(t_idx - (n - 1), 0), e_idx].astype(dt)
        loss, vb, dvw, dlw = self.window_loss(v[Kf], beta[Kf], starts.reshape(M)[Kf], active, vb_init, loss_fn)
        dv, dlogit = np.zeros(M, dt), np.zeros(M, dt)
        np.add.at(dv, Kf.ravel(), dvw.ravel())
        np.add.at(dlogit, Kf.ravel(), dlw.ravel())
        self.v.backward(vhs, dv[:, None], scale=scale)
        self.beta.backward(bhs, dlogit[:, None], scale=scale)
        stats = {"beta_mean": float(beta.mean()), "beta_std": float(beta.std()),
                 "vbeta_minus_v_abs": float(np.abs(vb - v).mean()), "vb_last": vb_online[-1].copy()}
        return loss, vb, stats

    def iteration_stats(self) -> dict:
        """Mean and standard deviation of beta over the rollout (and mean |V^beta - V|)."""
        return dict(self._stats)

    def state(self) -> dict:
        return {"vb_last": self.vb_last}

    def load(self, d: dict) -> None:
        self.vb_last = float(d.get("vb_last", 0.0))

    def config(self) -> dict:
        """The constructor's keyword arguments (recorded in the run signature; restore_agent uses them)."""
        return {"backprop_steps": self.n, "beta_lr": self.beta_lr, "clip": self.clip,
                "beta_max_grad_norm": self.beta_max_grad_norm, "beta_lr_schedule": self.beta_lr_schedule}


MAX_BACKPROP_STEPS = 1000


MAX_BETA_SETTING = 1e3      # the largest beta learning rate or beta gradient clip a run may have


def check_rppo_args(backprop_steps, beta_lr, beta_max_grad_norm=0.5, clip="joint",
                    beta_lr_schedule="main") -> None:
    """``common.SettingError`` (a ValueError, one line naming the argument) unless 1 <= N <= 1000,
    the beta lr and the beta clip are finite numbers in (0, 1000], ``clip`` in CLIPS and
    ``beta_lr_schedule`` in optim.SCHEDULES: the one check of R-PPO's settings (the constructor's,
    the command line's and ``mujoco_reproduce``'s, through ``RecurrentCritic.check_args``)."""
    if (isinstance(backprop_steps, bool) or not isinstance(backprop_steps, (int, np.integer))
            or not 1 <= backprop_steps <= MAX_BACKPROP_STEPS):
        raise SettingError("backprop_steps", f"must be an integer in [1, {MAX_BACKPROP_STEPS}], got {backprop_steps!r}")
    for name, val in (("beta_lr", beta_lr), ("beta_max_grad_norm", beta_max_grad_norm)):
        if not (isinstance(val, (int, float, np.floating)) and not isinstance(val, bool) and math.isfinite(val)
                and 0 < val <= MAX_BETA_SETTING):
            raise SettingError(name, f"must be a finite number in (0, {MAX_BETA_SETTING:g}], got {val!r}")
    if clip not in CLIPS:
        raise SettingError("clip", f"must be one of {CLIPS}, got {clip!r}")
    if beta_lr_schedule not in SCHEDULES:
        raise SettingError("beta_lr_schedule", f"must be one of {SCHEDULES}, got {beta_lr_schedule!r}")
