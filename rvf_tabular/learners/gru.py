"""GRU value predictor with manual backpropagation through time: the Y-chain's recurrent baseline.

A GRU (Cho et al. 2014; Chung et al. 2014) reads the observations ``x_t`` of an episode (one-hot ids,
or feature vectors: ``gru_stream`` on tasks with noisy observations; on streams whose features are
one-hot of the state it reads ids, with the same floats) and a linear head predicts the value at each
step:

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
from ..core.checks import check_rate
from ..processes.sampling import Episodes, TransitionStream, as_paths, check_paths, episodes_of, per_visit
from .inputs import visit_columns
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


_BLOCK = 64  # steps whose input columns are computed at once (memory, and work past a sequence's end; not the values)
_CHUNK_BYTES = 1 << 23  # per-step gradient terms held at once by the backward pass (memory, not values)


def _stacked(params: dict) -> dict:
    """The gates' parameters side by side: ``W (B, 3H, I)`` (z, r, n), ``U_zr (B, 2H, H)``, ``b_zr (B, 2H)``;
    and ``Wt (B, I + 1, 3H)``, the columns of ``W`` as rows (what an id reads), row ``I`` +0 (id ``I``:
    the zero vector, whose ``einsum`` is +0, ``_input_block``)."""
    W = np.concatenate([params["W_z"], params["W_r"], params["W_n"]], axis=1)
    Wt = np.zeros((W.shape[0], W.shape[2] + 1, W.shape[1]))
    Wt[:, :-1] = W.transpose(0, 2, 1)
    return dict(W=W, Wt=Wt, U_zr=np.concatenate([params["U_z"], params["U_r"]], axis=1),
                b_zr=np.concatenate([params["b_z"], params["b_r"]], axis=1), U_n=params["U_n"], b_n=params["b_n"],
                w=params["w"], c=params["c"], H=params["b_z"].shape[1])


def _prefix(d: dict, m: int) -> dict:
    """The first ``m`` rows of every array of ``d`` (views; other entries as they are)."""
    return {k: (v[:m] if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def _input_block(S: dict, obs: np.ndarray) -> np.ndarray:
    """``W x_t`` of the three gates for a block of steps: ``obs (B, N, T)`` ids or ``(B, N, T, I)``
    features -> ``(B, N, T, 3H)``. Each entry is the same sum over the input axis as a per-step, per-gate
    ``einsum`` (it reduces over ``i`` only). Id ``c < I`` reads column ``c`` of ``W`` exactly, id ``I``
    reads +0: the ``einsum`` of the one-hot ``1_c`` (of the zero vector), for finite ``W`` whose entries
    are never -0.0 (``_episodes`` says why ``gru_stream``'s are so)."""
    if obs.dtype.kind == "f":
        return np.einsum("bhi,bnti->bnth", S["W"], obs)
    Wt = S["Wt"]
    B, R = Wt.shape[:2]
    return np.take(Wt.reshape(B * R, -1), obs + R * np.arange(B)[:, None, None], axis=0)


def _sigmoid_into(x, out, e, mask) -> None:
    """``core.rvf.sigmoid(x)`` written into ``out``, with scratch ``e`` (float) and ``mask`` (bool) of
    ``x``'s shape: ``where(x >= 0, 1, e) / d``, ``e = exp(-|x|)``, ``d = 1 + e``. The same floats:
    ``sigmoid`` takes ``1 / d`` where ``x >= 0`` and ``e / d`` elsewhere, and these are those divisions."""
    np.abs(x, out=e)
    np.negative(e, out=e)
    np.exp(e, out=e)
    np.greater_equal(x, 0.0, out=mask)
    np.add(1.0, e, out=out)
    np.copyto(e, 1.0, where=mask)
    np.divide(e, out, out=out)


def _gru_cell(S: dict, xin, hp, out: dict, scratch: dict) -> None:
    """One GRU step on ``N`` sequences per row (module docstring's equations), on the whole batch at once:

        z|r = sigmoid((W_zr x_t + U_zr h_{t-1}) + b_zr),   n = tanh((W_n x_t + U_n (r * h_{t-1})) + b_n),
        h_t = (1 - z) * h_{t-1} + z * n

    from the step's input columns ``xin (B, N, 3H)`` (``_input_block``), the previous state ``hp (B, N, H)``
    and the stacked parameters ``S`` (``_stacked``). Writes ``out["zr"] (B, N, 2H)`` (z then r),
    ``out["rh"]`` (``r * h_{t-1}``), ``out["n"]``, ``out["omz"]`` (``1 - z``) and ``out["h"]`` (each
    ``(B, N, H)``), using the buffers ``scratch`` (``_scratch``). The z and r gates share one ``einsum``
    and one sigmoid: each entry is the same sum over the hidden axis and the same elementwise
    operations as with one call per gate."""
    H = S["H"]
    a, an, zr, n = scratch["a"], scratch["an"], out["zr"], out["n"]
    np.einsum("bhk,bnk->bnh", S["U_zr"], hp, out=a)
    np.add(xin[..., :2 * H], a, out=a)
    np.add(a, S["b_zr"][:, None], out=a)
    _sigmoid_into(a, zr, scratch["e"], scratch["mask"])
    z, r = zr[..., :H], zr[..., H:]
    np.multiply(r, hp, out=out["rh"])
    np.einsum("bhk,bnk->bnh", S["U_n"], out["rh"], out=an)
    np.add(xin[..., 2 * H:], an, out=an)
    np.add(an, S["b_n"][:, None], out=an)
    np.tanh(an, out=n)
    np.subtract(1.0, z, out=out["omz"])
    np.multiply(out["omz"], hp, out=out["h"])
    np.multiply(z, n, out=an)
    np.add(out["h"], an, out=out["h"])


def _scratch(shape, H: int) -> dict:
    """The cell's buffers for a batch of ``shape`` (leading axes) and ``H`` hidden units: ``a``, ``e``
    (floats) and ``mask`` (bools) of ``shape + (2H,)``, ``an`` of ``shape + (H,)``."""
    return dict(a=np.empty(shape + (2 * H,)), e=np.empty(shape + (2 * H,)), mask=np.empty(shape + (2 * H,), bool),
                an=np.empty(shape + (H,)))


def _recur(S: dict, block_obs, running, h: np.ndarray, cells: dict, keep: bool = True) -> None:
    """The recurrence, step ``t`` on the leading ``running[t]`` rows of the batch (``running``
    non-increasing), each row reading only its own inputs, state and parameters. ``block_obs(m, t)``
    gives the first ``m`` rows' observations of the steps from ``t`` on (``_input_block``'s input);
    ``h (T + 1, B, N, H)`` receives the states (``h[0]`` holds the initial one) and ``cells`` the gates
    (``_gru_cell``'s ``out`` but ``h``): step ``t``'s into ``cells[k][t]``, or all into ``cells[k][0]``
    if not ``keep``."""
    B, N, H = h.shape[1:]
    full, m_prev = _scratch((B, N), H), -1
    for t, m in enumerate(running):
        if m == 0:
            break
        if m != m_prev:
            Sm, scratch, m_prev = _prefix(S, m), _prefix(full, m), m
        if t % _BLOCK == 0:
            xin = _input_block(Sm, block_obs(m, t))
        i = t if keep else 0
        out = {k: v[i, :m] for k, v in cells.items()}
        out["h"] = h[t + 1, :m]
        _gru_cell(Sm, xin[:m, :, t % _BLOCK], h[t, :m], out, scratch)


def _gru_head(S: dict, h: np.ndarray) -> np.ndarray:
    """The linear head ``v = w . h + c`` of every step: ``h (T, B, N, H)`` -> ``(B, N, T)`` (each entry
    the same sum over the hidden axis as one step at a time)."""
    return np.einsum("bh,tbnh->bnt", S["w"], h) + S["c"][:, None, None]


def gru_forward(params: dict, obs: np.ndarray):
    """Forward pass over ``obs (B, N, T)`` observation ids, or ``(B, N, T, I)`` feature vectors (``N``
    sequences per row, each row with its own parameters). Returns ``(values (B, N, T), cache)``; the
    cache holds ``h (T + 1, B, N, H)`` (``h[0] = 0``), ``zr (T, B, N, 2H)`` (z then r), and ``n``, ``omz``
    (``1 - z``) and ``rh`` (``r * h_{t-1}``), each ``(T, B, N, H)``."""
    B, T = obs.shape[0], obs.shape[2]
    return _forward(_stacked(params), obs, np.full(T, B))


def _forward(S: dict, obs: np.ndarray, running):
    """``gru_forward`` with step ``t`` on the leading ``running[t]`` rows only: the other rows' states
    and gates stay 0 there, and their values are ``c``."""
    B, N, T = obs.shape[:3]
    H = S["H"]
    cache = dict(obs=obs, h=np.zeros((T + 1, B, N, H)), zr=np.zeros((T, B, N, 2 * H)))
    cache.update({k: np.zeros((T, B, N, H)) for k in ("n", "omz", "rh")})
    _recur(S, lambda m, t: obs[:m, :, t:t + _BLOCK], running, cache["h"],
           {k: cache[k] for k in ("zr", "n", "omz", "rh")})
    return _gru_head(S, cache["h"][1:]), cache


def _sorted_pairs(steps: np.ndarray):
    """The (row, sequence) pairs with steps to run, longest first (ties in row-major order), and how
    many are still running at each step ``t`` (a prefix of that order)."""
    bi, ni = np.nonzero(steps > 0)
    run = steps[bi, ni]
    order = np.argsort(-run, kind="stable")
    bi, ni, run = bi[order], ni[order], run[order]
    T = int(run[0]) if run.size else 0
    return bi, ni, np.searchsorted(-run, -np.arange(T), side="left")  # pairs with run > t


def gru_predict(params: dict, obs: np.ndarray, lengths=None) -> np.ndarray:
    """``gru_forward``'s values without its backward cache (evaluation only): ``(B, N, T)``.

    ``lengths (N,)`` or ``(B, N)``: the steps of each sequence that are wanted; the values after a
    sequence's end are 0. The sequences run as one flat batch of (row, sequence) pairs, each pair with
    its row's parameters, longest first, so that the pairs still running at a step are a prefix of
    the batch. The values are bit-identical to ``gru_forward``'s: a pair's recurrence reads only its
    own inputs, state and parameters, and every operation is the same elementwise ufunc or the same
    ``einsum`` (NumPy's own sum-of-products loop, never BLAS) whose reduction runs over the hidden or
    input axis only, whose length does not change; the batch axes over which nothing is summed only
    change their shape.
    """
    B, N, T = obs.shape[:3]
    if lengths is None:
        steps = np.full((B, N), T)
    else:
        lengths = np.asarray(lengths)
        if lengths.shape not in ((N,), (B, N)) or lengths.dtype.kind not in "iu":
            raise ValueError(f"lengths must be {N} or ({B}, {N}) integers, got shape {lengths.shape}")
        steps = np.broadcast_to(np.minimum(lengths, T), (B, N))
    S = _stacked(params)
    H = S["H"]
    bi, ni, running = _sorted_pairs(steps)
    P = {k: (v if k == "H" else v[bi]) for k, v in S.items()}
    hs = np.zeros((running.size + 1, bi.size, 1, H))
    gates = {k: np.empty((1, bi.size, 1, H)) for k in ("n", "omz", "rh")}
    gates["zr"] = np.empty((1, bi.size, 1, 2 * H))
    # each pair is a row of one sequence: (m, 1, block) ids or (m, 1, block, I)
    _recur(P, lambda m, t: obs[bi[:m], ni[:m], t:t + _BLOCK][:, None], running, hs, gates, keep=False)
    values = np.zeros((B, N, T))
    values[bi, ni, :running.size] = _gru_head(P, hs[1:])[:, 0]
    return np.where(np.arange(T) < steps[..., None], values, 0.0)


def _backward_factors(cache: dict) -> dict:
    """The factors of the backward pass that do not depend on ``dL/dh``, for every step at once (the
    same elementwise operations as one step at a time): ``K1 = [z, 1 - z, n - h_{t-1}]``
    ``(T, B, N, 3, H)``, ``K2 = [h_{t-1}, r]``, ``zr = [z, r]``, ``omzr = [1 - z, 1 - r]`` (each
    ``(T, B, N, 2, H)``) and ``dtanh = 1 - n * n``."""
    T, B, N, H2 = cache["zr"].shape
    H = H2 // 2
    zr = cache["zr"].reshape(T, B, N, 2, H)
    hp = cache["h"][:-1]
    K1 = np.empty((T, B, N, 3, H))
    K1[:, :, :, 0] = zr[:, :, :, 0]
    K1[:, :, :, 1] = cache["omz"]
    np.subtract(cache["n"], hp, out=K1[:, :, :, 2])
    K2 = np.empty((T, B, N, 2, H))
    K2[:, :, :, 0] = hp
    K2[:, :, :, 1] = zr[:, :, :, 1]
    return dict(K1=K1, K2=K2, zr=zr, omzr=1.0 - zr, dtanh=1.0 - cache["n"] * cache["n"])


def _backward_step(U_n, U_zr, dh_next, gw, F: dict, da, work: dict):
    """One step of backpropagation through time on the whole batch, in the per-gate order of operations:

        dh = dh_next + g_t w;   dn = dh z,  dh_prev = dh (1 - z),  dz = dh (n - h_{t-1})
        da_n = dn (1 - n^2);    d(rh) = U_n^T da_n;   dr = d(rh) h_{t-1},  dh_prev += d(rh) r
        da_z = (dz z)(1 - z),   da_r = (dr r)(1 - r);  dh_prev += U_z^T da_z + U_r^T da_r

    ``gw = g_t w (B, N, H)``, ``F`` the step's ``_backward_factors``, ``U_zr (B, 2, H, H)``; writes
    ``da = [da_z, da_r, da_n] (B, N, 3, H)`` and returns ``dh_prev``, a view of ``work["q"]`` (which
    holds ``[dn, dh_prev, dz, dr, d(rh) r]``). The two gates' ``U^T da`` share one ``einsum``, each entry
    the same sum over the hidden axis as with one call per gate."""
    dh, q, drh, e2 = work["dh"], work["q"], work["drh"], work["e2"]
    np.add(dh_next, gw, out=dh)
    np.multiply(dh[:, :, None], F["K1"], out=q[:, :, 0:3])
    np.multiply(q[:, :, 0], F["dtanh"], out=da[:, :, 2])
    np.einsum("bhk,bnh->bnk", U_n, da[:, :, 2], out=drh)
    np.multiply(drh[:, :, None], F["K2"], out=q[:, :, 3:5])
    np.add(q[:, :, 1], q[:, :, 4], out=q[:, :, 1])
    np.multiply(q[:, :, 2:4], F["zr"], out=da[:, :, 0:2])
    np.multiply(da[:, :, 0:2], F["omzr"], out=da[:, :, 0:2])
    np.einsum("bghk,bngh->bngk", U_zr, da[:, :, 0:2], out=e2)
    np.add(e2[:, :, 0], e2[:, :, 1], out=drh)
    np.add(q[:, :, 1], drh, out=q[:, :, 1])
    return q[:, :, 1]


def _layout(H: int, I: int) -> dict:
    """Offsets of the parameters in ``_pack``'s flat layout (``PARAM_NAMES`` order, then ``end``)."""
    sizes = dict(W_z=H * I, W_r=H * I, W_n=H * I, U_z=H * H, U_r=H * H, U_n=H * H, b_z=H, b_r=H, b_n=H, w=H, c=1)
    offsets = np.cumsum([0] + [sizes[name] for name in PARAM_NAMES])
    return {name: int(o) for name, o in zip(PARAM_NAMES + ("end",), offsets)}


def _step_terms(cache: dict, da, g_values, ts, m: int, buf, off: dict, lo: int) -> None:
    """Each step's gradient terms for the steps ``ts`` (descending) and the first ``m`` rows, into ``buf
    (len(ts), m, .)`` at the flat offsets ``off`` less ``lo``: ``da_zrn (x) x_t`` (features only),
    ``da_zr (x) h_{t-1}``, ``da_n (x) (r * h_{t-1})``, ``sum_n da`` and ``g_t h_t``, each the same
    ``einsum`` or sum over the sequences as one step at a time."""
    K, H = len(ts), da.shape[-1]

    def seg(a, b, shape):
        return buf[:, :, off[a] - lo:off[b] - lo].reshape((K, m) + shape)
    d = da[ts, :m]
    obs = cache["obs"]
    if obs.dtype.kind == "f":
        x = obs[:m].transpose(2, 0, 1, 3)[ts]
        np.einsum("tbngh,tbni->tbghi", d, x, out=seg("W_z", "U_z", (3, H, x.shape[-1])))
    np.einsum("tbngh,tbnk->tbghk", d[:, :, :, 0:2], cache["h"][ts, :m], out=seg("U_z", "U_n", (2, H, H)))
    np.einsum("tbnh,tbnk->tbhk", d[:, :, :, 2], cache["rh"][ts, :m], out=seg("U_n", "b_z", (H, H)))
    np.sum(d, axis=2, out=seg("b_z", "w", (3, H)))
    np.einsum("tbn,tbnh->tbh", g_values[:m].transpose(2, 0, 1)[ts], cache["h"][ts + 1, :m], out=seg("w", "c", (H,)))


def _backward_flat(params: dict, cache: dict, g_values: np.ndarray, running=None) -> np.ndarray:
    """``gru_backward``'s gradients in ``_pack``'s flat layout, ``(B, P)``; with ``running (T,)``
    (non-increasing), step ``t`` only on the leading ``running[t]`` rows, as if ``g_values`` were 0 on
    the others' steps from there on (those steps add exact zeros to every gradient).

    The recurrence runs back through time one step at a time (``_backward_step``); the gradients are
    then the sums over the steps, from the last step to the first, of each step's terms
    (``_step_terms``): every entry is ``((0 + term_{T-1}) + term_{T-2}) + ... + term_0``, the order of
    adding each step's term in turn. ``add.reduce`` over the leading (step) axis of a C-ordered block
    adds one step after another (its inner loop runs over the other axes); blocks of steps bound the
    memory. Ids add ``da`` into their input's column in the same order (``add.at``, index by index)."""
    obs = cache["obs"]
    T, B, N, H2 = cache["zr"].shape
    H, I = H2 // 2, params["W_z"].shape[2]
    running = np.full(T, B) if running is None else running
    F = _backward_factors(cache)
    gw = g_values.transpose(2, 0, 1)[..., None] * params["w"][None, :, None, :]
    full = dict(U_n=params["U_n"], U_zr=np.stack([params["U_z"], params["U_r"]], axis=1), dh=np.empty((B, N, H)),
                q=np.zeros((B, N, 5, H)), drh=np.empty((B, N, H)), e2=np.empty((B, N, 2, H)))
    da = np.zeros((T, B, N, 3, H))
    dh, m_prev = full["q"][:, :, 1], -1  # dh_prev of the rows not yet running stays +0
    for t in range(T - 1, -1, -1):
        m = running[t]
        if m != m_prev:
            work, m_prev = _prefix(full, m), m
        if m:
            _backward_step(work["U_n"], work["U_zr"], dh[:m], gw[t, :m], _prefix({k: v[t] for k, v in F.items()}, m),
                           da[t, :m], work)
    off = _layout(H, I)
    flat = np.zeros((B, off["end"]))
    _sum_terms(flat, cache, da, g_values, running, off)
    if obs.dtype.kind != "f":
        _id_input_grads(flat[:, off["W_z"]:off["U_z"]].reshape(B, 3 * H, I), da, obs, running)
    flat[:, off["c"]] = g_values.sum(axis=(1, 2))
    return flat


def _sum_terms(flat, cache, da, g_values, running, off) -> None:
    """Add into ``flat`` every step's ``_step_terms``, from the last step to the first, in blocks of
    steps (a block's rows: those running at its first step)."""
    T, B = da.shape[:2]
    lo = off["W_z"] if cache["obs"].dtype.kind == "f" else off["U_z"]
    width = off["c"] - lo
    K = max(1, min(T, _CHUNK_BYTES // (8 * B * width)))
    buf = np.empty((K + 1, B, width))
    acc = flat[:, lo:off["c"]]
    for hi in range(T, 0, -K):
        ts = np.arange(hi - 1, max(hi - K, 0) - 1, -1)
        m = running[ts[-1]]
        if m == 0:
            continue
        buf[0, :m] = acc[:m]
        _step_terms(cache, da, g_values, ts, m, buf[1:ts.size + 1, :m], off, lo)
        acc[:m] = np.add.reduce(buf[:ts.size + 1, :m], axis=0)


def _id_input_grads(gW, da, obs, running) -> None:
    """Add each step's ``da`` into column ``obs`` of ``gW (B, 3H, I)``, from the last step to the first
    and within a step sequence by sequence (the rows running at that step): ``W x_t`` reads column
    ``x_t`` exactly. Id ``I`` (the zero vector) reads no column and adds nothing."""
    T, B, N = da.shape[:3]
    rev = slice(None, None, -1)
    rows = np.broadcast_to(np.arange(B), (T, N, B))
    cols = obs.transpose(2, 1, 0)
    live = (rows < running[:, None, None]) & (cols < gW.shape[2])
    vals = da.reshape(T, B, N, -1).transpose(0, 2, 1, 3)
    np.add.at(gW.transpose(0, 2, 1), (rows[rev][live[rev]], cols[rev][live[rev]]), vals[rev][live[rev]])


def gru_backward(params: dict, cache: dict, g_values: np.ndarray) -> dict:
    """Backpropagation through time: given ``g_values = dL/dv (B, N, T)``, return ``dL/dparam`` for
    every parameter (same shapes as ``params``; ``_backward_flat``)."""
    return _unpack(_backward_flat(params, cache, g_values), params)


def _episode(params: dict, obs: np.ndarray, lengths):
    """``gru_forward`` on one episode per row, ``obs (B, 1, T[, I])``, and its backward pass: returns
    ``values (B, 1, T)`` and ``g -> _backward_flat(params, cache, g)``. With ``lengths (B,)`` each row
    runs forward through step ``lengths`` (the value after its last step is that step's successor
    value) and back from its last step; rows run longest first (a prefix of the batch at each step),
    and the values past a row's step ``lengths`` are ``c``. For episodes whose padded steps have
    reward and discount +0 this gives the same floats on every real step: the lambda-return there is
    ``0 + 0 * (...) = +0`` whatever the values after it, the loss on padded steps is 0, and the steps
    whose ``g`` is 0 add exact zeros to every gradient and give ``dh = +0``."""
    if lengths is None:
        values, cache = gru_forward(params, obs)
        return values, lambda g: _backward_flat(params, cache, g)
    order = np.argsort(-lengths, kind="stable")
    back = np.empty_like(order)
    back[order] = np.arange(order.size)
    L, t = -lengths[order], -np.arange(obs.shape[2])
    rows = {k: v[order] for k, v in params.items()}
    values, cache = _forward(_stacked(rows), obs[order], np.searchsorted(L, t, side="right"))
    return values[back], lambda g: _backward_flat(rows, cache, g[order], np.searchsorted(L, t, side="left"))[back]


def _zero_padding(rewards, discounts, lengths) -> bool:
    """True if every step at or after an episode's length has reward and discount +0 (``_episode``)."""
    pad = np.arange(rewards.shape[-1]) >= lengths[..., None]
    return not (np.where(pad, rewards, 0.0).view(np.int64).any() or np.where(pad, discounts, 0.0).view(np.int64).any())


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
    skip = _zero_padding(episodes.rewards, episodes.discounts, episodes.lengths)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(E):
            L = int(episodes.lengths[:, e].max())
            # Padded / terminal steps read observation 0: they come after the episode's last step, so
            # they cannot change its predictions, and their loss is masked out.
            obs = np.minimum(episodes.observations[:, e, :L], n_obs - 1)[:, None, :]
            R, D, M = episodes.rewards[:, e, :L], episodes.discounts[:, e, :L], episodes.mask[:, e, :L]
            values, backward = _episode(params, obs, episodes.lengths[:, e] if skip else None)
            v = values[:, 0]
            v_next = np.concatenate([v[:, 1:], np.zeros((B, 1))], axis=1)
            G = lambda_returns(R, D, v_next, lam.reshape(-1, 1))
            err = np.where(M & monitor.alive[:, None], G - v, 0.0)  # a diverged row is frozen
            if loss == "mean":
                err = err / np.maximum(episodes.lengths[:, e], 1)[:, None]
            # The step on every parameter at once, in _pack's layout (the same p - alpha * g per entry).
            state = last - alpha[:, None] * backward(-err[:, None, :])
            # One check over every parameter: a diverged row gets its pre-episode parameters back.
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
               v_true=None, on_divergence="raise", rows=None) -> LearnerOutput:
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
    mean over an episode's steps. ``rows``: the stream row of each of the ``B`` rows (None: every row
    once), read in place (``sampling.episodes_of``): ``gru_stream(streams.select(rows))``'s numbers, row
    ``b`` initialised as row ``b`` and scored on evaluation row ``b``.
    """
    if not isinstance(streams, TransitionStream):
        raise TypeError(f"streams must be a TransitionStream, got {type(streams).__name__}")
    X, R, D, M, _, lengths = _episodes(streams, streams.n_features, rows)
    B, E = lengths.shape
    alpha = check_rate("alpha", alpha, B)
    lam = check_rate("lam", lam, B, upper=1.0)
    params = gru_init(_init_streams(init_seed, np.arange(B)), streams.n_features, hidden)
    err_curve = unvisited = None
    if eval_streams is not None:
        if eval_streams.shape[0] != B:
            raise ValueError(f"eval_streams must have {B} rows (one per row of streams), got {eval_streams.shape[0]}")
        obs_idx = np.asarray(observed, dtype=np.int64)
        v_obs = np.asarray(v_true, dtype=np.float64)[obs_idx]
        Xe, _, _, Me, Se, Le = _episodes(eval_streams, streams.n_features)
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
    skip = _zero_padding(R, D, lengths)
    with np.errstate(over="ignore", invalid="ignore"):
        for e in range(E):
            L = max(int(lengths[:, e].max()), 1)
            values, backward = _episode(params, X[:, e, None, :L], lengths[:, e] if skip else None)
            v = values[:, 0]
            v_next = np.concatenate([v[:, 1:], np.zeros((B, 1))], axis=1)
            G = lambda_returns(R[:, e, :L], D[:, e, :L], v_next, lam.reshape(-1, 1))
            err = np.where(M[:, e, :L] & monitor.alive[:, None], G - v, 0.0) / np.maximum(lengths[:, e], 1)[:, None]
            state = last - alpha[:, None] * backward(-err[:, None, :])
            monitor.check(e, state, last)
            params = _unpack(state, params)
            last = state
            record(e + 1)
    W = np.full((B, E + 1, streams.n_features), np.nan)
    extras = {"params": params}
    if err_curve is not None:
        extras.update(observed_error=err_curve, unvisited=unvisited, state_predictions=state_pred)
    return LearnerOutput(W, monitor.diverged_at, extras)


def _episodes(stream, n_in: int, rows=None):
    """``sampling.episodes_of(stream, rows)`` as ``gru_stream`` reads it: if the per-visit features are one-hot
    of the state (``inputs.visit_columns``), ids ``(B, E, T)`` in place of the features ``(B, E, T,
    F)`` (each step's column; ``F`` on padding, the zero vector) and no float layout. ``n_in``: the
    number of features the GRU reads.

    Every float is that of the features: the values, the error curve, the parameters, ``diverged_at``.
    (1) The forward passes read finite parameters, never -0.0: ``gru_init``'s ``-k + 2k u`` is not
    -0.0 (in round-to-nearest a sum is -0.0 only if both terms are), nor is ``p - alpha g`` unless ``p``
    is; ``DivergenceMonitor.check`` gives a row with a non-finite entry its previous parameters (or
    raises) before any pass reads them. (2) Forward: ``einsum`` adds the products into its zero-filled
    output; for ``x = 1_c`` they are ``W_hc * 1`` and ``W_hi * 0 = +-0`` (W finite), a sum of ``W_hc``
    exactly (``W_hc + +-0 = W_hc`` for ``W_hc != 0``, and +0 for ``W_hc = +0``): the gather of column
    ``c``; for the zero vector (the successor step ``_episode`` runs past an episode's end, every padded
    step with nonzero padding) a sum of zeros onto +0, +0: id ``F``'s row of ``Wt``. (3) Backward: each
    entry of ``W``'s gradient is ``((+0 + term_{T-1}) + ...) + term_0`` (``_sum_terms``), ``term_t = +0 +
    da_t x_t,i`` (one sequence per row): ``+-0`` but at ``i = c_t``, where it is ``da_t`` (or +0 for
    ``da_t = -0``). The sum is never -0.0 (+0 to start), so a zero term leaves it as it was: the sum of
    the ``da_t`` at their column, from the last step to the first, which is what ``_id_input_grads``
    adds (``add.at`` in that order, id ``F`` skipped). A non-finite ``da_t`` (``* 0``: NaN) also makes
    the row's ``b`` gradient (the sum of the same ``da_t``) and so its new parameters non-finite in both
    forms: the row is marked at the same episode and gets the same previous parameters back. The other
    gradients are the same code on the same values."""
    if stream.n_features != n_in:
        raise ValueError(f"the streams must have {n_in} features, got {stream.n_features}")
    cols = visit_columns(stream)
    if cols is None:
        return episodes_of(stream, rows)
    _, R, D, M, S, lengths = episodes_of(stream, rows, features=False)
    return np.where(M, cols[S], n_in), R, D, M, S, lengths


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
        inp = inp.selected()                           # an Episodes batch: each learner row's own
        return gru(inp.episodes, inp.features, inp.w0, alpha=h["alpha"], lam=h["lam"], hidden=h["hidden"],
                   loss=h["loss"], init_seed=inp.seed, init_rows=inp.seeds_of_rows(), probe=inp.probe, mdp=inp.mdp,
                   on_divergence=inp.on_divergence)
    stream = per_visit(inp.stream, inp.features)
    evaluation = inp.evaluation() if inp.evaluation is not None else {}
    return gru_stream(stream, alpha=h["alpha"], lam=h["lam"], hidden=h["hidden"], init_seed=inp.seed,
                      on_divergence=inp.on_divergence, rows=inp.rows, **evaluation)


#: the GRU's one way to run: backpropagation through each episode (it has no step form); shared rows
#: of a stream are read in place
GRU_KERNEL = Kernel("backpropagation through episodes", _accepts, _run, rows=True)
