"""A2C and R-A2C for continuous control in NumPy: the paper's A2C comparison ("R-A2C").

A2C as in pytorch-a2c-ppo-acktr, the code the RVF authors built on (Mnih et al. 2016, synchronous):
16 envs stepped in turn (``vec_env.EnvStreams``: shared observation normaliser, reward scaling by the
std of each env's discounted return), 5 steps per env per update (80 transitions), returns
bootstrapped from V after 5 steps, one gradient step per rollout on

    L = -mean_i A_i log pi(a_i | s_i) + c_v mean_i (R_i - V(s_i))^2 - c_e H[pi],   A_i = R_i - V(s_i) (held fixed),

(note the value loss has no 1/2, as in that code), the gradient clipped to norm 0.5 over all
parameters, RMSprop (lr 1e-4, the paper's best of {1e-5, 1e-4, 1e-3, 1e-2}; alpha 0.99, eps 1e-5).
Networks: ``ppo.GaussianActor`` and ``ppo.MLPCritic`` (separate 64-64 tanh MLPs, state-independent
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
Eq. (grad_rvf), truncated, with ``rppo.rvf_window_forward`` / ``rvf_window_backward``. With beta = 1
the R-A2C update is A2C's exactly (tested).

Pieces: ``nstep_returns`` (the targets), ``RMSprop`` (the optimiser), ``a2c_loss_and_grad`` (the loss,
with either critic), ``train_a2c`` / ``train_ra2c`` (the loop).
"""
from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from .blas import single_blas_thread
from .resume import TrainingRun
from .distributions import gaussian_entropy, gaussian_log_prob, gaussian_log_prob_grads
from .observe import OBSERVATIONS
from .optim import Adam, ParamGroup, clip_by_global_norm
from .ppo import (TRUNCATIONS, MLPCritic, evaluate_policy, explained_variance, make_agent, progress_text,
                  evaluating_text, recent_return, return_text, run_signature, seed_streams, stderr_log,
                  training_result)
from .rppo import (RecurrentCritic, rvf_window_backward, rvf_window_coefficients, rvf_window_forward,
                   sigmoid, window_indices)
from .vec_env import EnvStreams

__all__ = ["A2CConfig", "nstep_returns", "RMSprop", "make_rmsprop", "A2CBatch", "rvf_stream",
           "a2c_loss_and_grad", "train_a2c", "train_ra2c"]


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


# ------------------------------------------------------------------------------- pure functions
def nstep_returns(rewards, values, last_values, terminated, truncated, gamma: float,
                  truncation: str = "cut", final_values=None) -> np.ndarray:
    """n-step returns of a rollout [T, N] bootstrapped from V after its last step, envs in columns.

    R_T = V(s_T) (``last_values`` [N]);  R_t = r_t + gamma (1 - d_t) R_{t+1} with d_t the end of an
    episode at step t: a termination gives R_t = r_t; a time-limit truncation gives, per
    ``truncation``, "cut" R_t = V(s_t) (``values``; pytorch-a2c-ppo-acktr's proper time limits),
    "bootstrap" R_t = r_t + gamma V(s'_t) (``final_values``, V at the final observation), "terminate"
    R_t = r_t. Returns R[T, N] in float64.
    """
    if truncation not in TRUNCATIONS:
        raise ValueError(f"truncation must be one of {TRUNCATIONS}, got {truncation!r}")
    r = np.asarray(rewards, np.float64)
    v = np.asarray(values, np.float64)
    term, trunc = np.asarray(terminated, bool), np.asarray(truncated, bool) & ~np.asarray(terminated, bool)
    if truncation == "bootstrap":
        if final_values is None:
            raise ValueError("final_values must be given with truncation='bootstrap'")
        fv = np.asarray(final_values, np.float64)
    R = np.empty_like(r)
    nxt = np.asarray(last_values, np.float64)
    for t in range(r.shape[0] - 1, -1, -1):
        rt = r[t] + gamma * nxt
        rt = np.where(term[t], r[t], rt)
        if truncation == "cut":
            rt = np.where(trunc[t], v[t], rt)
        elif truncation == "bootstrap":
            rt = np.where(trunc[t], r[t] + gamma * fv[t], rt)
        else:
            rt = np.where(trunc[t], r[t], rt)
        R[t] = nxt = rt
    return R


