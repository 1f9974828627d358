"""PPO with a recurrent (GRU) policy: the paper's recurrent-policy baselines, in NumPy with manual BPTT.

The paper compares R-PPO with "PPO with an LSTM" in two versions: one that processes one trajectory
per update, and one that uses PPO's buffer with the gradient cut after 5 steps. Both are here, with a
GRU (the authors' code used a GRU for this baseline).

Network (``GRUGaussianActor``): the normalised (noisy) observation x_t feeds a GRU,

    z_t = sigmoid(x_t W_z + h'_{t-1} U_z + b_z),   r_t = sigmoid(x_t W_r + h'_{t-1} U_r + b_r),
    n_t = tanh(x_t W_n + (r_t * h'_{t-1}) U_n + b_n),   h_t = (1 - z_t) * h'_{t-1} + z_t * n_t,

with h'_{t-1} = 0 at an episode start and h_{t-1} otherwise (the hidden state is reset when an episode
begins); the policy is pi(a | h_t) = N(h_t W_mu + b_mu, diag(sigma^2)) with a state-independent
log sigma. These are the equations of ``rvf_tabular.learners.gru`` (Cho et al. 2014), in row-vector form and
vectorised over a batch of sequences; that module's cell is not reused because it reads one-hot
observation ids with one parameter set per seed, while here inputs are real vectors and the batch is
over sequences of one network. Init: W = [W_z W_r W_n] and U = [U_z U_r U_n] orthogonal (gain 1),
biases 0 (as the recurrent base of pytorch-a2c-ppo-acktr), mean head orthogonal with gain 0.01 and
log sigma 0 (as ``ppo.GaussianActor``).

The value function is ``critics.MLPCritic``: a 64-64 tanh MLP on the current observation (not recurrent),
trained with PPO's clipped value loss on GAE targets, exactly as in PPO.

Training variants (``RecurrentPPOConfig.variant``), both on PPO's 2048-step rollouts of one env with
10 epochs, the clipped surrogate, GAE, Adam with one joint gradient clip and lr annealing:
  "episode"  (a) full BPTT over whole trajectories: the rollout is cut at episode starts into its
             trajectories, each processed from its start (hidden state 0; the first one continues from
             the stored hidden state of the rollout's first step, detached). Each epoch splits the
             shuffled trajectories into min(``seq_minibatches``, #trajectories) minibatches of whole
             trajectories, one gradient step each. The default 32 (PPO's minibatch count) means one
             trajectory per update whenever the rollout holds at most 32 of them (episodes of 64+
             steps); ``seq_minibatches=1`` is the whole rollout per gradient step, which is what
             pytorch-a2c-ppo-acktr's recurrent PPO does with one env.
  "window"   (b) PPO's buffer: 32 shuffled minibatches of single steps; each step t re-runs the GRU
             over its previous ``bptt_steps`` (5) steps t-4..t from the hidden state stored in the
             rollout at step t-4 (detached), so the gradient is truncated after 5 steps (like
             R-PPO's window); a reset inside the window restarts from 0.

Pieces: ``gru_sequence_forward`` / ``gru_sequence_backward`` (the cell over a batch of sequences and its
BPTT), ``GRUGaussianActor``, ``episode_batch`` / ``window_batch`` (which steps each gradient step
re-runs), ``recurrent_ppo_loss_and_grad``, ``train_recurrent_ppo``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .common import run_signature, training_streams
from .critics import MLPCritic
from .distributions import gaussian_entropy, gaussian_log_prob, gaussian_log_prob_grads
from .losses import clipped_surrogate_loss, explained_variance, normalize_advantages
from .nn import MLP, FlatParams, ParamLayout, orthogonal_init
from .ppo import PPOConfig, checked_targets, make_optimizer
from .rollout import EnvRunner, Rollout
from .rppo import sigmoid, window_indices

__all__ = ["RecurrentPPOConfig", "VARIANTS", "gru_sequence_forward", "gru_sequence_backward",
           "GRUGaussianActor", "RecurrentAgent", "make_recurrent_agent", "SequenceBatch",
           "episode_batch", "window_batch", "trajectory_bounds", "minibatches", "recurrent_ppo_loss_and_grad",
           "recurrent_ppo_update", "RecurrentPPO"]

VARIANTS = ("episode", "window")


@dataclass(frozen=True)
class RecurrentPPOConfig(PPOConfig):
    """PPOConfig plus the recurrent policy's settings (``hidden`` stays the critic's MLP widths).

    gru_hidden      GRU width H (default 64)
    variant         "episode" (a) or "window" (b), see the module docstring
    bptt_steps      the window length N of "window" (default 5)
    seq_minibatches at most this many minibatches of whole trajectories per epoch in "episode" (default 32)
    """
    gru_hidden: int = 64
    variant: str = "window"
    bptt_steps: int = 5
    seq_minibatches: int = 32

    def __post_init__(self):
        super().__post_init__()
        if isinstance(self.gru_hidden, bool) or not isinstance(self.gru_hidden, int) or self.gru_hidden < 1:
            raise ValueError(f"gru_hidden must be an integer >= 1, got {self.gru_hidden!r}")
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if isinstance(self.bptt_steps, bool) or not isinstance(self.bptt_steps, int) or not 1 <= self.bptt_steps <= self.num_steps:
            raise ValueError(f"bptt_steps must be an integer in [1, num_steps={self.num_steps}], got {self.bptt_steps!r}")
        if isinstance(self.seq_minibatches, bool) or not isinstance(self.seq_minibatches, int) or self.seq_minibatches < 1:
            raise ValueError(f"seq_minibatches must be an integer >= 1, got {self.seq_minibatches!r}")


# ------------------------------------------------------------------------------ the GRU cell
def gru_sequence_forward(Wx, U, b, x, h0, reset, active):
    """The GRU over L steps of B sequences (module docstring), row-vector form, gates ordered z, r, n.

    h'_{t-1} = 0 where reset[t] else h_{t-1};  h_t = (1 - z_t) h'_{t-1} + z_t n_t where active[t],
    h_t = h_{t-1} where not active[t] (a padding step passes the state through unchanged).
    Shapes: Wx[I, 3H], U[H, 3H], b[3H], x[L, B, I], h0[B, H], reset / active [L, B] bool.
    Returns (hs[L, B, H], cache for ``gru_sequence_backward``).
    """
    L, B, _ = x.shape
    H = U.shape[0]
    ax = x.reshape(L * B, -1) @ Wx
    ax += b
    ax = ax.reshape(L, B, 3 * H)
    hs = np.empty((L, B, H), dtype=ax.dtype)
    hp_all, z_all, r_all, n_all = (np.empty_like(hs) for _ in range(4))
    h = h0.astype(ax.dtype, copy=False)
    any_reset = reset.any(axis=1).tolist()           # skip the masks where they change nothing
    all_active = active.all(axis=1).tolist()
    Uzr, Un = U[:, :2 * H], U[:, 2 * H:]
    for t in range(L):
        hp = np.where(reset[t][:, None], 0.0, h).astype(ax.dtype, copy=False) if any_reset[t] else h
        a = ax[t]
        zr = sigmoid(a[:, :2 * H] + hp @ Uzr)
        z, r = zr[:, :H], zr[:, H:]
        n = np.tanh(a[:, 2 * H:] + (r * hp) @ Un)
        hn = hp + z * (n - hp)                       # (1 - z) h' + z n
        h = hn if all_active[t] else np.where(active[t][:, None], hn, h)
        hs[t], hp_all[t], z_all[t], r_all[t], n_all[t] = h, hp, z, r, n
    cache = {"x": x, "hp": hp_all, "z": z_all, "r": r_all, "n": n_all, "reset": reset, "active": active}
    return hs, cache


def gru_sequence_backward(U, cache, dhs):
    """BPTT through ``gru_sequence_forward``: dhs[L, B, H] = dL/dh_t from the heads -> gradients.

    Going back from t = L-1: dh = dhs[t] + (carry from t+1); inside the cell
    dn = dh z, dz = dh (n - h'), dh' = dh (1 - z) + (dn (1-n^2) U_n^T) r + [da_z, da_r] U_{zr}^T,
    da_z = dz z (1 - z), da_r = ((dn (1-n^2) U_n^T) h') r (1 - r); the carry is dh' (0 across a
    reset), dh unchanged across an inactive step. Returns (dWx[I, 3H], dU[H, 3H], db[3H], dh0[B, H]).
    """
    x, hp_all, z_all, r_all, n_all = cache["x"], cache["hp"], cache["z"], cache["r"], cache["n"]
    reset, active = cache["reset"], cache["active"]
    L, B, H = hp_all.shape
    da_all = np.zeros((L, B, 3 * H), dtype=hp_all.dtype)
    dU = np.zeros_like(U)
    Uzr_T, Un_T = U[:, :2 * H].T, U[:, 2 * H:].T
    carry = np.zeros((B, H), dtype=hp_all.dtype)
    any_reset = reset.any(axis=1).tolist()
    all_active = active.all(axis=1).tolist()
    for t in range(L - 1, -1, -1):
        dh = dhs[t] + carry
        hp, z, r, n = hp_all[t], z_all[t], r_all[t], n_all[t]
        act = active[t][:, None]
        dh_c = dh if all_active[t] else np.where(act, dh, 0.0)     # what enters the cell
        dan = dh_c * z * (1.0 - n * n)
        drh = dan @ Un_T
        daz = dh_c * (n - hp) * z * (1.0 - z)
        dar = drh * hp * r * (1.0 - r)
        dazr = np.concatenate([daz, dar], axis=1)
        dhp = dh_c * (1.0 - z) + drh * r + dazr @ Uzr_T
        dU[:, :2 * H] += hp.T @ dazr
        dU[:, 2 * H:] += (r * hp).T @ dan
        da_all[t, :, :2 * H] = dazr
        da_all[t, :, 2 * H:] = dan
        if any_reset[t]:
            dhp = np.where(reset[t][:, None], 0.0, dhp)   # h' = 0 at a reset: nothing reaches h_{t-1}
        carry = dhp if all_active[t] else np.where(act, dhp, dh)
    da = da_all.reshape(L * B, 3 * H)
    dWx = x.reshape(L * B, -1).T @ da
    return dWx, dU, da.sum(axis=0), carry


# ----------------------------------------------------------------------------------- networks
class GRUGaussianActor:
    """pi(a | h_t) = N(h_t W_mu + b_mu, diag(sigma^2)), h_t the GRU state (module docstring)."""

    def __init__(self, layout: ParamLayout, obs_dim: int, act_dim: int, gru_hidden: int = 64):
        H = int(gru_hidden)
        self.obs_dim, self.act_dim, self.H = int(obs_dim), int(act_dim), H
        layout.add("actor/gru/Wx", (obs_dim, 3 * H))
        layout.add("actor/gru/U", (H, 3 * H))
        layout.add("actor/gru/b", (3 * H,))
        self.head = MLP(layout, "actor/mu", [H, act_dim])       # one linear layer
        layout.add("actor_log_std", (act_dim,))

    def bind(self, params: FlatParams):
        self.Wx, self.U, self.b = (params.view(f"actor/gru/{k}") for k in ("Wx", "U", "b"))
        self.gWx, self.gU, self.gb = (params.grad_view(f"actor/gru/{k}") for k in ("Wx", "U", "b"))
        self.head.bind(params)
        self.log_std = params.view("actor_log_std")
        self.g_log_std = params.grad_view("actor_log_std")

    def init(self, rng: np.random.Generator):
        dt = self.Wx.dtype
        self.Wx[...] = orthogonal_init(rng, self.obs_dim, 3 * self.H, 1.0, dt)
        self.U[...] = orthogonal_init(rng, self.H, 3 * self.H, 1.0, dt)
        self.b[...] = 0.0
        self.head.init(rng, [0.01])
        self.log_std[...] = 0.0

    def step(self, x: np.ndarray, h: np.ndarray, reset: np.ndarray):
        """One step for B envs: (h_t [B, H], mu_t [B, A]) from x_t [B, I], h_{t-1} [B, H], reset [B]."""
        hs, _ = gru_sequence_forward(self.Wx, self.U, self.b, x[None], h, reset[None],
                                     np.ones((1, x.shape[0]), bool))
        return hs[0], self.head.forward(hs[0])[0]

    def forward(self, batch: "SequenceBatch"):
        """Means at the batch's output positions: (mu [M, A], caches)."""
        hs, cache = gru_sequence_forward(self.Wx, self.U, self.b, batch.x, batch.h0, batch.reset,
                                         batch.active)
        h_out = hs[batch.out_mask]                                # [M, H], row-major (step, sequence)
        mean, head_cache = self.head.forward(h_out)
        return mean, (cache, head_cache, hs.shape)

    def backward(self, batch: "SequenceBatch", caches, dmean: np.ndarray) -> np.ndarray:
        """Write dL/d(GRU, head) given dmean = dL/dmu [M, A]; returns dL/dh0 (dropped in training)."""
        cache, head_cache, shape = caches
        dh_out = self.head.backward(head_cache, dmean, need_dx=True)
        dhs = np.zeros(shape, dtype=dh_out.dtype)
        dhs[batch.out_mask] = dh_out
        dWx, dU, db, dh0 = gru_sequence_backward(self.U, cache, dhs)
        self.gWx[...], self.gU[...], self.gb[...] = dWx, dU, db
        return dh0


@dataclass
class RecurrentAgent:
    """GRU actor and MLP critic in one flat parameter vector (group "main").

    A ``rollout.Policy`` with a recurrent state (h [n, H]); the critic's V runs after a rollout,
    over all its states at once (``values_after``).
    """
    params: FlatParams
    actor: GRUGaussianActor
    critic: MLPCritic
    obs_dim: int
    act_dim: int

    n_heads = 1                           # V
    values_after = True

    @property
    def log_std(self) -> np.ndarray:
        """log sigma of the policy (a view of the actor's parameter)."""
        return self.actor.log_std

    def begin(self) -> None:
        """Nothing to prepare: the GRU runs on the parameters themselves."""

    def initial_state(self, n: int) -> np.ndarray:
        """h = 0 for n fresh envs."""
        return np.zeros((n, self.actor.H), self.params.dtype)

    def act(self, obs: np.ndarray, start: np.ndarray, state: np.ndarray):
        """(mu [n, A], None, h_t) from obs [n, D], the episode starts and h_{t-1} (``GRUGaussianActor.step``)."""
        h, mu = self.actor.step(obs, state, start)
        return mu, None, h

    def heads(self, obs: np.ndarray) -> np.ndarray:
        """V at obs [k, D]: [k, 1]."""
        return self.critic.v.forward(obs)[0]


def make_recurrent_agent(obs_dim: int, act_dim: int, cfg: RecurrentPPOConfig,
                         rng: np.random.Generator) -> RecurrentAgent:
    """Declare actor then critic, allocate in ``cfg.dtype``, initialise (actor first, as ppo.make_agent)."""
    layout = ParamLayout()
    actor = GRUGaussianActor(layout, obs_dim, act_dim, cfg.gru_hidden)
    critic = MLPCritic(layout, obs_dim, cfg)
    params = layout.allocate(np.dtype(cfg.dtype))
    actor.bind(params)
    critic.bind(params)
    actor.init(rng)
    critic.init(rng)
    return RecurrentAgent(params, actor, critic, obs_dim, act_dim)


# ----------------------------------------------------------------------- what an update re-runs
@dataclass
class SequenceBatch:
    """B sequences of L steps to re-run, and which of their steps produce an output.

    x[L, B, I], h0[B, H] (stored, detached), reset / active / out_mask [L, B]; ``idx`` [M] are the
    rollout steps of the outputs, in the row-major order of ``out_mask`` (step, then sequence).
    """
    x: np.ndarray
    h0: np.ndarray
    reset: np.ndarray
    active: np.ndarray
    out_mask: np.ndarray
    idx: np.ndarray


def window_batch(ro_obs, starts, h_prev, idx, n: int) -> SequenceBatch:
    """Variant (b): step t re-runs steps t-n+1..t (those >= 0) from the stored state h_{t-n} (detached).

    ``h_prev[k]`` is the GRU state entering rollout step k (h_{k-1}, before the reset); the output is
    the last step of each window.
    """
    K, active = window_indices(np.asarray(idx), n)
    k0 = np.maximum(idx - (n - 1), 0)
    out = np.zeros_like(active)
    out[-1] = True
    return SequenceBatch(ro_obs[K], h_prev[k0], starts[K] & active, active, out, np.asarray(idx))


def trajectory_bounds(starts: np.ndarray) -> np.ndarray:
    """Start indices of the rollout's trajectories: step 0 and every episode start (sorted)."""
    s = np.flatnonzero(starts)
    return s if s.size and s[0] == 0 else np.r_[0, s]


def episode_batch(ro_obs, starts, h_prev, seg_starts, seg_ends) -> SequenceBatch:
    """Variant (a): whole trajectories [seg_starts[j], seg_ends[j]) padded into one batch, full BPTT.

    Each starts from the state stored at its first step (0 after the reset at an episode start);
    every real step produces an output; padding steps are inactive.
    """
    lengths = seg_ends - seg_starts
    L = int(lengths.max())
    pos = np.arange(L)[:, None]
    active = pos < lengths[None, :]
    K = np.where(active, seg_starts[None, :] + pos, 0)
    return SequenceBatch(ro_obs[K], h_prev[seg_starts], starts[K] & active, active, active.copy(),
                         K[active])


# ------------------------------------------------------------------------------------ update
def recurrent_ppo_loss_and_grad(agent: RecurrentAgent, ro: Rollout, batch: SequenceBatch,
                                adv: np.ndarray, ret: np.ndarray, pred_old: np.ndarray,
                                cfg: RecurrentPPOConfig) -> dict:
    """PPO's loss on the outputs of one sequence batch, with the gradient by BPTT (into params.grad).

    L = L^CLIP(r) + c_v L^V - c_e H[pi],  r_i = exp(log pi(a_i | h_i) - log pi_old(a_i | h_i)), h_i from
    re-running the GRU over the batch; ``adv`` / ``ret`` / ``pred_old`` are indexed by rollout step.
    """
    actor, idx = agent.actor, batch.idx
    mean, caches = actor.forward(batch)
    logp, z = gaussian_log_prob(ro.actions[idx], mean, actor.log_std)
    logratio = logp - ro.logp[idx]
    ratio = np.exp(logratio)
    a = adv[idx]
    if cfg.adv_norm == "minibatch":
        a = normalize_advantages(a, 1e-8)
    pg_loss, dratio = clipped_surrogate_loss(ratio, a, cfg.clip_coef)
    dmean, dlog_std = gaussian_log_prob_grads(z, actor.log_std, dratio * ratio)
    actor.backward(batch, caches, dmean)
    actor.g_log_std[...] = dlog_std - cfg.ent_coef
    entropy = gaussian_entropy(actor.log_std)
    v_loss = agent.critic.value_loss_and_grad(ro, idx, ro.obs[idx], ret[idx], pred_old[idx], cfg,
                                              cfg.vf_coef)
    n = idx.shape[0]
    s = float(np.add.reduce(logratio))
    return {"loss": pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss, "policy_loss": pg_loss,
            "value_loss": v_loss, "entropy": entropy,
            "approx_kl": (float(np.add.reduce(ratio)) - n - s) / n,
            "clipfrac": float(np.count_nonzero(np.abs(ratio - 1.0) > cfg.clip_coef)) / n}


def minibatches(ro: Rollout, h_prev: np.ndarray, cfg: RecurrentPPOConfig, rng: np.random.Generator):
    """The SequenceBatches of one epoch: shuffled single-step windows (b) or whole trajectories (a)."""
    T = ro.obs.shape[0]
    if cfg.variant == "window":
        perm = rng.permutation(T)
        mb = cfg.minibatch_size
        for s in range(0, T - mb + 1, mb):
            yield window_batch(ro.obs, ro.episode_start, h_prev, perm[s:s + mb], cfg.bptt_steps)
    else:
        seg_s = trajectory_bounds(ro.episode_start)
        seg_e = np.r_[seg_s[1:], T]
        order = rng.permutation(seg_s.size)
        for part in np.array_split(order, min(cfg.seq_minibatches, seg_s.size)):
            part = np.sort(part)
            yield episode_batch(ro.obs, ro.episode_start, h_prev, seg_s[part], seg_e[part])


def recurrent_ppo_update(agent, opt, ro, h_prev, adv, ret, pred_old, cfg, rng) -> dict:
    """``update_epochs`` epochs over ``minibatches``; one Adam step per batch. Returns mean diagnostics."""
    dt = agent.params.dtype
    if cfg.adv_norm == "batch":
        adv = normalize_advantages(np.asarray(adv, np.float64), 1e-5)
    adv, ret, pred_old = adv.astype(dt), ret.astype(dt), pred_old.astype(dt)
    keys = ("loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac")
    sums, n = dict.fromkeys(keys + ("grad_norm",), 0.0), 0
    for _ in range(cfg.update_epochs):
        for batch in minibatches(ro, h_prev, cfg, rng):
            info = recurrent_ppo_loss_and_grad(agent, ro, batch, adv, ret, pred_old, cfg)
            norms = opt.step(agent.params.data, agent.params.grad)
            for k in keys:
                sums[k] += info[k]
            sums["grad_norm"] += norms.get("joint", float("nan"))
            n += 1
    return {k: v / n for k, v in sums.items()}


# ----------------------------------------------------------------------------- the algorithm
class RecurrentPPO:
    """PPO with the GRU policy (variant ``cfg.variant``) as a ``loop.Algorithm``, named gru_ppo_VARIANT.

    Random streams from ``common.training_streams``: init, act, noise, shuffle, env, eval. One env
    (``rollout.EnvRunner``, stepped with ``step``); the GRU state entering the next rollout is the carried state
    (checkpoint entry gru_h). Evaluation runs on the training env.
    """

    unit, rows_every, time_columns = "iteration", 1, ("sps", "rollout_s", "update_s")

    def __init__(self, env_id: str, cfg: RecurrentPPOConfig, seed: int, *, name: str):
        if not isinstance(cfg, RecurrentPPOConfig):
            raise TypeError(f"cfg must be a RecurrentPPOConfig, got {type(cfg).__name__}")
        rs = training_streams(seed)
        self.runner = EnvRunner.from_config(env_id, cfg, rs["env"], rs["noise"])
        self.agent = make_recurrent_agent(self.runner.obs_dim, self.runner.act_dim, cfg, rs["init"])
        self.opt = make_optimizer(self.agent, cfg)
        self.name, self.env_id, self.seed, self.cfg = name, env_id, int(seed), cfg
        self.signature = run_signature(env_id, self.name, seed, cfg)
        self.rngs, self.eval_rng = {"act": rs["act"], "shuffle": rs["shuffle"]}, rs["eval"]
        self.num_updates, self.steps_per_update = cfg.num_iterations, cfg.num_steps
        self.h = self.agent.initial_state(1)
        self._row = {}

    def collect(self, step0: int) -> Rollout:
        """One rollout of the one env from the carried GRU state (``EnvRunner.collect``); the state
        entering each step is the rollout's ``states``, the one after it carried on."""
        ro = self.runner.collect(self.agent, self.cfg.num_steps, self.rngs["act"], step0, state=self.h)
        self.h = ro.final_state
        return ro.env(0)

    def update(self, ro: Rollout) -> float:
        """The critic's targets, then ``recurrent_ppo_update`` from the states the rollout recorded."""
        adv, ret, pred_old = checked_targets(self.agent.critic, self.agent.critic.targets(ro, self.cfg), ro)
        stats = recurrent_ppo_update(self.agent, self.opt, ro, ro.states, adv, ret, pred_old, self.cfg,
                                     self.rngs["shuffle"])
        self._row = {"explained_variance": explained_variance(pred_old, ret), **stats}
        return stats["loss"]

    def row_stats(self) -> dict:
        """The last update's statistics (a row per iteration)."""
        return self._row

    def log_text(self, row: dict) -> str:
        """The end of an iteration line: losses and KL."""
        return f"pl {row['policy_loss']:+.4f} vl {row['value_loss']:.4f} kl {row['approx_kl']:.4f}"

    def state(self) -> dict:
        """The GRU state carried into the next rollout (checkpoint entry gru_h)."""
        return {"gru_h": self.h}

    def load(self, d: dict) -> None:
        """Restore ``state()``."""
        self.h = np.array(d["gru_h"], dtype=self.agent.params.dtype).reshape(1, self.cfg.gru_hidden)
