"""GRU value predictor with manual backpropagation through time: the Y-chain's recurrent baseline.

A GRU (Cho et al. 2014; Chung et al. 2014) reads the observations ``x_t`` of an episode (one-hot ids,
or feature vectors: ``gru_stream`` on tasks with noisy observations) and a linear head predicts
the value at each step:

    z_t = sigmoid(W_z x_t + U_z h_{t-1} + b_z)          update gate
    r_t = sigmoid(W_r x_t + U_r h_{t-1} + b_r)          reset gate
    n_t = tanh(W_n x_t + U_n (r_t * h_{t-1}) + b_n)     candidate
    h_t = (1 - z_t) * h_{t-1} + z_t * n_t,   h_{-1} = 0
    v_t = w . h_t + c

Training (paper, "Hyper-parameter TOY MDP": 10 hidden units, learning rate 0.5, lambda 0.9): after
each episode, the lambda-returns ``G_t`` are computed from the GRU's own predictions of that episode
(``returns.lambda_returns``), held fixed (semi-gradient), and one SGD step is taken on
``1/2 mean_t (G_t - v_t)^2`` over the episode's steps (``loss="mean"``, the default reduction of
PyTorch's ``MSELoss``) or on ``1/2 sum_t (G_t - v_t)^2`` (``loss="sum"``, the per-transition scale of
the tabular learners), with the gradient from ``gru_backward``. With the paper's learning rate 0.5 the
summed loss diverges on the Y-chain (the head's step ``lr * T * |h|^2`` exceeds 2 for T = 6), so the
paper's rate must refer to a mean; ``"mean"`` is the default for that reason.

Every batch row (seed) has its own parameters; all rows run at once. Parameters are a dict of arrays
with a leading batch axis ``B``: ``W_* (B, H, I)``, ``U_* (B, H, H)``, ``b_* (B, H)``, ``w (B, H)``,
``c (B,)``; initialised as PyTorch does, uniform in ``[-1/sqrt(H), 1/sqrt(H)]``.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import DivergenceMonitor
from ..core.returns import lambda_returns
from ..core.rvf import sigmoid as _sig
from ..core.checks import check_rate
from ..processes.sampling import Episodes, TransitionStream, as_paths, check_paths, episodes_of, per_visit
from .output import LearnerOutput
from .registry import Kernel

__all__ = ["PARAM_NAMES", "gru_init", "gru_forward", "gru_predict", "gru_backward", "gru",
           "gru_stream", "GRU_KERNEL"]

PARAM_NAMES = ("W_z", "W_r", "W_n", "U_z", "U_r", "U_n", "b_z", "b_r", "b_n", "w", "c")
_INIT_KEY = 0x475255  # separates the GRU's initialisation streams from the episode streams of a seed


def gru_init(rngs, n_in: int, hidden: int) -> dict:
    """Parameters for ``len(rngs)`` rows, row ``b`` drawn from ``rngs[b]`` only (PyTorch's uniform init)."""
    if isinstance(hidden, bool) or not isinstance(hidden, (int, np.integer)) or hidden < 1:
        raise ValueError(f"hidden must be a positive integer, got {hidden!r}")
    k = 1.0 / np.sqrt(hidden)
    shapes = dict(W_z=(hidden, n_in), W_r=(hidden, n_in), W_n=(hidden, n_in), U_z=(hidden, hidden),
                  U_r=(hidden, hidden), U_n=(hidden, hidden), b_z=(hidden,), b_r=(hidden,), b_n=(hidden,),
                  w=(hidden,), c=())
    rows = []
    for rng in rngs:
        rows.append({name: rng.uniform(-k, k, size=shapes[name]) for name in PARAM_NAMES})
    return {name: np.stack([row[name] for row in rows]) for name in PARAM_NAMES}


def _input_grad(gW, da, obs, rows):
    """Add the gradient of ``W x_t`` into ``gW (B, H, I)`` given ``da = dL/d(W x_t) (B, N, H)``."""
    if obs.dtype.kind == "f":
        gW += np.einsum("bnh,bni->bhi", da, obs)
        return
    g = gW.transpose(0, 2, 1)  # view (B, I, H): W x_t reads column obs, so scatter-add into it
    for j in range(obs.shape[1]):
        g[rows, obs[:, j]] += da[:, j]


_BLOCK = 64  # steps whose input columns are computed at once (bounds the memory, not the values)


def _stacked(params: dict) -> dict:
    """The gates' parameters side by side: ``W (B, 3H, I)`` (z, r, n), ``U_zr (B, 2H, H)``, ``b_zr (B, 2H)``."""
    return dict(W=np.concatenate([params["W_z"], params["W_r"], params["W_n"]], axis=1),
                U_zr=np.concatenate([params["U_z"], params["U_r"]], axis=1),
                b_zr=np.concatenate([params["b_z"], params["b_r"]], axis=1), U_n=params["U_n"], b_n=params["b_n"],
                w=params["w"], c=params["c"], H=params["b_z"].shape[1])


def _input_block(S: dict, obs: np.ndarray) -> np.ndarray:
    """``W x_t`` of the three gates for a block of steps: ``obs (B, N, T)`` ids or ``(B, N, T, I)``
    features -> ``(B, N, T, 3H)``. Each entry is the same sum over the input axis as a per-step, per-gate
    ``einsum`` (it reduces over ``i`` only; ids select a column exactly)."""
    if obs.dtype.kind == "f":
        return np.einsum("bhi,bnti->bnth", S["W"], obs)
    B = obs.shape[0]
    return S["W"].transpose(0, 2, 1)[np.arange(B)[:, None, None], obs]


def _gru_cell(S: dict, xin: np.ndarray, hp: np.ndarray):
    """One GRU step on ``N`` sequences per row (module docstring's equations), from the step's input
    columns ``xin (B, N, 3H)`` (``_input_block``), the previous state ``hp (B, N, H)`` and the stacked
    parameters ``S`` (``_stacked``) -> ``(z, r, n, h)``. The z and r gates share one ``einsum`` and one
    sigmoid: each entry is the same sum over the hidden axis and the same elementwise operations as
    with one call per gate."""
    H = S["H"]
    zr = _sig(xin[..., :2 * H] + np.einsum("bhk,bnk->bnh", S["U_zr"], hp) + S["b_zr"][:, None])
    z, r = zr[..., :H], zr[..., H:]
    n = np.tanh(xin[..., 2 * H:] + np.einsum("bhk,bnk->bnh", S["U_n"], r * hp) + S["b_n"][:, None])
    h = (1.0 - z) * hp + z * n
    return z, r, n, h


def _gru_head(S: dict, h: np.ndarray) -> np.ndarray:
    """The linear head ``v = w . h + c``: ``h (B, N, H)`` -> ``(B, N)``."""
    return np.einsum("bh,bnh->bn", S["w"], h) + S["c"][:, None]


def gru_forward(params: dict, obs: np.ndarray):
    """Forward pass over ``obs (B, N, T)`` observation ids, or ``(B, N, T, I)`` feature vectors (``N``
    sequences per row, each row with its own parameters). Returns ``(values (B, N, T), cache)``."""
    B, N, T = obs.shape[:3]
    S = _stacked(params)
    h = np.zeros((B, N, S["H"]))
    cache = dict(obs=obs, h=[h], z=[], r=[], n=[])
    values = np.empty((B, N, T))
    for t in range(T):
        if t % _BLOCK == 0:
            xin = _input_block(S, obs[:, :, t:t + _BLOCK])
        hp = h
        z, r, n, h = _gru_cell(S, xin[:, :, t % _BLOCK], hp)
        values[:, :, t] = _gru_head(S, h)
        cache["h"].append(h)
        cache["z"].append(z)
        cache["r"].append(r)
        cache["n"].append(n)
    return values, cache


def gru_predict(params: dict, obs: np.ndarray, lengths=None) -> np.ndarray:
    """``gru_forward``'s values without its backward cache (evaluation only): ``(B, N, T)``.

    ``lengths (N,)`` or ``(B, N)``: the steps of each sequence that are wanted; the values after a
    sequence's end are 0. The sequences run as one flat batch of (row, sequence) pairs, each pair with
    its row's parameters, and the batch is compacted to the pairs still running whenever a quarter of
    them have ended. The values are bit-identical to ``gru_forward``'s: a pair's recurrence reads only
    its own inputs, state and parameters, and every operation is the same elementwise ufunc or the
    same ``einsum`` (NumPy's own sum-of-products loop, never BLAS) whose reduction runs over the
    hidden or input axis only, whose length does not change; the batch axes over which nothing is
    summed only change their shape.
    """
    B, N, T = obs.shape[:3]
    values = np.zeros((B, N, T))
    if lengths is None:
        steps = np.full((B, N), T)
    else:
        lengths = np.asarray(lengths)
        if lengths.shape not in ((N,), (B, N)) or lengths.dtype.kind not in "iu":
            raise ValueError(f"lengths must be {N} or ({B}, {N}) integers, got shape {lengths.shape}")
        steps = np.broadcast_to(np.minimum(lengths, T), (B, N))
    S = _stacked(params)
    H = S["H"]
    bi, ni = np.nonzero(steps > 0)
    run = steps[bi, ni]
    P = dict(W=S["W"][bi], U_zr=S["U_zr"][bi], b_zr=S["b_zr"][bi], U_n=S["U_n"][bi], b_n=S["b_n"][bi],
             w=S["w"][bi], c=S["c"][bi], H=H)
    h = np.zeros((bi.size, 1, H))
    for t in range(T):
        alive = run > t
        if 4 * int(alive.sum()) <= 3 * alive.size:  # compact: keep the pairs still running
            bi, ni, run, h = bi[alive], ni[alive], run[alive], h[alive]
            P = {k: (v if k == "H" else v[alive]) for k, v in P.items()}
            if t % _BLOCK:
                xin = xin[alive]
        if bi.size == 0:
            break
        if t % _BLOCK == 0:  # each pair is a row of one sequence: (P, 1, block) ids or (P, 1, block, I)
            xin = _input_block(P, obs[bi, ni, t:t + _BLOCK][:, None])[:, 0]
        h = _gru_cell(P, xin[:, None, t % _BLOCK], h)[3]
        values[bi, ni, t] = _gru_head(P, h)[:, 0]
    return np.where(np.arange(T) < steps[..., None], values, 0.0)


def gru_backward(params: dict, cache: dict, g_values: np.ndarray) -> dict:
    """Backpropagation through time: given ``g_values = dL/dv (B, N, T)``, return ``dL/dparam`` for
    every parameter (same shapes as ``params``)."""
    obs = cache["obs"]
    B, N, T = obs.shape[:3]
    grads = {name: np.zeros_like(p) for name, p in params.items()}
    H = params["b_z"].shape[1]
    dh_next = np.zeros((B, N, H))
    rows = np.arange(B)
    grads["c"] = g_values.sum(axis=(1, 2))
    for t in range(T - 1, -1, -1):
        hp, h = cache["h"][t], cache["h"][t + 1]
        z, r, n = cache["z"][t], cache["r"][t], cache["n"][t]
        gv = g_values[:, :, t]
        grads["w"] += np.einsum("bn,bnh->bh", gv, h)
        dh = dh_next + gv[:, :, None] * params["w"][:, None, :]
        dn = dh * z
        dz = dh * (n - hp)
        dhp = dh * (1.0 - z)
        da_n = dn * (1.0 - n * n)
        d_rh = np.einsum("bhk,bnh->bnk", params["U_n"], da_n)
        dr = d_rh * hp
        dhp += d_rh * r
        da_z = dz * z * (1.0 - z)
        da_r = dr * r * (1.0 - r)
        dhp += np.einsum("bhk,bnh->bnk", params["U_z"], da_z) + np.einsum("bhk,bnh->bnk", params["U_r"], da_r)
        o = obs[:, :, t]
        for gate, da in (("z", da_z), ("r", da_r), ("n", da_n)):
            _input_grad(grads["W_" + gate], da, o, rows)
            grads["b_" + gate] += da.sum(axis=1)
        grads["U_z"] += np.einsum("bnh,bnk->bhk", da_z, hp)
        grads["U_r"] += np.einsum("bnh,bnk->bhk", da_r, hp)
        grads["U_n"] += np.einsum("bnh,bnk->bhk", da_n, r * hp)
        dh_next = dhp
    return grads


def _pack(params):
    B = params["c"].shape[0]
    return np.concatenate([params[name].reshape(B, -1) for name in PARAM_NAMES], axis=1)


def _unpack(flat, like):
    out, i = {}, 0
    for name in PARAM_NAMES:
        size = int(np.prod(like[name].shape[1:]))
        out[name] = flat[:, i:i + size].reshape(like[name].shape)
        i += size
    return out


def _init_streams(init_seed, rows):
    if isinstance(init_seed, bool) or not isinstance(init_seed, (int, np.integer)) or init_seed < 0:
        raise ValueError(f"init_seed must be a non-negative integer, got {init_seed!r}")
    children = np.random.SeedSequence([int(init_seed), _INIT_KEY]).spawn(int(rows.max()) + 1)
    return [np.random.Generator(np.random.PCG64(children[i])) for i in rows]


def gru(episodes: Episodes, phi=None, w0=0.0, *, alpha, lam, hidden=10, loss="mean", init_seed=0,
        init_rows=None, probe=None, mdp=None, on_divergence="raise") -> LearnerOutput:
    """The GRU baseline: one SGD step per episode on the lambda-return loss, by BPTT (module docstring).

    Args:
        episodes: the episode batch; the GRU reads ``episodes.observations`` (``phi`` and ``w0`` are
            accepted for ``evaluate``'s interface and ignored: the GRU has no per-state weights).
        alpha, lam: learning rate (>= 0) and lambda of the targets, scalar or one per row.
        hidden: number of hidden units.
        loss: ``"mean"`` (default) or ``"sum"`` over the episode's steps (module docstring).
        init_seed, init_rows: row ``b``'s parameters come from child ``init_rows[b]`` (default ``b``) of
            ``SeedSequence([init_seed, key])``: seed ``i`` is initialised the same whatever the batch.
        probe: optional state paths from an episode start (``Paths`` or ``(P, L)`` states padded with
            ``n_states``; needs ``mdp`` for their observations); extras ``probe_predictions (B, E + 1,
            P, L)``: the prediction at every step of each path, before the first episode and after
            each (NaN after a path's end).

    Returns ``LearnerOutput``: ``weights`` is ``(B, E + 1, F)`` of NaN (no value table exists; ``evaluate``
    reports the GRU through ``predictions``, along paths); extras ``predictions (B, E, T)`` (the
    predictions of each episode used for its update, 0 on padded steps), ``probe_predictions``,
    ``params`` (final parameters).
    """
    if not isinstance(episodes, Episodes):
        raise TypeError(f"episodes must be an Episodes batch, got {type(episodes).__name__}")
    B, E, T = episodes.shape
    if loss not in ("mean", "sum"):
        raise ValueError(f"loss must be 'mean' or 'sum', got {loss!r}")
    alpha = check_rate("alpha", alpha, B)
    lam = check_rate("lam", lam, B, upper=1.0)
    rows = np.arange(B) if init_rows is None else np.asarray(init_rows)
    if rows.shape != (B,) or not np.issubdtype(rows.dtype, np.integer) or rows.min() < 0:
        raise ValueError(f"init_rows must be {B} non-negative integers, got {init_rows!r}")
    params = gru_init(_init_streams(init_seed, rows), episodes.n_obs, hidden)
    probe_obs = paths = None
    if probe is not None:
        paths = as_paths(probe, episodes.n_states)
        if mdp is None:
            raise ValueError("probe needs mdp= (the observation of each probe state)")
        check_paths(paths, mdp)
        # After a path's end the GRU reads observation 0 (as on padded training steps): it cannot
        # change the earlier predictions, and those positions are reported as NaN.
        obs_table = np.append(np.asarray(mdp.obs), 0)
        probe_obs = np.broadcast_to(obs_table[paths.states], (B,) + paths.states.shape)
    F = 1 if phi is None else np.asarray(phi).shape[1]
    n_obs = episodes.n_obs
    monitor = DivergenceMonitor("gru", B, on_divergence)
    preds = np.zeros((B, E, T))
    probe_vals = None if probe is None else np.empty((B, E + 1) + probe_obs.shape[1:])

    def record(k):
        if probe_obs is not None:
            probe_vals[:, k] = np.where(paths.valid, gru_predict(params, probe_obs), np.nan)

    record(0)
    last = _pack(params)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(E):
            L = int(episodes.lengths[:, e].max())
            # Padded / terminal steps read observation 0: they come after the episode's last step, so
            # they cannot change its predictions, and their loss is masked out.
            obs = np.minimum(episodes.observations[:, e, :L], n_obs - 1)[:, None, :]
            R, D, M = episodes.rewards[:, e, :L], episodes.discounts[:, e, :L], episodes.mask[:, e, :L]
            values, cache = gru_forward(params, obs)
            v = values[:, 0]
            v_next = np.concatenate([v[:, 1:], np.zeros((B, 1))], axis=1)
            G = lambda_returns(R, D, v_next, lam.reshape(-1, 1))
            err = np.where(M & monitor.alive[:, None], G - v, 0.0)  # a diverged row is frozen
            if loss == "mean":
                err = err / np.maximum(episodes.lengths[:, e], 1)[:, None]
            grads = gru_backward(params, cache, -err[:, None, :])
            for name in PARAM_NAMES:
                a = alpha.reshape((B,) + (1,) * (params[name].ndim - 1))
                params[name] = params[name] - a * grads[name]
            # One check over every parameter: a diverged row gets its pre-episode parameters back.
            state = _pack(params)
            monitor.check(e, state, last)
            params = _unpack(state, params)
            last = state
            preds[:, e, :L] = np.where(M, v, 0.0)
            record(e + 1)
    W = np.full((B, E + 1, F), np.nan)
    extras = {"predictions": preds, "params": params}
    if probe_vals is not None:
        extras["probe_predictions"] = probe_vals
    return LearnerOutput(W, monitor.diverged_at, extras)


# ---- the GRU on streams of per-visit features (tasks with noisy observations) ------------------------
def gru_stream(streams, *, alpha, lam, hidden: int = 10, init_seed: int = 0, eval_streams=None, observed=None,
               v_true=None, on_divergence="raise") -> LearnerOutput:
    """The RVF paper's GRU baseline on streams of per-visit features: the GRU reads the feature vector seen at each
    step (``gru.gru_forward`` with feature inputs) and, after each episode, takes one SGD step on
    ``1/2 mean_t (G^lambda_t - v_t)^2`` with lambda-returns from its own predictions (``gru.gru``).

    A GRU has no weight vector, so ``weights`` is NaN. Its prediction of a state depends on the path
    to it: with ``eval_streams`` (a batch of evaluation episodes, one row per row of ``streams``,
    never learned from), ``observed`` states and their ``v_true``, ``extras["observed_error"] (B, E + 1)``
    is the mean over ``observed`` of the squared error of the GRU's mean prediction over the visits of
    each state in the evaluation episodes (states no evaluation episode visits are left out and
    counted in ``extras["unvisited"]``), before training and after each episode. Divergence: the one
    rule (``rvf_tabular.core.errors``) over every parameter, with the bound in effect. The loss is the
    mean over an episode's steps.
    """
    if not isinstance(streams, TransitionStream):
        raise TypeError(f"streams must be a TransitionStream, got {type(streams).__name__}")
    B = streams.shape[0]
    alpha = check_rate("alpha", alpha, B)
    lam = check_rate("lam", lam, B, upper=1.0)
    X, R, D, M, _, lengths = episodes_of(streams)
    E = streams.n_episodes
    params = gru_init(_init_streams(init_seed, np.arange(B)), streams.n_features, hidden)
    err_curve = unvisited = None
    if eval_streams is not None:
        if eval_streams.shape[0] != B:
            raise ValueError(f"eval_streams must have {B} rows (one per row of streams), got {eval_streams.shape[0]}")
        obs_idx = np.asarray(observed, dtype=np.int64)
        v_obs = np.asarray(v_true, dtype=np.float64)[obs_idx]
        Xe, _, _, Me, Se, Le = episodes_of(eval_streams)
        visit = (Se[..., None] == obs_idx) & Me[..., None]                 # (B, Ne, Te, n_obs)
        counts = visit.sum(axis=(1, 2))
        unvisited = (counts == 0).sum(axis=1)
        err_curve = np.empty((B, E + 1))
        state_pred = np.empty((B, E + 1, obs_idx.size))

        def record(k):
            # Only the evaluation episodes still running: the values past an episode's end are 0
            # instead of the GRU's (finite: the parameters are) values there, and each is multiplied
            # by a visit indicator of 0, so the sums below are unchanged.
            pred = gru_predict(params, Xe, Le)                               # (B, Ne, Te)
            mean = np.einsum("bnt,bnto->bo", pred, visit) / np.maximum(counts, 1)
            state_pred[:, k] = np.where(counts > 0, mean, np.nan)
            err_curve[:, k] = np.nanmean(np.where(counts > 0, (mean - v_obs) ** 2, np.nan), axis=1)
    else:
        def record(k):
            pass

    monitor = DivergenceMonitor("gru", B, on_divergence)
    record(0)
    last = _pack(params)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(E):
            L = max(int(lengths[:, e].max()), 1)
            values, cache = gru_forward(params, X[:, e, None, :L])
            v = values[:, 0]
            v_next = np.concatenate([v[:, 1:], np.zeros((B, 1))], axis=1)
            G = lambda_returns(R[:, e, :L], D[:, e, :L], v_next, lam.reshape(-1, 1))
            err = np.where(M[:, e, :L] & monitor.alive[:, None], G - v, 0.0) / np.maximum(lengths[:, e], 1)[:, None]
            grads = gru_backward(params, cache, -err[:, None, :])
            for name in PARAM_NAMES:
                params[name] = params[name] - alpha.reshape((B,) + (1,) * (params[name].ndim - 1)) * grads[name]
            state = _pack(params)
            monitor.check(e, state, last)
            params = _unpack(state, params)
            last = state
            record(e + 1)
    W = np.full((B, E + 1, streams.n_features), np.nan)
    extras = {"params": params}
    if err_curve is not None:
        extras.update(observed_error=err_curve, unvisited=unvisited, state_predictions=state_pred)
    return LearnerOutput(W, monitor.diverged_at, extras)


def _accepts(inp):
    if inp.checkpoints is not None:
        return "it records per episode (checkpoints=None)"
    if inp.episodes is None and inp.stream.x is None and not isinstance(inp.features, np.ndarray):
        return "on a stream it needs per-visit features or a feature table"
    if inp.episodes is None and inp.hyper["loss"] != "mean":
        return "on a stream its loss is the mean over an episode (loss='mean')"
    return None


def _run(inp) -> LearnerOutput:
    """``gru`` on an ``Episodes`` batch (row ``b`` initialised as seed ``row_seeds[b]`` of ``seed``), or
    ``gru_stream`` on a stream (with the task's evaluation episodes, if any)."""
    h = inp.hyper
    if inp.episodes is not None:
        return gru(inp.episodes, inp.features, inp.w0, alpha=h["alpha"], lam=h["lam"], hidden=h["hidden"],
                   loss=h["loss"], init_seed=inp.seed, init_rows=inp.seeds_of_rows(), probe=inp.probe, mdp=inp.mdp,
                   on_divergence=inp.on_divergence)
    stream = per_visit(inp.stream, inp.features)
    evaluation = inp.evaluation() if inp.evaluation is not None else {}
    return gru_stream(stream, alpha=h["alpha"], lam=h["lam"], hidden=h["hidden"], init_seed=inp.seed,
                      on_divergence=inp.on_divergence, **evaluation)


#: the GRU's one way to run: backpropagation through each episode (it has no step form)
GRU_KERNEL = Kernel("backpropagation through episodes", _accepts, _run)