def rvf_stream(v, beta, start, vb_prev):
    """Eq. (value) online along N streams at once, [T, N]: V^beta_t = beta_t V_t + (1 - beta_t) V^beta_{t-1}.

    V^beta_t = V_t at a start; ``vb_prev`` [N] is V^beta_{-1} (carried). Returns V^beta [T, N].
    """
    a, c = rvf_window_coefficients(beta, start, np.ones(start.shape, bool))
    last, prev = rvf_window_forward(v, a, c, vb_prev)
    return np.concatenate([prev[1:], last[None]])


# ------------------------------------------------------------------------------------ optimiser
class RMSprop:
    """RMSprop over groups of a flat vector, as torch.optim.RMSprop (centered=False, momentum=0).

    Checkpoint keys rms_v, rms_t, rms_lr (``state_prefix``).

    v <- alpha v + (1 - alpha) g^2;   p <- p - lr g / (sqrt(v) + eps).
    The gradient is first clipped jointly over all groups if ``joint_max_grad_norm`` is set (torch's
    ``clip_grad_norm_``), then each group to its own ``max_grad_norm`` if set.
    """

    def __init__(self, size: int, groups: Sequence[ParamGroup], alpha: float = 0.99, eps: float = 1e-5,
                 dtype=np.float32, joint_max_grad_norm: Optional[float] = None):
        if not 0.0 <= alpha < 1.0:
            raise ValueError(f"alpha must be in [0, 1), got {alpha!r}")
        if not eps > 0:
            raise ValueError(f"eps must be > 0, got {eps!r}")
        if joint_max_grad_norm is not None and not joint_max_grad_norm > 0:
            raise ValueError(f"joint_max_grad_norm must be > 0 or None, got {joint_max_grad_norm}")
        self.groups, self.alpha, self.eps = list(groups), float(alpha), float(eps)
        self.joint_max_grad_norm = joint_max_grad_norm
        self.v = np.zeros(size, dtype=dtype)
        self.t = 0

    set_lr_fraction = Adam.set_lr_fraction        # the same linear schedule as Adam's

    def step(self, params: np.ndarray, grad: np.ndarray) -> dict:
        """Clip, then one RMSprop step in place. Returns the pre-clip norms ("joint" / group names)."""
        self.t += 1
        norms = {}
        if self.joint_max_grad_norm is not None:
            norms["joint"] = clip_by_global_norm(*(grad[g.sl] for g in self.groups),
                                                 max_norm=self.joint_max_grad_norm)
        for g in self.groups:
            gr = grad[g.sl]
            if g.max_grad_norm is not None:
                norms[g.name] = clip_by_global_norm(gr, max_norm=g.max_grad_norm)
            v = self.v[g.sl]
            v *= self.alpha
            v += (1.0 - self.alpha) * (gr * gr)
            params[g.sl] -= g.lr * (gr / (np.sqrt(v) + self.eps))
        return norms

    state_prefix = "rms"

    def state_dict(self) -> dict:
        return {"v": self.v.copy(), "t": self.t, "lr": [g.lr for g in self.groups]}

    def load_state_dict(self, d: dict) -> None:
        self.v[...] = d["v"]
        self.t = int(d["t"])
        for g, lr in zip(self.groups, d["lr"]):
            g.lr = float(lr)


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


