"""A compiled loop (numba) of the GRU on streams of per-visit features (``gru.gru_stream``): per row and
episode a straightforward forward pass, the lambda-returns of its own predictions, backpropagation
through time and one SGD step on ``1/2 mean_t (G_t - v_t)^2``; before training and after each
episode, the task's error of its mean prediction over the visits of each observed state along the
evaluation episodes. The yardstick of ``benchmarks.bench_limit``, never a dependency of the library.

Parameters ``P = (W_z, W_r, W_n, U_z, U_r, U_n, b_z, b_r, b_n, w, c)`` with a leading row axis, as
``gru.gru_init`` draws them (copied, not changed). Training data as ``limit_loops_linear``
(``X (B, E, T, I)``, ``R, D (B, E, T)``, ``lengths (B, E)``); evaluation episodes ``Xe (B, N, Te, I)``,
their states ``Se`` and lengths ``Le``; ``observed`` states and their true values ``v_obs``.
Returns the error curve ``(B, E + 1)``.

On streams whose features are one-hot of the state the loop reads ids, as rvf does (``gru._episodes``):
``C (B, E, T)`` and ``Ce (B, N, Te)`` give each step's input column ``c``, ``W x_t`` is column ``c`` of
``W`` (+0 for ``c = I``, the zero vector) and ``W``'s gradient adds ``da`` into column ``c`` only
(nothing for ``c = I``); ``c = -1`` reads the features ``X``, ``Xe`` (the noisy tasks).

rvf batches every row through ``np.einsum`` (its own summation order) and NumPy's ``exp``/``tanh``;
this loop sums in index order and calls the C library's: the two agree to rounding, which the
training then carries along (a tolerance, not bit for bit).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["gru_loop", "warm_up"]


@njit(cache=False)
def _sigmoid(x):
    """``core.rvf.sigmoid``: ``1 / (1 + e)`` for ``x >= 0``, else ``e / (1 + e)``, ``e = exp(-|x|)``."""
    e = math.exp(-abs(x))
    return 1.0 / (1.0 + e) if x >= 0 else e / (1.0 + e)


@njit(cache=False)
def _input(W, x, col, a):
    """``a = W x``: column ``col`` of ``W`` if ``col >= 0`` (+0 for ``col = I``, the zero vector), as
    rvf reads an id; else the sum over the inputs of ``x``, in index order."""
    H, I = W.shape
    if col >= I:
        a[:] = 0.0
    elif col >= 0:
        for k in range(H):
            a[k] = W[k, col]
    else:
        for k in range(H):
            s = 0.0
            for i in range(I):
                s += W[k, i] * x[i]
            a[k] = s


@njit(cache=False)
def _cell(Wz, Wr, Wn, Uz, Ur, Un, bz, br, bn, x, col, hp, a, z, r, n, h):
    """One GRU step into ``z, r, n, h`` (``a (3, H)`` scratch for ``W x``, ``_input``):
    ``z = sig(W_z x + U_z h' + b_z)``, ``r`` alike, ``n = tanh(W_n x + U_n (r h') + b_n)``,
    ``h = (1 - z) h' + z n``."""
    H = hp.size
    _input(Wz, x, col, a[0])
    _input(Wr, x, col, a[1])
    _input(Wn, x, col, a[2])
    for k in range(H):
        uz, ur = 0.0, 0.0
        for j in range(H):
            uz += Uz[k, j] * hp[j]
            ur += Ur[k, j] * hp[j]
        z[k] = _sigmoid(a[0, k] + uz + bz[k])
        r[k] = _sigmoid(a[1, k] + ur + br[k])
    for k in range(H):
        un = 0.0
        for j in range(H):
            un += Un[k, j] * (r[j] * hp[j])
        n[k] = math.tanh(a[2, k] + un + bn[k])
        h[k] = (1.0 - z[k]) * hp[k] + z[k] * n[k]


@njit(cache=False)
def _head(w, c, h):
    """``v = w . h + c``."""
    s = 0.0
    for k in range(h.size):
        s += w[k] * h[k]
    return s + c


