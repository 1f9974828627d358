"""A2C and R-A2C for continuous control in NumPy: the paper's A2C comparison ("R-A2C").

A2C as in pytorch-a2c-ppo-acktr, the code the RVF authors built on (Mnih et al. 2016, synchronous):
16 envs stepped in turn (``rollout.EnvRunner``: shared observation normaliser, reward scaling by the
std of each env's discounted return), 5 steps per env per update (80 transitions), returns
bootstrapped from V after 5 steps, one gradient step per rollout on

    L = -mean_i A_i log pi(a_i | s_i) + c_v mean_i (R_i - V(s_i))^2 - c_e H[pi],   A_i = R_i - V(s_i) (held fixed),

(note the value loss has no 1/2, as in that code), the gradient clipped to norm 0.5 over all
parameters, RMSprop (lr 1e-4, the paper's best of {1e-5, 1e-4, 1e-3, 1e-2}; alpha 0.99, eps 1e-5).
Networks: ``ppo.GaussianActor`` and ``critics.MLPCritic`` (separate 64-64 tanh MLPs, state-independent
log std). Entropy coefficient 0 by default (``A2CConfig.ent_coef``; pytorch-a2c-ppo-acktr's default is
0.01, our PPO and the authors' MuJoCo runs use 0). Time-limit truncations as PPOConfig.truncation
(default "cut": the truncated step's return is its own value, the authors' proper time limits).

R-A2C replaces the critic's estimate by the recurrent value function V^beta (Eq. (value)), computed
online along each env's stream and reset at episode starts:

    V^beta_t = beta(s_t) V(s_t) + (1 - beta(s_t)) V^beta_{t-1},   V^beta_t = V(s_t) at an episode start,

beta a separate 64-64 tanh MLP with a sigmoid output (``rppo.RecurrentCritic``'s networks and init).
The target is the same 5-step return R_t (bootstrapped from the plain V, as R-PPO's GAE), the
advantage R_t - V^beta_t, and the value loss mean (R_t - V^beta_t)^2 differentiated through the
recursion over the window of the last ``backprop_steps`` (5) steps of the rollout, starting from the
stored (detached) V^beta before the window (the previous rollout's last V^beta at the rollout start):
Eq. (grad_rvf), truncated. Both critics are used through the ``critics.Critic`` protocol
(``stream_loss_and_grad``, with the loss ``losses.squared_error_loss`` passed in); R-PPO's critic
computes the window (``rppo.RecurrentCritic.window_loss``, Eq. (value) from ``rvf_tabular.core.rvf``).
With beta = 1 the R-A2C update is A2C's exactly (tested).

Pieces: ``a2c_batch`` (the targets: ``returns.n_step_returns`` over the rollout), ``optim.RMSprop``
(the optimiser, ``make_rmsprop``), ``a2c_loss_and_grad`` (the loss, with either critic), ``A2C`` (what ``loop.train_loop`` trains;
``algos.train("a2c" | "ra2c", ...)``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..core.returns import n_step_returns
from .common import run_signature, training_streams
from .critics import MLPCritic
from .distributions import gaussian_entropy, gaussian_log_prob, gaussian_log_prob_grads
from .losses import TRUNCATIONS, explained_variance, squared_error_loss
from .observe import OBSERVATIONS
from .optim import ParamGroup, RMSprop
from .ppo import make_agent
from .rollout import EnvRunner, Rollout
from .rppo import RecurrentCritic

__all__ = ["A2CConfig", "make_rmsprop", "A2CBatch", "a2c_batch", "a2c_loss_and_grad", "A2C"]


@dataclass(frozen=True)
class A2CConfig:
    """A2C / R-A2C hyper-parameters (defaults: the paper's A2C on pytorch-a2c-ppo-acktr, module docstring).

    ``log_every`` updates are averaged into one curve row. ``backprop_steps`` and ``beta_lr`` (None:
    ``lr``) are R-A2C's; ``total_steps`` is rounded up to whole updates of num_envs x num_steps.
    """
    total_steps: int = 2_000_000
    num_envs: int = 16
    num_steps: int = 5
    gamma: float = 0.99
    lr: float = 1e-4
    rms_alpha: float = 0.99
    rms_eps: float = 1e-5
    anneal_lr: bool = False
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    hidden: tuple = (64, 64)
    obs_clip: float = 10.0
    reward_clip: float = 10.0
    noise: float = 0.0
    truncation: str = "cut"
    dtype: str = "float32"
    log_every: int = 25
    backprop_steps: int = 5
    beta_lr: Optional[float] = None
    observe: str = "all"             # "all", "positions" or "velocities" (``observe``)

    def __post_init__(self):
        def need(ok, name, allowed):
            if not ok:
                raise ValueError(f"{name} must be {allowed}, got {getattr(self, name)!r}")
        for name in ("total_steps", "num_envs", "num_steps", "log_every", "backprop_steps"):
            v = getattr(self, name)
            need(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1, name, "an integer >= 1")
        need(0.0 <= self.gamma <= 1.0, "gamma", "in [0, 1]")
        for name in ("lr", "rms_eps", "max_grad_norm"):
            need(math.isfinite(getattr(self, name)) and getattr(self, name) > 0, name, "a finite number > 0")
        need(0.0 <= self.rms_alpha < 1.0, "rms_alpha", "in [0, 1)")
        need(self.vf_coef >= 0, "vf_coef", ">= 0")
        need(self.beta_lr is None or (math.isfinite(self.beta_lr) and self.beta_lr > 0), "beta_lr",
             "None or a finite number > 0")
        need(math.isfinite(self.noise) and self.noise >= 0, "noise", "a finite sigma >= 0")
        need(self.observe in OBSERVATIONS, "observe", f"one of {OBSERVATIONS}")
        need(self.truncation in TRUNCATIONS, "truncation", f"one of {TRUNCATIONS}")
        need(self.dtype in ("float32", "float64"), "dtype", "'float32' or 'float64'")
        need(len(self.hidden) >= 1 and all(int(h) >= 1 for h in self.hidden), "hidden",
             "a tuple of positive layer widths")

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def num_updates(self) -> int:
        return -(-self.total_steps // self.batch_size)

    @property
    def steps_trained(self) -> int:
        """Environment steps actually trained: num_updates x num_envs x num_steps."""
        return self.num_updates * self.batch_size


# ------------------------------------------------------------------------------------ optimiser
def make_rmsprop(agent, cfg: A2CConfig) -> RMSprop:
    """RMSprop over "main" (actor + V) and, for R-A2C, "beta" (lr ``cfg.beta_lr`` or ``cfg.lr``); one joint clip."""
    p = agent.params
    groups = [ParamGroup("main", p.group_slices["main"], cfg.lr)]
    if "beta" in p.group_slices:
        groups.append(ParamGroup("beta", p.group_slices["beta"], cfg.beta_lr or cfg.lr, schedule="main"
                                 if cfg.beta_lr is None else "own"))
    return RMSprop(p.size, groups, cfg.rms_alpha, cfg.rms_eps, p.dtype, cfg.max_grad_norm)


# --------------------------------------------------------------------------------------- update
@dataclass
class A2CBatch:
    """One rollout of T steps of N envs (time-major [T, N, ...]) and its targets."""
    obs: np.ndarray          # [T, N, D] what the networks saw
    actions: np.ndarray      # [T, N, A] unclipped samples
    returns: np.ndarray      # [T, N] n-step returns (float64)
    starts: np.ndarray       # [T, N] bool: s_t is an episode's first observation
    vb_prev: Optional[np.ndarray] = None   # [N] R-A2C: V^beta before the rollout (detached)


def a2c_batch(ro: Rollout, cfg: A2CConfig, vb_prev: Optional[np.ndarray] = None) -> A2CBatch:
    """A rollout of N envs ([T, N, ...]) with its targets: the returns to the end of the rollout
    bootstrapped from V after its last step (``returns.n_step_returns``, n = None, on the transposes:
    time last), with V(s_t) and V(s'_t) the critic's first head and ``cfg.truncation``."""
    R = n_step_returns(ro.rewards.T, ro.heads[..., 0].T, ro.next_heads[..., 0].T, ro.terminated.T,
                       ro.truncated.T, cfg.gamma, None, cfg.truncation).T
    return A2CBatch(ro.obs, ro.actions, R, ro.episode_start, vb_prev)


def a2c_loss_and_grad(agent, batch: A2CBatch, cfg: A2CConfig) -> dict:
    """A2C's loss on one rollout and its gradient (into ``agent.params.grad``), module docstring.

    L = -mean A log pi(a|s) + c_v mean (R - V)^2 - c_e H,  A = R - V held fixed, V the critic's
    prediction (``stream_loss_and_grad`` of the ``critics.Critic`` protocol with
    ``losses.squared_error_loss``: V for A2C, V^beta over the truncated window for R-A2C). Returns
    the loss terms, the explained variance of R by the prediction and the critic's statistics (for
    R-A2C beta's and the last V^beta per env).
    """
    T, N, D = batch.obs.shape
    M = T * N
    X = batch.obs.reshape(M, D)
    critic, actor = agent.critic, agent.actor
    R = batch.returns.reshape(M)
    v_loss, pred, extra = critic.stream_loss_and_grad(X, batch.starts, batch.vb_prev,
                                                      lambda p: squared_error_loss(p, R), cfg.vf_coef)
    adv = R.astype(pred.dtype) - pred
    mean, hs = actor.mean.forward(X)
    logp, z = gaussian_log_prob(batch.actions.reshape(M, -1), mean, actor.log_std)
    pg_loss = -float(np.dot(adv, logp)) / M
    dmean, dlog_std = gaussian_log_prob_grads(z, actor.log_std, adv * (-1.0 / M))
    actor.mean.backward(hs, dmean)
    actor.g_log_std[...] = dlog_std - cfg.ent_coef
    entropy = gaussian_entropy(actor.log_std)
    return {"loss": pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * entropy, "policy_loss": pg_loss,
            "value_loss": v_loss, "entropy": entropy,
            "explained_variance": explained_variance(pred.astype(np.float64), R), **extra}


# ----------------------------------------------------------------------------- the algorithm
class A2C:
    """A2C, or R-A2C with ``recurrent`` (critic V^beta), as a ``loop.Algorithm``, named a2c / ra2c.

    Random streams from ``common.training_streams``: init, act, noise, env, eval. ``cfg.num_envs`` envs
    (one ``rollout.EnvRunner``); an update collects ``cfg.num_steps`` steps of each and takes one RMSprop
    step; a curve row averages ``cfg.log_every`` updates. R-A2C carries V^beta of each env's last step
    (checkpoint entry vb_prev). Evaluation runs on the first training env.
    """

    unit, time_columns = "update", ("sps",)

    def __init__(self, env_id: str, cfg: A2CConfig, seed: int, *, name: str, recurrent: bool = False):
        if not isinstance(cfg, A2CConfig):
            raise TypeError(f"cfg must be an A2CConfig, got {type(cfg).__name__}")
        rs = training_streams(seed)
        self.runner = EnvRunner.from_config(env_id, cfg, rs["env"], rs["noise"], n_envs=cfg.num_envs)
        D, A = self.runner.obs_dim, self.runner.act_dim
        self.recurrent = bool(recurrent)
        if self.recurrent:
            self.agent = make_agent(D, A, cfg, rs["init"], RecurrentCritic, backprop_steps=cfg.backprop_steps)
        else:
            self.agent = make_agent(D, A, cfg, rs["init"], MLPCritic)
        self.opt = make_rmsprop(self.agent, cfg)
        self.name, self.env_id, self.seed, self.cfg = name, env_id, int(seed), cfg
        self.signature = run_signature(env_id, self.name, seed, cfg)
        self.rngs, self.eval_rng = {"act": rs["act"]}, rs["eval"]
        self.num_updates, self.steps_per_update, self.rows_every = cfg.num_updates, cfg.batch_size, cfg.log_every
        self.vb_prev = np.zeros(cfg.num_envs)
        self._keys = ("loss", "policy_loss", "value_loss", "entropy", "grad_norm", "explained_variance") + (
            ("beta_mean", "beta_std", "vbeta_minus_v_abs") if self.recurrent else ())
        self._sums, self._n = dict.fromkeys(self._keys, 0.0), 0

    def collect(self, step0: int) -> Rollout:
        """``num_steps`` steps of every env (``EnvRunner.collect``, the fused forward)."""
        return self.runner.collect(self.agent, self.cfg.num_steps, self.rngs["act"], step0)

    def update(self, ro: Rollout) -> float:
        """One RMSprop step on the rollout's loss (``a2c_batch``, ``a2c_loss_and_grad``)."""
        batch = a2c_batch(ro, self.cfg, self.vb_prev if self.recurrent else None)
        info = a2c_loss_and_grad(self.agent, batch, self.cfg)
        info["grad_norm"] = self.opt.step(self.agent.params.data, self.agent.params.grad)["joint"]
        if self.recurrent:
            self.vb_prev = info.pop("vb_last")
        for k in self._keys:
            self._sums[k] += info[k]
        self._n += 1
        return info["loss"]

    def row_stats(self) -> dict:
        """The means over the row's updates (then reset)."""
        row = {k: v / self._n for k, v in self._sums.items()}
        self._sums, self._n = dict.fromkeys(self._keys, 0.0), 0
        return row

    def log_text(self, row: dict) -> str:
        """The end of an update line: losses, and beta for R-A2C."""
        return (f"pl {row['policy_loss']:+.4f} vl {row['value_loss']:.4f}"
                + (f" beta {row['beta_mean']:.3f}+-{row['beta_std']:.3f}" if self.recurrent else ""))

    def state(self) -> dict:
        """R-A2C's last V^beta per env (checkpoint entry vb_prev)."""
        return {"vb_prev": self.vb_prev}

    def load(self, d: dict) -> None:
        """Restore ``state()`` (zeros if absent)."""
        self.vb_prev = np.array(d.get("vb_prev", np.zeros(self.cfg.num_envs)), dtype=np.float64)
