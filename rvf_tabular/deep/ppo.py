"""PPO for continuous control in NumPy: CleanRL's ``ppo_continuous_action``, top to bottom.

Schulman et al. (2017), "Proximal Policy Optimization Algorithms", with the implementation details of
CleanRL (Huang et al., "The 37 implementation details of PPO"): one env, 2048-step rollouts, GAE
(gamma 0.99, lambda 0.95), 10 epochs x 32 shuffled minibatches, clipped surrogate (0.2), clipped
value loss, value coefficient 0.5, no entropy bonus, Adam (eps 1e-5) with lr 3e-4 annealed linearly
to 0, gradient-norm clip 0.5, separate 64-64 tanh actor and critic with orthogonal init,
state-independent log std at 0, actions clipped only at the env, observations and rewards normalised
as gymnasium's wrappers do (``normalize.py``).

Two defaults follow the RVF authors' PPO instead (``PPOConfig``): advantages normalised once per
rollout, and time-limit truncations cut the GAE recursion; ``PPOConfig.cleanrl()`` restores CleanRL's
choices. The gradient-norm clip is one joint clip over all parameters (a critic may ask for
separate clips per group, ``make_optimizer``).

Data flows one way: ``losses`` (the maths) <- ``critics`` (V, and R-PPO's V^beta in ``rppo``) <-
``rollout`` (collecting a batch) <- ``resume`` (checkpoints) <- this module: the config, the agent,
the update and the training loop. An algorithm is a critic (``critics.critic_class``).
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .blas import single_blas_thread
from ..cli import clock_text
from ..errors import DivergenceError
from .checkpoint import CheckpointError, CheckpointMismatch, join_arrays, load_checkpoint, save_checkpoint
from .critics import MLPCritic, critic_class
from .distributions import gaussian_entropy, gaussian_log_prob, gaussian_log_prob_grads
from .envs import make_env
from .observe import OBSERVATIONS
from .losses import (TRUNCATIONS, clipped_surrogate_loss, clipped_value_loss, explained_variance,
                     gae_advantages, normalize_advantages)
from .nn import MLP, SQRT2, FlatParams, FusedMLPs, ParamLayout
from .normalize import ObservationNormalizer
from .optim import Adam, ParamGroup
from .resume import TrainingRun
from .rollout import EnvRunner, Rollout, evaluate_policy

__all__ = [
    "PPOConfig", "GaussianActor", "Agent", "make_agent", "make_optimizer", "ppo_loss_and_grad",
    "ppo_update", "seed_streams", "run_signature", "signature_config", "recent_return", "return_text", "stderr_log",
    "evaluating_text", "training_result", "train", "restore_agent",
    # re-exported for convenience
    "MLPCritic", "Rollout", "EnvRunner", "evaluate_policy", "gae_advantages", "clipped_surrogate_loss",
    "clipped_value_loss", "explained_variance", "CheckpointMismatch", "CheckpointError",
    "save_checkpoint", "load_checkpoint",
]

MAX_TOTAL_STEPS = 10**9


# ------------------------------------------------------------------------------------- config
ADV_NORMS = ("batch", "minibatch", "none")


@dataclass(frozen=True)
class PPOConfig:
    """Hyper-parameters. Defaults: CleanRL ppo_continuous_action's, except the two settings below.

    ``adv_norm`` and ``truncation`` default to what the RVF authors' PPO code does (it builds on
    pytorch-a2c-ppo-acktr), since their R-PPO is compared with that PPO:
      adv_norm    "batch": (A - mean) / (std + 1e-5) once over the whole rollout (the authors');
                  "minibatch": (A - mean) / (std + 1e-8) per minibatch (CleanRL); "none".
      truncation  what a time-limit cut does to GAE (``gae_advantages``): "cut" (the authors' proper
                  time limits: the recursion restarts, the cut step gets advantage 0), "bootstrap"
                  (bootstrap from V(final observation)), "terminate" (CleanRL: as a termination).
    ``PPOConfig.cleanrl(**kw)`` gives CleanRL's choices for both. ``total_steps`` is rounded up to
    whole rollouts (``num_iterations``; ``steps_trained``).
    """
    total_steps: int = 1_000_000
    num_steps: int = 2048            # rollout length (one env)
    gamma: float = 0.99
    gae_lambda: float = 0.95
    update_epochs: int = 10
    num_minibatches: int = 32
    lr: float = 3e-4
    anneal_lr: bool = True
    clip_coef: float = 0.2
    clip_vloss: bool = True
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    adam_eps: float = 1e-5
    adv_norm: str = "batch"
    hidden: tuple = (64, 64)
    obs_clip: float = 10.0
    reward_clip: float = 10.0
    noise: float = 0.0               # sensor noise sigma, added after observation normalisation
    truncation: str = "cut"
    dtype: str = "float32"
    observe: str = "all"             # "all", "positions" or "velocities" (``observe``)

    def __post_init__(self):
        def need(ok, name, allowed):
            if not ok:
                raise ValueError(f"{name} must be {allowed}, got {getattr(self, name)!r}")
        need(self.num_steps >= 2, "num_steps", "an integer >= 2")
        need(self.total_steps >= 1, "total_steps", "an integer >= 1")
        need(self.num_minibatches >= 1 and self.num_steps // self.num_minibatches >= 2,
             "num_minibatches", f"in [1, num_steps/2] = [1, {self.num_steps // 2}]")
        need(self.update_epochs >= 1, "update_epochs", ">= 1")
        need(0.0 <= self.gamma <= 1.0, "gamma", "in [0, 1]")
        need(0.0 <= self.gae_lambda <= 1.0, "gae_lambda", "in [0, 1]")
        need(self.lr > 0, "lr", "> 0")
        need(self.clip_coef > 0, "clip_coef", "> 0")
        need(self.vf_coef >= 0, "vf_coef", ">= 0")
        need(self.max_grad_norm > 0, "max_grad_norm", "> 0")
        need(self.adam_eps > 0, "adam_eps", "> 0")
        need(self.adv_norm in ADV_NORMS, "adv_norm", f"one of {ADV_NORMS}")
        need(self.truncation in TRUNCATIONS, "truncation", f"one of {TRUNCATIONS}")
        need(math.isfinite(self.noise) and self.noise >= 0, "noise", "a finite sigma >= 0")
        need(self.observe in OBSERVATIONS, "observe", f"one of {OBSERVATIONS}")
        need(self.dtype in ("float32", "float64"), "dtype", "'float32' or 'float64'")
        need(len(self.hidden) >= 1 and all(int(h) >= 1 for h in self.hidden), "hidden",
             "a tuple of positive layer widths")

    @classmethod
    def cleanrl(cls, **kw) -> "PPOConfig":
        """CleanRL's ppo_continuous_action exactly: per-minibatch normalisation, truncation = termination."""
        return cls(**{"adv_norm": "minibatch", "truncation": "terminate", **kw})

    @property
    def num_iterations(self) -> int:
        """Rollouts trained: ceil(total_steps / num_steps)."""
        return -(-self.total_steps // self.num_steps)

    @property
    def steps_trained(self) -> int:
        return self.num_iterations * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.num_steps // self.num_minibatches


# ------------------------------------------------------------------------------------- networks
class GaussianActor:
    """pi(a|s) = N(mu(s), diag(sigma^2)), mu a tanh MLP (gains sqrt2, sqrt2, 0.01), log sigma a free vector at 0."""

    def __init__(self, layout: ParamLayout, obs_dim: int, act_dim: int, hidden=(64, 64)):
        self.act_dim = int(act_dim)
        self.mean = MLP(layout, "actor", [obs_dim, *hidden, act_dim], group="main")
        layout.add("actor_log_std", (act_dim,), group="main")

    def bind(self, params: FlatParams):
        self.mean.bind(params)
        self.log_std = params.view("actor_log_std")
        self.g_log_std = params.grad_view("actor_log_std")

    def init(self, rng: np.random.Generator):
        self.mean.init(rng, [SQRT2] * (self.mean.n_layers - 1) + [0.01])
        self.log_std[...] = 0.0


@dataclass
class Agent:
    """Actor and critic sharing one flat parameter vector, plus the fused rollout network."""
    params: FlatParams
    actor: GaussianActor
    critic: object
    fused: FusedMLPs
    obs_dim: int
    act_dim: int
    n_heads: int


def make_agent(obs_dim: int, act_dim: int, cfg: PPOConfig, rng: np.random.Generator,
               critic_cls=MLPCritic, **critic_kwargs) -> Agent:
    """Declare actor then critic in one layout, allocate, bind and initialise (actor first)."""
    layout = ParamLayout()
    actor = GaussianActor(layout, obs_dim, act_dim, cfg.hidden)
    critic = critic_cls(layout, obs_dim, cfg, **critic_kwargs)
    params = layout.allocate(np.dtype(cfg.dtype))
    actor.bind(params)
    critic.bind(params)
    actor.init(rng)
    critic.init(rng)
    fused = FusedMLPs([actor.mean, *critic.nets])
    n_heads = sum(m.sizes[-1] for m in critic.nets)
    return Agent(params, actor, critic, fused, obs_dim, act_dim, n_heads)


def make_optimizer(agent: Agent, cfg: PPOConfig) -> Adam:
    """Adam over group "main" (actor + critic) and the critic's extra groups; the gradient-norm clip.

    The clip is one joint clip at ``cfg.max_grad_norm`` over every group (torch's
    ``clip_grad_norm_`` over all parameters), unless the critic's ``clip`` is ``"separate"``: then
    "main" is clipped on its own at ``cfg.max_grad_norm`` and each extra group at its own norm.
    """
    p = agent.params
    joint = getattr(agent.critic, "clip", "joint") == "joint"
    groups = [ParamGroup("main", p.group_slices["main"], cfg.lr, None if joint else cfg.max_grad_norm)]
    groups += agent.critic.param_groups(p, cfg)
    return Adam(p.size, groups, eps=cfg.adam_eps, dtype=p.dtype,
                joint_max_grad_norm=cfg.max_grad_norm if joint else None)


# --------------------------------------------------------------------------------------- update
def ppo_loss_and_grad(agent: Agent, ro: Rollout, idx: np.ndarray, adv_mb: np.ndarray,
                      ret_mb: np.ndarray, pred_old_mb: np.ndarray, cfg: PPOConfig,
                      obs_mb=None, act_mb=None, logp_old_mb=None) -> dict:
    """PPO's loss on one minibatch and its gradient (written into ``agent.params.grad``).

    L(theta) = L^CLIP(theta_pi) + c_v L^V(theta_V) - c_e H[pi], with L^CLIP on the advantages
    (normalised here if ``cfg.adv_norm == "minibatch"``), r = exp(log pi(a|s) - log pi_old(a|s)). ``idx`` indexes the rollout (time order); the
    optional ``*_mb`` arguments are ro.obs[idx], ro.actions[idx], ro.logp[idx] if already gathered.
    Returns the loss terms and diagnostics.
    """
    actor = agent.actor
    if obs_mb is None:
        obs_mb, act_mb, logp_old_mb = ro.obs[idx], ro.actions[idx], ro.logp[idx]
    mean, hs = actor.mean.forward(obs_mb)
    log_std = actor.log_std
    logp, z = gaussian_log_prob(act_mb, mean, log_std)
    logratio = logp - logp_old_mb
    ratio = np.exp(logratio)
    adv = adv_mb
    n = adv.shape[0]
    if cfg.adv_norm == "minibatch":                             # CleanRL: per minibatch, eps 1e-8
        adv = normalize_advantages(adv, 1e-8)
    pg_loss, dratio = clipped_surrogate_loss(ratio, adv, cfg.clip_coef)
    dmean, dlog_std = gaussian_log_prob_grads(z, log_std, dratio * ratio)
    actor.mean.backward(hs, dmean)
    actor.g_log_std[...] = dlog_std - cfg.ent_coef              # dH/dlog_sigma = 1
    entropy = gaussian_entropy(log_std)
    v_loss = agent.critic.value_loss_and_grad(ro, idx, obs_mb, ret_mb, pred_old_mb, cfg, cfg.vf_coef)
    loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
    sum_logratio = float(np.add.reduce(logratio))
    return {"loss": loss, "policy_loss": pg_loss, "value_loss": v_loss, "entropy": entropy,
            "approx_kl": (float(np.add.reduce(ratio)) - n - sum_logratio) / n,   # mean((r - 1) - log r)
            "old_approx_kl": -sum_logratio / n,
            "clipfrac": float(np.count_nonzero(np.abs(ratio - 1.0) > cfg.clip_coef)) / n}


def ppo_update(agent: Agent, opt: Adam, ro: Rollout, adv: np.ndarray, ret: np.ndarray,
               pred_old: np.ndarray, cfg: PPOConfig, rng: np.random.Generator) -> dict:
    """update_epochs passes over the rollout in num_minibatches shuffled minibatches; one Adam step each.

    With ``cfg.adv_norm == "batch"`` the advantages are normalised once here, before the epochs.

    Returns the means over all minibatches of the ``ppo_loss_and_grad`` diagnostics and grad norm.
    """
    T = ro.obs.shape[0]
    mb = cfg.minibatch_size
    dt = agent.params.dtype
    if cfg.adv_norm == "batch":                                 # the authors': once per rollout, eps 1e-5
        adv = normalize_advantages(np.asarray(adv, dtype=np.float64), 1e-5)
    adv, ret, pred_old = adv.astype(dt), ret.astype(dt), pred_old.astype(dt)
    b_inds = np.arange(T)
    keys = ("loss", "policy_loss", "value_loss", "entropy", "approx_kl", "old_approx_kl", "clipfrac")
    sums = dict.fromkeys(keys, 0.0)
    sums["grad_norm"] = 0.0
    n = 0
    for _ in range(cfg.update_epochs):
        rng.shuffle(b_inds)
        # gather once per epoch in shuffled order; a minibatch is then a slice (a view)
        obs_e, act_e, logp_e = ro.obs[b_inds], ro.actions[b_inds], ro.logp[b_inds]
        adv_e, ret_e, pred_e = adv[b_inds], ret[b_inds], pred_old[b_inds]
        for start in range(0, T - mb + 1, mb):
            s = slice(start, start + mb)
            info = ppo_loss_and_grad(agent, ro, b_inds[s], adv_e[s], ret_e[s], pred_e[s], cfg,
                                     obs_mb=obs_e[s], act_mb=act_e[s], logp_old_mb=logp_e[s])
            norms = opt.step(agent.params.data, agent.params.grad)
            for k in keys:
                sums[k] += info[k]
            sums["grad_norm"] += norms.get("joint", norms.get("main", float("nan")))
            n += 1
    return {k: v / n for k, v in sums.items()}


# ---------------------------------------------------------------------------------- the loop
STREAMS = ("init", "act", "noise", "shuffle", "env", "eval")


def seed_streams(seed: int) -> dict:
    """One independent Generator per use, from SeedSequence(seed).spawn (see ``STREAMS``)."""
    return dict(zip(STREAMS, map(np.random.default_rng, np.random.SeedSequence(int(seed)).spawn(len(STREAMS)))))


# Config fields added after the first runs were recorded, with the value those runs had: a field at
# that value is left out of the signature, so earlier checkpoints still resume and earlier
# summaries still rebuild their config.
LATER_FIELDS = {"observe": "all"}


def signature_config(cfg) -> dict:
    """A config (any dataclass with a ``hidden`` tuple) as a run signature records it: JSON types,
    ``LATER_FIELDS`` at their old value left out."""
    c = dataclasses.asdict(cfg)
    c["hidden"] = list(c["hidden"])
    for k, old in LATER_FIELDS.items():
        if c.get(k, old) == old:
            c.pop(k, None)
    return c


def run_signature(env_id: str, algo: str, seed: int, cfg, critic=None) -> dict:
    """What must be identical for a checkpoint to be resumed: env, algorithm, seed, the config
    (``signature_config``) and, if given, the critic's ``config()``."""
    sig = {"env_id": env_id, "algo": algo, "seed": int(seed), "config": signature_config(cfg)}
    if critic is not None:
        sig["critic"] = critic.config()
    return sig


def recent_return(episodes: list, n: int = 10) -> Optional[float]:
    """Mean raw return of the last ``n`` finished episodes ((step, return, length) tuples); None if none."""
    recent = [e[1] for e in episodes[-n:]]
    return float(np.mean(recent)) if recent else None


def return_text(value: Optional[float]) -> str:
    """An iteration line's return: one decimal, or "n/a" before the first finished episode."""
    return "n/a" if value is None else f"{value:.1f}"


def stderr_log(msg: str) -> None:
    """The trainers' default ``log``: one line to stderr, flushed."""
    print(msg, file=sys.stderr, flush=True)


def evaluating_text(episodes: int) -> str:
    """The line a trainer logs before evaluating its deterministic policy."""
    return f"evaluating the deterministic policy on {episodes} episode{'s' if episodes != 1 else ''} ..."


def training_result(signature: dict, curve: list, episodes: list, finished: bool, evaluation: tuple,
                    agent, obs_norm) -> dict:
    """The dict every trainer returns; ``evaluation`` is (returns, lengths), empty if not evaluated."""
    eval_returns, eval_lengths = evaluation
    return {"signature": signature, "curve": curve, "episodes": episodes, "finished": finished,
            "eval_returns": eval_returns, "eval_lengths": eval_lengths, "agent": agent,
            "obs_norm": obs_norm, "wall_time": curve[-1]["wall_time"] if curve else 0.0}


def progress_text(wall_time: float, session_start: float, done_in_session: int, remaining: int) -> str:
    """"elapsed M:SS eta M:SS" for an iteration line: the run's total wall time so far, and the time
    left at this session's rate (``session_start`` from ``time.perf_counter()``)."""
    rate = (time.perf_counter() - session_start) / max(done_in_session, 1)
    return f"elapsed {clock_text(wall_time)} eta {clock_text(rate * remaining)}"


@single_blas_thread
def train(env_id: str, cfg: PPOConfig, seed: int, *, algo: str = "ppo", critic_kwargs: Optional[dict] = None,
          run_dir=None, resume: bool = False, checkpoint_every: int = 1, eval_episodes: int = 0,
          log: Optional[Callable[[str], None]] = stderr_log, stop_after_iterations: Optional[int] = None,
          critic_cls=None) -> dict:
    """Train PPO, or the variant ``algo`` names (its critic, ``critics.critic_class``), on ``env_id``.

    Random streams (``seed_streams``): init, actions, sensor noise, minibatch shuffle, env,
    evaluation. With ``run_dir`` the run checkpoints into RUN_DIR/checkpoint.npz every
    ``checkpoint_every`` iterations and keeps RUN_DIR/curve.csv and episodes.csv current, holding
    the folder's lock (``resume.TrainingRun``); ``resume=True`` continues from the checkpoint if
    there is one.
    ``stop_after_iterations`` ends early (as if killed after a checkpoint), for tests of resume.
    ``critic_cls`` overrides the registry (tests). Returns the curve (one row per iteration), the
    finished episodes, the evaluation returns and the final agent / normaliser.
    """
    critic_cls = critic_cls or critic_class(algo)
    rs = seed_streams(seed)
    env = make_env(env_id, cfg.observe)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = make_agent(obs_dim, act_dim, cfg, rs["init"], critic_cls, **(critic_kwargs or {}))
    opt = make_optimizer(agent, cfg)
    runner = EnvRunner(env, cfg, int(rs["env"].integers(2**31 - 1)), rs["noise"])
    signature = run_signature(env_id, algo, seed, cfg, agent.critic)
    rngs = {"act": rs["act"], "shuffle": rs["shuffle"]}
    tag = f"[{algo} {env_id} seed {seed}]"
    with contextlib.ExitStack() as cleanup:
        cleanup.callback(env.close)
        run = cleanup.enter_context(TrainingRun(run_dir, signature=signature, opt=opt, params=agent.params.data,
                                                rngs=rngs, runner=runner))
        state = run.start(resume)
        if state["resumed"]:
            agent.critic.load(state["state"])
            if log:
                log(f"{tag} resumed at iteration {state['iteration']} (step {state['global_step']})"
                    + ("" if state["env_exact"] else "; the env episode restarts (not MuJoCo)"))
        curve, episodes, global_step = state["curve"], state["episodes"], state["global_step"]
        n_iter = cfg.num_iterations
        t_start = time.perf_counter() - state["wall_time"]
        t_session, it_session = time.perf_counter(), 0
        for iteration in range(state["iteration"] + 1, n_iter + 1):
            t0 = time.perf_counter()
            if cfg.anneal_lr:
                opt.set_lr_fraction(1.0 - (iteration - 1.0) / n_iter)
            ro = runner.collect(agent, cfg.num_steps, rngs["act"], step0=global_step)
            global_step += cfg.num_steps
            episodes.extend(ro.episodes)
            t1 = time.perf_counter()
            if not np.isfinite(ro.rewards).all():
                raise DivergenceError(algo, seed, len(episodes), f"non-finite reward in the rollout of "
                                      f"iteration {iteration} (step {global_step}) of {env_id}")
            adv, ret, pred_old = agent.critic.targets(ro, cfg)
            stats = ppo_update(agent, opt, ro, adv, ret, pred_old, cfg, rngs["shuffle"])
            t2 = time.perf_counter()
            if not (np.isfinite(agent.params.data).all() and np.isfinite(stats["loss"])):
                raise DivergenceError(algo, seed, len(episodes), f"non-finite parameters or loss at "
                                      f"iteration {iteration} (step {global_step}) of {env_id}")
            row = {"iteration": iteration, "global_step": global_step, "wall_time": time.perf_counter() - t_start,
                   "sps": cfg.num_steps / (t2 - t0), "rollout_s": t1 - t0, "update_s": t2 - t1,
                   "lr": opt.groups[0].lr, "episodes": len(episodes), "return_recent": recent_return(episodes),
                   "explained_variance": explained_variance(pred_old, ret), **stats,
                   **agent.critic.iteration_stats()}
            curve.append(row)
            it_session += 1
            if log:
                log(f"{tag} iter {iteration}/{n_iter} step {global_step} sps {row['sps']:.0f} "
                    f"{progress_text(row['wall_time'], t_session, it_session, n_iter - iteration)} "
                    f"return(last10) {return_text(row['return_recent'])} "
                    f"pl {stats['policy_loss']:+.4f} vl {stats['value_loss']:.4f} kl {stats['approx_kl']:.4f} "
                    f"clip {stats['clipfrac']:.3f}")
            if iteration % checkpoint_every == 0 or iteration == n_iter:
                run.save({"iteration": iteration, "global_step": global_step, "wall_time": row["wall_time"]},
                         curve, episodes, agent.critic.state())
            if stop_after_iterations is not None and iteration >= stop_after_iterations:
                break
        finished = bool(curve) and curve[-1]["iteration"] == n_iter
        eval_returns, eval_lengths = [], []
        if eval_episodes > 0 and finished:
            if log:
                log(f"{tag} {evaluating_text(eval_episodes)}")
            eval_returns, eval_lengths = evaluate_policy(env, agent, runner.obs_norm, eval_episodes,
                                                         int(rs["eval"].integers(2**31 - 1)), cfg.noise, rs["eval"])
    return training_result(signature, curve, episodes, finished, (eval_returns, eval_lengths), agent,
                           runner.obs_norm)


def restore_agent(checkpoint_path: str):
    """(agent, obs_normaliser, meta) rebuilt from a checkpoint of ``train``, e.g. to analyse a trained policy.

    The env id, config, algorithm (hence critic class) and critic arguments come from the
    checkpoint's signature; the normaliser is frozen (update=False). CheckpointError if the file
    cannot be read.
    """
    meta, arrays = load_checkpoint(checkpoint_path, required=("params", "obs_mean", "obs_var"))
    try:
        sig = meta["signature"]
        c = dict(sig["config"])
        c["hidden"] = tuple(c["hidden"])
        cfg = PPOConfig(**c)
        critic_cls, critic_kwargs = critic_class(sig["algo"]), sig["critic"]
        env = make_env(sig["env_id"], cfg.observe)
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {checkpoint_path} cannot be read ({type(e).__name__}: {e})") from None
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    agent = make_agent(obs_dim, act_dim, cfg, np.random.default_rng(0), critic_cls, **critic_kwargs)
    agent.params.data[...] = arrays["params"]
    agent.critic.load(join_arrays(meta.get("critic_state", {}), arrays, "state_"))
    agent.fused.refresh()
    norm = ObservationNormalizer((obs_dim,), clip=cfg.obs_clip)
    norm.rms.load({"mean": arrays["obs_mean"], "var": arrays["obs_var"], "count": meta["runner"]["obs_count"]})
    norm.update = False
    return agent, norm, meta