@njit(cache=False)
def _forward(P, x, cols, L, hs, a, zs, rs, ns, v):
    """The episode's forward pass: states ``hs[0 .. L]`` (``hs[0] = 0``), gates, values ``v[:L]``; step
    ``t`` reads input column ``cols[t]`` (-1: the features ``x[t]``)."""
    Wz, Wr, Wn, Uz, Ur, Un, bz, br, bn, w, c = P
    hs[0] = 0.0
    for t in range(L):
        _cell(Wz, Wr, Wn, Uz, Ur, Un, bz, br, bn, x[t], cols[t], hs[t], a, zs[t], rs[t], ns[t], hs[t + 1])
        v[t] = _head(w, c[0], hs[t + 1])


@njit(cache=False)
def _targets(R, D, v, L, lam, gv):
    """``gv_t = -(G_t - v_t) / L``, ``G_t = r_t + d_t ((1 - lambda) v_{t+1} + lambda G_{t+1})`` from 0."""
    g = 0.0
    for t in range(L - 1, -1, -1):
        vn = v[t + 1] if t + 1 < L else 0.0
        g = R[t] + D[t] * ((1.0 - lam) * vn + lam * g)
        gv[t] = -((g - v[t]) / max(L, 1))


@njit(cache=False)
def _gate_grads(da, x, col, hin, Gw, Gu, Gb):
    """``Gw += da x^T`` (for an id ``col >= 0``: ``da`` into column ``col``, nothing for ``col = I``, the
    zero vector), ``Gu += da hin^T``, ``Gb += da``."""
    I = Gw.shape[1]
    if 0 <= col < I:
        for k in range(da.size):
            Gw[k, col] += da[k]
    elif col < 0:
        for k in range(da.size):
            for i in range(I):
                Gw[k, i] += da[k] * x[i]
    for k in range(da.size):
        for j in range(hin.size):
            Gu[k, j] += da[k] * hin[j]
        Gb[k] += da[k]


@njit(cache=False)
def _backward(P, G, x, cols, L, hs, zs, rs, ns, gv):
    """Backpropagation through the episode into the gradients ``G`` (``gru.gru_backward``)."""
    Wz, Wr, Wn, Uz, Ur, Un, bz, br, bn, w, c = P
    gWz, gWr, gWn, gUz, gUr, gUn, gbz, gbr, gbn, gw, gc = G
    H = w.size
    dh_next, dh, dhp = np.zeros(H), np.zeros(H), np.zeros(H)
    daz, dar, dan, rh = np.zeros(H), np.zeros(H), np.zeros(H), np.zeros(H)
    for t in range(L - 1, -1, -1):
        hp, h, z, r, n = hs[t], hs[t + 1], zs[t], rs[t], ns[t]
        gc[0] += gv[t]
        for k in range(H):
            gw[k] += gv[t] * h[k]
            dh[k] = dh_next[k] + gv[t] * w[k]
            dan[k] = (dh[k] * z[k]) * (1.0 - n[k] * n[k])
            daz[k] = dh[k] * (n[k] - hp[k]) * z[k] * (1.0 - z[k])
            dhp[k] = dh[k] * (1.0 - z[k])
        for j in range(H):
            drh = 0.0
            for k in range(H):
                drh += Un[k, j] * dan[k]
            dar[j] = drh * hp[j] * r[j] * (1.0 - r[j])
            dhp[j] += drh * r[j]
            rh[j] = r[j] * hp[j]
        for j in range(H):
            s = 0.0
            for k in range(H):
                s += Uz[k, j] * daz[k] + Ur[k, j] * dar[k]
            dhp[j] += s
        _gate_grads(daz, x[t], cols[t], hp, gWz, gUz, gbz)
        _gate_grads(dar, x[t], cols[t], hp, gWr, gUr, gbr)
        _gate_grads(dan, x[t], cols[t], rh, gWn, gUn, gbn)
        dh_next[:] = dhp


@njit(cache=False)
def _error(P, Xe, Ce, Se, Le, b, observed, v_obs, hs, a, zs, rs, ns, v):
    """The mean over ``observed`` (visited ones) of ``(mean prediction over its visits - v_pi)^2``."""
    K = observed.size
    sums, counts = np.zeros(K), np.zeros(K)
    for j in range(Xe.shape[1]):
        L = Le[b, j]
        _forward(P, Xe[b, j], Ce[b, j], L, hs, a, zs, rs, ns, v)
        for t in range(L):
            for o in range(K):
                if Se[b, j, t] == observed[o]:
                    sums[o] += v[t]
                    counts[o] += 1.0
    total, m = 0.0, 0
    for o in range(K):
        if counts[o] > 0:
            total += (sums[o] / counts[o] - v_obs[o]) ** 2
            m += 1
    return total / m if m > 0 else np.nan