def _recurrent_value_loss_and_grad(critic: RecurrentCritic, X, batch: A2CBatch, cfg: A2CConfig):
    """R-A2C's value loss mean (R - V^beta)^2 on windows of the rollout, and its gradient (truncated BPTT).

    V^beta_t of element (t, e) is recomputed over rollout steps t-n+1..t (those >= 0) from the stored
    V^beta before the window; the gradients of every window are summed per state and backpropagated
    through V and beta once. Writes vf_coef * dL/dtheta, vf_coef * dL/domega. Returns (L, V^beta [M], stats).
    """
    T, N = batch.starts.shape
    M, n = T * N, min(critic.n, T)
    dt = X.dtype
    vout, vhs = critic.v.forward(X)
    bout, bhs = critic.beta.forward(X)
    v, beta = vout[:, 0], sigmoid(bout[:, 0])
    starts = batch.starts.reshape(M)
    vb_online = rvf_stream(v.reshape(T, N).astype(np.float64), beta.reshape(T, N).astype(np.float64),
                           batch.starts, batch.vb_prev)
    vb_ext = np.concatenate([np.asarray(batch.vb_prev, np.float64)[None], vb_online])   # [T+1, N]
    t_idx = np.repeat(np.arange(T), N)                            # element m = t N + e
    e_idx = np.tile(np.arange(N), T)
    Kt, active = window_indices(t_idx, n)                         # [n, M] rollout steps of each window
    Kf = Kt * N + e_idx[None, :]
    vb_init = vb_ext[np.maximum(t_idx - (n - 1), 0), e_idx].astype(dt)
    vw, bw, sw = v[Kf], beta[Kf], starts[Kf]
    a, c = rvf_window_coefficients(bw, sw, active)
    vb, prev = rvf_window_forward(vw, a, c, vb_init)
    err = vb - batch.returns.reshape(M).astype(dt)
    loss = float(np.dot(err, err)) / M
    g = err * (2.0 / M)
    dvw, dbw = rvf_window_backward(g, vw, a, c, bw, sw, active, prev)
    dv = np.zeros(M, dt)
    dlogit = np.zeros(M, dt)
    np.add.at(dv, Kf.ravel(), dvw.ravel())
    np.add.at(dlogit, Kf.ravel(), (dbw * bw * (1.0 - bw)).ravel())     # sigmoid' = beta (1 - beta)
    critic.v.backward(vhs, dv[:, None], scale=cfg.vf_coef)
    critic.beta.backward(bhs, dlogit[:, None], scale=cfg.vf_coef)
    stats = {"beta_mean": float(beta.mean()), "beta_std": float(beta.std()),
             "vbeta_minus_v_abs": float(np.abs(vb - v).mean()), "vb_last": vb_online[-1]}
    return loss, vb, stats


def a2c_loss_and_grad(agent, batch: A2CBatch, cfg: A2CConfig) -> dict:
    """A2C's loss on one rollout and its gradient (into ``agent.params.grad``), module docstring.

    L = -mean A log pi(a|s) + c_v mean (R - V)^2 - c_e H,  A = R - V held fixed; with R-A2C's critic
    (``rppo.RecurrentCritic``) V is V^beta over the truncated window (``_recurrent_value_loss_and_grad``).
    Returns the loss terms, the explained variance of R by the prediction (and for R-A2C the beta
    statistics and the last V^beta per env).
    """
    T, N, D = batch.obs.shape
    M = T * N
    X = batch.obs.reshape(M, D)
    critic, actor = agent.critic, agent.actor
    extra = {}
    if isinstance(critic, RecurrentCritic):
        v_loss, pred, extra = _recurrent_value_loss_and_grad(critic, X, batch, cfg)
    else:
        vout, vhs = critic.v.forward(X)
        pred = vout[:, 0]
        err = pred - batch.returns.reshape(M).astype(pred.dtype)
        v_loss = float(np.dot(err, err)) / M
        critic.v.backward(vhs, (err * (2.0 / M))[:, None], scale=cfg.vf_coef)
    adv = batch.returns.reshape(M).astype(pred.dtype) - pred
    mean, hs = actor.mean.forward(X)
    logp, z = gaussian_log_prob(batch.actions.reshape(M, -1), mean, actor.log_std)
    pg_loss = -float(np.dot(adv, logp)) / M
    dmean, dlog_std = gaussian_log_prob_grads(z, actor.log_std, adv * (-1.0 / M))
    actor.mean.backward(hs, dmean)
    actor.g_log_std[...] = dlog_std - cfg.ent_coef
    entropy = gaussian_entropy(actor.log_std)
    return {"loss": pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * entropy, "policy_loss": pg_loss,
            "value_loss": v_loss, "entropy": entropy,
            "explained_variance": explained_variance(pred.astype(np.float64), batch.returns.reshape(M)), **extra}


