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
``rollout`` (collecting a batch) <- this module: the config, the agent, the update and ``PPO``,
what ``loop.train_loop`` trains with the critic it is given. The algorithm table ``algos`` names
the PPO-family algorithms by their critics and trains them (``algos.train``).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .common import ProtocolError, is_library_object, run_signature, training_streams
from .critics import MLPCritic
from .envs import describe
from .distributions import gaussian_entropy, gaussian_log_prob, gaussian_log_prob_grads
from .observe import OBSERVATIONS
from .losses import TRUNCATIONS, clipped_surrogate_loss, explained_variance, normalize_advantages
from .nn import MLP, SQRT2, FlatParams, FusedMLPs, ParamLayout
from .optim import Adam, ParamGroup
from .rollout import EnvRunner, Rollout

__all__ = ["PPOConfig", "ADV_NORMS", "GaussianActor", "Agent", "make_agent", "make_optimizer",
           "ppo_loss_and_grad", "ppo_update", "checked_targets", "checked_value_loss", "PPO"]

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
      truncation  what a time-limit cut does to GAE (``returns.gae``): "cut" (the authors' proper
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
    """Actor and critic sharing one flat parameter vector, plus the fused rollout network.

    A ``rollout.Policy``: one fused forward per step gives mu and the critic's heads together.
    """
    params: FlatParams
    actor: GaussianActor
    critic: object
    fused: FusedMLPs
    obs_dim: int
    act_dim: int
    n_heads: int

    values_after = False                  # the heads come with the action

    @property
    def log_std(self) -> np.ndarray:
        """log sigma of the policy (a view of the actor's parameter)."""
        return self.actor.log_std

    def begin(self) -> None:
        """Pack the current parameters into the fused network (once per rollout or episode)."""
        self.fused.refresh()

    def initial_state(self, n: int) -> None:
        """None: a feed-forward policy has no state."""
        return None

    def act(self, obs: np.ndarray, start: np.ndarray, state=None):
        """(mu [n, A], heads [n, H], state) at obs [n, D]: one fused forward."""
        out = self.fused.forward1(obs[0])[None] if obs.shape[0] == 1 else self.fused.forward1(obs)   # _forward
        A = self.act_dim
        return out[:, :A], out[:, A:], state

    def heads(self, obs: np.ndarray) -> np.ndarray:
        """The critic's heads at obs [k, D] (the fused forward's last H outputs)."""
        return self._forward(obs)[:, self.act_dim:]

    def _forward(self, obs: np.ndarray) -> np.ndarray:
        """The fused outputs at obs [k, D]; one row goes through as a vector: the same numbers (a
        matrix-vector product either way) with less overhead than a one-row matrix."""
        return self.fused.forward1(obs[0])[None] if obs.shape[0] == 1 else self.fused.forward1(obs)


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
    v_loss = checked_value_loss(agent, agent.critic.value_loss_and_grad(ro, idx, obs_mb, ret_mb, pred_old_mb, cfg,
                                                                         cfg.vf_coef), obs_mb, ret_mb, pred_old_mb)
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


def checked_targets(critic, out, ro: Rollout) -> tuple:
    """``critic.targets(ro, cfg)``'s output ``out``: (advantages, returns, predictions), each of shape
    (T,) for the T steps of ``ro``, returned as they came; ProtocolError naming the critic and what
    was expected otherwise, and (a user's critic) for non-finite targets of a finite rollout."""
    name, T = type(critic).__name__, ro.rewards.shape[0]
    if not (isinstance(out, (tuple, list)) and len(out) == 3):
        raise ProtocolError(f"critic {name}.targets returned {describe(out)}, expected a tuple (advantages, "
                            f"returns, predictions) of arrays of shape ({T},)")
    for what, x in zip(("advantages", "returns", "predictions"), out):
        if not (isinstance(x, np.ndarray) and x.shape == (T,) and x.dtype.kind in "fiu"):
            raise ProtocolError(f"critic {name}.targets returned {what} that are {describe(x)}, expected an "
                                f"array of shape ({T},) of real numbers: one per step of the rollout")
    if not is_library_object(critic) and not all(np.isfinite(x).all() for x in out):
        if all(np.isfinite(a).all() for a in (ro.rewards, ro.heads, ro.next_heads)):
            what = next(w for w, x in zip(("advantages", "returns", "predictions"), out) if not np.isfinite(x).all())
            raise ProtocolError(f"critic {name}.targets returned non-finite {what} for a rollout of finite "
                                f"rewards and critic outputs, expected finite numbers")
    return tuple(out)


def checked_value_loss(agent: Agent, v_loss, obs_mb, ret_mb, pred_old_mb):
    """The critic's minibatch value loss ``v_loss`` as it came, if it is a real number (finite, for a
    user's critic on finite inputs and parameters); ProtocolError naming the critic otherwise."""
    critic = agent.critic
    if v_loss.__class__ is not float and not (isinstance(v_loss, numbers.Real) and not isinstance(v_loss, bool)):
        raise ProtocolError(f"critic {type(critic).__name__}.value_loss_and_grad returned {describe(v_loss)}, "
                            f"expected a real number (the minibatch's value loss)")
    if not math.isfinite(v_loss) and not is_library_object(critic) and all(
            np.isfinite(a).all() for a in (obs_mb, ret_mb, pred_old_mb, agent.params.data)):
        raise ProtocolError(f"critic {type(critic).__name__}.value_loss_and_grad returned {v_loss!r} for a "
                            f"finite minibatch and parameters, expected a finite number")
    return v_loss


# ------------------------------------------------------------------------------ the algorithm
class PPO:
    """PPO with critic ``critic_cls`` (``critics.Critic``), as a ``loop.Algorithm``, named ``name``.

    Random streams (``common.training_streams``): init, actions, sensor noise, minibatch shuffle, env,
    evaluation. One env (``rollout.EnvRunner``); one iteration collects ``cfg.num_steps`` steps,
    computes the critic's targets and runs ``ppo_update``; a curve row per iteration holds the
    update's means, the explained variance and the critic's ``iteration_stats``. ``name`` is what the
    signature records and the log shows; ``fit_config(cfg, obs_dim, act_dim)``, if given, sets the
    config from the env's dimensions before the agent is built (the larger PPO's widths).
    """

    unit, rows_every, time_columns = "iteration", 1, ("sps", "rollout_s", "update_s")

    def __init__(self, env_id: str, cfg: PPOConfig, seed: int, *, name: str, critic_cls,
                 critic_kwargs: Optional[dict] = None, fit_config=None):
        if not isinstance(cfg, PPOConfig):
            raise TypeError(f"cfg must be a PPOConfig, got {type(cfg).__name__}")
        rs = training_streams(seed)
        self.runner = EnvRunner.from_config(env_id, cfg, rs["env"], rs["noise"])
        obs_dim, act_dim = self.runner.obs_dim, self.runner.act_dim
        if fit_config is not None:
            cfg = fit_config(cfg, obs_dim, act_dim)
        self.agent = make_agent(obs_dim, act_dim, cfg, rs["init"], critic_cls, **(critic_kwargs or {}))
        self.opt = make_optimizer(self.agent, cfg)
        self.name, self.env_id, self.seed, self.cfg = name, env_id, int(seed), cfg
        self.signature = run_signature(env_id, name, seed, cfg, self.agent.critic)
        self.rngs, self.eval_rng = {"act": rs["act"], "shuffle": rs["shuffle"]}, rs["eval"]
        self.num_updates, self.steps_per_update = cfg.num_iterations, cfg.num_steps
        self._row = {}

    def collect(self, step0: int) -> Rollout:
        """One rollout of the one env (``EnvRunner.collect``), its env axis dropped."""
        return self.runner.collect(self.agent, self.cfg.num_steps, self.rngs["act"], step0).env(0)

    def update(self, ro: Rollout) -> float:
        """The critic's targets, then ``ppo_update``; keeps the row's statistics, returns the mean loss."""
        critic = self.agent.critic
        adv, ret, pred_old = checked_targets(critic, critic.targets(ro, self.cfg), ro)
        stats = ppo_update(self.agent, self.opt, ro, adv, ret, pred_old, self.cfg, self.rngs["shuffle"])
        extra = critic.iteration_stats()
        if not isinstance(extra, dict):
            raise ProtocolError(f"critic {type(critic).__name__}.iteration_stats returned {describe(extra)}, "
                                f"expected a dict of the curve row's extra columns")
        self._row = {"explained_variance": explained_variance(pred_old, ret), **stats, **extra}
        return stats["loss"]

    def row_stats(self) -> dict:
        """The last update's statistics (a row per iteration)."""
        return self._row

    def log_text(self, row: dict) -> str:
        """The end of an iteration line: losses, KL, clip fraction."""
        return (f"pl {row['policy_loss']:+.4f} vl {row['value_loss']:.4f} kl {row['approx_kl']:.4f} "
                f"clip {row['clipfrac']:.3f}")

    def state(self) -> dict:
        """The critic's carried state (R-PPO's last V^beta)."""
        return self.agent.critic.state()

    def load(self, d: dict) -> None:
        """Restore ``state()``."""
        self.agent.critic.load(d)