@njit(cache=False)
def _step(p, g, alpha):
    """``p <- p - alpha g``, in place (one-dimensional)."""
    for i in range(p.size):
        p[i] = p[i] - alpha * g[i]


@njit(cache=False)
def _flat(P):
    """The 11 parameters as one-dimensional views (one type, so a loop can index them)."""
    return (P[0].reshape(-1), P[1].reshape(-1), P[2].reshape(-1), P[3].reshape(-1), P[4].reshape(-1),
            P[5].reshape(-1), P[6].reshape(-1), P[7].reshape(-1), P[8].reshape(-1), P[9].reshape(-1), P[10])


@njit(cache=False)
def _row(P0, b, X, C, R, D, lengths, alpha, lam, Xe, Ce, Se, Le, observed, v_obs, out):
    """Row ``b``: its parameters from ``P0``, trained episode by episode, its error curve into ``out``."""
    P = (P0[0][b].copy(), P0[1][b].copy(), P0[2][b].copy(), P0[3][b].copy(), P0[4][b].copy(), P0[5][b].copy(),
         P0[6][b].copy(), P0[7][b].copy(), P0[8][b].copy(), P0[9][b].copy(), P0[10][b:b + 1].copy())
    H = P[9].size
    T = max(X.shape[2], Xe.shape[2])
    hs, zs, rs, ns = np.zeros((T + 1, H)), np.zeros((T, H)), np.zeros((T, H)), np.zeros((T, H))
    a, v, gv = np.zeros((3, H)), np.zeros(T), np.zeros(T)
    out[0] = _error(P, Xe, Ce, Se, Le, b, observed, v_obs, hs, a, zs, rs, ns, v)
    for e in range(X.shape[1]):
        L = lengths[b, e]
        _forward(P, X[b, e], C[b, e], L, hs, a, zs, rs, ns, v)
        _targets(R[b, e], D[b, e], v, L, lam, gv)
        G = (np.zeros_like(P[0]), np.zeros_like(P[1]), np.zeros_like(P[2]), np.zeros_like(P[3]),
             np.zeros_like(P[4]), np.zeros_like(P[5]), np.zeros_like(P[6]), np.zeros_like(P[7]),
             np.zeros_like(P[8]), np.zeros_like(P[9]), np.zeros(1))
        _backward(P, G, X[b, e], C[b, e], L, hs, zs, rs, ns, gv)
        Pf, Gf = _flat(P), _flat(G)
        for i in range(11):
            _step(Pf[i], Gf[i], alpha)
        out[e + 1] = _error(P, Xe, Ce, Se, Le, b, observed, v_obs, hs, a, zs, rs, ns, v)


@njit(cache=False)
def gru_loop(P0, X, C, R, D, lengths, alpha, lam, Xe, Ce, Se, Le, observed, v_obs):
    """The GRU's training and error curve, row by row (``_row``); ``C (B, E, T)``, ``Ce (B, N, Te)``:
    each step's input column (-1: its features in ``X``, ``Xe``)."""
    B, E = lengths.shape
    out = np.zeros((B, E + 1))
    for b in range(B):
        _row(P0, b, X, C, R, D, lengths, alpha[b], lam[b], Xe, Ce, Se, Le, observed, v_obs, out[b])
    return out


def warm_up() -> None:
    """Compile the loop on a tiny input."""
    rng = np.random.default_rng(0)
    H, I = 2, 2
    P0 = tuple(rng.uniform(-0.5, 0.5, (1,) + s) for s in [(H, I)] * 3 + [(H, H)] * 3 + [(H,)] * 4 + [()])
    X = rng.normal(size=(1, 1, 2, I))
    R, D = np.array([[[0.0, 1.0]]]), np.array([[[1.0, 0.0]]])
    S, lengths = np.array([[[0, 1]]], dtype=np.int64), np.array([[2]], dtype=np.int64)
    C = np.array([[[-1, -1]]], dtype=np.int64)
    gru_loop(P0, X, C, R, D, lengths, np.array([0.1]), np.array([0.9]), X, C, S, lengths, np.array([0, 1]),
             np.array([0.5, 1.0]))