# ------------------------------------------------------------------------------ training loop
@single_blas_thread
def _train(env_id: str, cfg: A2CConfig, seed: int, algo: str, log, run_dir, checkpoint_every, resume,
           eval_episodes, stop_after_updates) -> dict:
    from ..errors import DivergenceError

    if not isinstance(cfg, A2CConfig):
        raise TypeError(f"cfg must be an A2CConfig, got {type(cfg).__name__}")
    rs = seed_streams(seed)
    streams = EnvStreams(env_id, cfg.num_envs, gamma=cfg.gamma, obs_clip=cfg.obs_clip,
                         reward_clip=cfg.reward_clip, noise=cfg.noise, dtype=cfg.dtype,
                         env_rng=rs["env"], noise_rng=rs["noise"], observe=cfg.observe)
    D, A, N, T = streams.obs_dim, streams.act_dim, cfg.num_envs, cfg.num_steps
    recurrent = algo == "ra2c"
    if recurrent:
        agent = make_agent(D, A, cfg, rs["init"], RecurrentCritic, backprop_steps=cfg.backprop_steps)
    else:
        agent = make_agent(D, A, cfg, rs["init"], MLPCritic)
    opt = make_rmsprop(agent, cfg)
    signature = run_signature(env_id, algo, seed, cfg)
    dt = agent.params.dtype
    act_rng = rs["act"]
    obs_buf, act_buf = np.empty((T, N, D), dt), np.empty((T, N, A), dt)
    v_buf, fv_buf = np.empty((T, N)), np.zeros((T, N))
    rew, term, trunc, starts = np.empty((T, N)), np.zeros((T, N), bool), np.zeros((T, N), bool), np.zeros((T, N), bool)
    keys = ("loss", "policy_loss", "value_loss", "entropy", "grad_norm", "explained_variance") + (
        ("beta_mean", "beta_std", "vbeta_minus_v_abs") if recurrent else ())
    sums, n_sum, steps_row = dict.fromkeys(keys, 0.0), 0, 0
    rngs = {"act": act_rng}
    tag = f"[{algo} {env_id} seed {seed}]"
    with contextlib.ExitStack() as cleanup:
        cleanup.callback(streams.close)
        run = cleanup.enter_context(TrainingRun(run_dir, signature=signature, opt=opt, params=agent.params.data,
                                                rngs=rngs, runner=streams,
                                                counters=("update", "global_step", "wall_time")))
        st = run.start(resume)
        vb_prev = np.array(st["state"].get("vb_prev", np.zeros(N)), dtype=np.float64)
        if st["resumed"] and log:
            log(f"{tag} resumed at update {st['update']} (step {st['global_step']})")
        curve, episodes, start_update, global_step = st["curve"], st["episodes"], st["update"], st["global_step"]
        n_up = cfg.num_updates
        t_start = time.perf_counter() - st["wall_time"]
        t_session = t_row = time.perf_counter()
        for update in range(start_update + 1, n_up + 1):
            if cfg.anneal_lr:
                opt.set_lr_fraction(1.0 - (update - 1.0) / n_up)
            fused = agent.fused
            fused.refresh()
            sigma = np.exp(agent.actor.log_std)
            for t in range(T):
                out = fused.forward1(streams.obs)
                obs_buf[t], starts[t] = streams.obs, streams.episode_start
                v_buf[t] = out[:, A]
                act_buf[t] = out[:, :A] + sigma * act_rng.standard_normal((N, A)).astype(dt)
                res = streams.step(act_buf[t], global_step)
                global_step += N
                rew[t], term[t], trunc[t] = res.rewards, res.terminated, res.truncated
                done = res.terminated | res.truncated
                if cfg.truncation == "bootstrap" and done.any():
                    fv_buf[t, done] = fused.forward1(res.final_obs[done])[:, A]
                episodes.extend(res.episodes)
            last_v = fused.forward1(streams.obs)[:, A]
            R = nstep_returns(rew, v_buf, last_v, term, trunc, cfg.gamma, cfg.truncation, fv_buf)
            batch = A2CBatch(obs_buf, act_buf, R, starts.copy(), vb_prev if recurrent else None)
            info = a2c_loss_and_grad(agent, batch, cfg)
            norms = opt.step(agent.params.data, agent.params.grad)
            info["grad_norm"] = norms["joint"]
            if recurrent:
                vb_prev = info.pop("vb_last")
            if not (math.isfinite(info["loss"]) and np.isfinite(agent.params.data).all()):
                raise DivergenceError(algo, seed, len(episodes), f"non-finite parameters or loss at update "
                                      f"{update} (step {global_step}) of {env_id}")
            for k in keys:
                sums[k] += info[k]
            n_sum += 1
            steps_row += T * N
            if update % cfg.log_every == 0 or update == n_up:
                now = time.perf_counter()
                row = {"iteration": update, "global_step": global_step, "wall_time": now - t_start,
                       "sps": steps_row / (now - t_row), "lr": opt.groups[0].lr, "episodes": len(episodes),
                       "return_recent": recent_return(episodes), **{k: s / n_sum for k, s in sums.items()}}
                curve.append(row)
                sums, n_sum, steps_row, t_row = dict.fromkeys(keys, 0.0), 0, 0, now
                if log:
                    log(f"{tag} update {update}/{n_up} step {global_step} sps {row['sps']:.0f} "
                        f"{progress_text(row['wall_time'], t_session, update - start_update, n_up - update)} "
                        f"return(last10) {return_text(row['return_recent'])} "
                        f"pl {row['policy_loss']:+.4f} vl {row['value_loss']:.4f}"
                        + (f" beta {row['beta_mean']:.3f}+-{row['beta_std']:.3f}" if recurrent else ""))
                if len(curve) % checkpoint_every == 0 or update == n_up:
                    run.save({"update": update, "global_step": global_step, "wall_time": row["wall_time"]},
                             curve, episodes, {"vb_prev": vb_prev})
            if stop_after_updates is not None and update >= stop_after_updates:
                break
        finished = bool(curve) and curve[-1]["iteration"] == n_up
        eval_returns, eval_lengths = [], []
        if eval_episodes > 0 and finished:                 # on the first training env, reset per episode
            if log:
                log(f"{tag} {evaluating_text(eval_episodes)}")
            eval_returns, eval_lengths = evaluate_policy(streams.envs[0], agent, streams.obs_norm, eval_episodes,
                                                         int(rs["eval"].integers(2**31 - 1)), cfg.noise, rs["eval"])
    return training_result(signature, curve, episodes, finished, (eval_returns, eval_lengths), agent,
                           streams.obs_norm)


def train_a2c(env_id: str, cfg: A2CConfig, seed: int, *, log: Optional[Callable[[str], None]] = stderr_log,
              run_dir=None, checkpoint_every: int = 1, resume: bool = False, eval_episodes: int = 0,
              stop_after_updates: Optional[int] = None) -> dict:
    """Train A2C on ``env_id``; returns ``ppo.train``'s result dict (one curve row per ``log_every`` updates).

    Random streams from SeedSequence(seed).spawn (``ppo.seed_streams``): init, act, noise, env, eval.
    With ``run_dir`` the full training state goes to RUN_DIR/checkpoint.npz every
    ``checkpoint_every`` curve rows and at the end, with curve.csv / episodes.csv beside it and the
    folder locked (``resume.TrainingRun``); ``resume`` continues from it bit for bit
    (CheckpointMismatch for another configuration). ``stop_after_updates`` ends early, as if killed
    (updates after the last row are lost).
    """
    return _train(env_id, cfg, seed, "a2c", log, run_dir, checkpoint_every, resume, eval_episodes,
                  stop_after_updates)


def train_ra2c(env_id: str, cfg: A2CConfig, seed: int, *, log: Optional[Callable[[str], None]] = stderr_log,
               run_dir=None, checkpoint_every: int = 1, resume: bool = False, eval_episodes: int = 0,
               stop_after_updates: Optional[int] = None) -> dict:
    """Train R-A2C (critic V^beta, module docstring); as ``train_a2c``, curve rows add beta_mean / beta_std."""
    return _train(env_id, cfg, seed, "ra2c", log, run_dir, checkpoint_every, resume, eval_episodes,
                  stop_after_updates)
