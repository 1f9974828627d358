"""The GRU's batched cell, backward pass and evaluation give the floats of the per-step code they replaced.

``learners.gru`` runs each time step as a few NumPy calls on the whole batch (buffers reused, the z and
r gates' sums in one ``einsum``), the head once over all steps, the gradients as sums over the steps
after the backward loop, each row over its own episode's steps only, and the evaluation over a
longest-first prefix of (row, sequence) pairs. The reference below is the per-step code it replaced
(one ``einsum`` per gate and step, gradients accumulated step by step, evaluation compacted every
quarter). Every float must be the same, bit for bit: the forward values and states, every gradient,
the evaluation values, and the learners' parameters, predictions, error curves and divergence marks.

Bit-identical on any machine: both sides reduce with the same ``einsum`` kernels over the same axis
(NumPy's own sum-of-products loop, never BLAS, the reduced axis of the same length and contiguous), or
add the same terms one step after another; everything else is the same elementwise ufuncs.
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from rvf_tabular.core.errors import divergence_bound
from rvf_tabular.core.rvf import sigmoid
from rvf_tabular.evaluate import run_task
from rvf_tabular.learners import gru as G
from rvf_tabular.processes.envs import random_walk
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from rvf_tabular.processes.tasks import make_task, sample_feature_streams

pytestmark = pytest.mark.bitwise


# ---- the reference: the per-step code the batched one replaced ------------------------------------------------
def _ref_input_block(S, obs):
    if obs.dtype.kind == "f":
        return np.einsum("bhi,bnti->bnth", S["W"], obs)
    return S["W"].transpose(0, 2, 1)[np.arange(obs.shape[0])[:, None, None], obs]


def _ref_cell(S, xin, hp):
    H = S["H"]
    zr = sigmoid(xin[..., :2 * H] + np.einsum("bhk,bnk->bnh", S["U_zr"], hp) + S["b_zr"][:, None])
    z, r = zr[..., :H], zr[..., H:]
    n = np.tanh(xin[..., 2 * H:] + np.einsum("bhk,bnk->bnh", S["U_n"], r * hp) + S["b_n"][:, None])
    return z, r, n, (1.0 - z) * hp + z * n


def _ref_head(S, h):
    return np.einsum("bh,bnh->bn", S["w"], h) + S["c"][:, None]


def ref_forward(params, obs):
    B, N, T = obs.shape[:3]
    S = G._stacked(params)
    h = np.zeros((B, N, S["H"]))
    cache = dict(obs=obs, h=[h], z=[], r=[], n=[])
    values = np.empty((B, N, T))
    for t in range(T):
        if t % 64 == 0:
            xin = _ref_input_block(S, obs[:, :, t:t + 64])
        z, r, n, h = _ref_cell(S, xin[:, :, t % 64], h)
        values[:, :, t] = _ref_head(S, h)
        for k, v in (("h", h), ("z", z), ("r", r), ("n", n)):
            cache[k].append(v)
    return values, cache


def ref_predict(params, obs, lengths=None):
    B, N, T = obs.shape[:3]
    values = np.zeros((B, N, T))
    steps = np.full((B, N), T) if lengths is None else np.broadcast_to(np.minimum(lengths, T), (B, N))
    S = G._stacked(params)
    bi, ni = np.nonzero(steps > 0)
    run = steps[bi, ni]
    P = {k: (v if k == "H" else v[bi]) for k, v in S.items()}
    h, xin = np.zeros((bi.size, 1, S["H"])), None
    for t in range(T):
        alive = run > t
        if 4 * int(alive.sum()) <= 3 * alive.size:
            bi, ni, run, h = bi[alive], ni[alive], run[alive], h[alive]
            P = {k: (v if k == "H" else v[alive]) for k, v in P.items()}
            if t % 64:
                xin = xin[alive]
        if bi.size == 0:
            break
        if t % 64 == 0:
            xin = _ref_input_block(P, obs[bi, ni, t:t + 64][:, None])[:, 0]
        h = _ref_cell(P, xin[:, None, t % 64], h)[3]
        values[bi, ni, t] = _ref_head(P, h)[:, 0]
    return np.where(np.arange(T) < steps[..., None], values, 0.0)


def _ref_input_grad(gW, da, obs, rows):
    if obs.dtype.kind == "f":
        gW += np.einsum("bnh,bni->bhi", da, obs)
        return
    g = gW.transpose(0, 2, 1)
    for j in range(obs.shape[1]):
        g[rows, obs[:, j]] += da[:, j]


def ref_backward(params, cache, g_values):
    obs = cache["obs"]
    B, N, T = obs.shape[:3]
    grads = {name: np.zeros_like(p) for name, p in params.items()}
    dh_next = np.zeros((B, N, params["b_z"].shape[1]))
    grads["c"] = g_values.sum(axis=(1, 2))
    for t in range(T - 1, -1, -1):
        hp, h, z, r, n = cache["h"][t], cache["h"][t + 1], cache["z"][t], cache["r"][t], cache["n"][t]
        gv = g_values[:, :, t]
        grads["w"] += np.einsum("bn,bnh->bh", gv, h)
        dh = dh_next + gv[:, :, None] * params["w"][:, None, :]
        dn, dz, dhp = dh * z, dh * (n - hp), dh * (1.0 - z)
        da_n = dn * (1.0 - n * n)
        d_rh = np.einsum("bhk,bnh->bnk", params["U_n"], da_n)
        dr = d_rh * hp
        dhp += d_rh * r
        da_z, da_r = dz * z * (1.0 - z), dr * r * (1.0 - r)
        dhp += np.einsum("bhk,bnh->bnk", params["U_z"], da_z) + np.einsum("bhk,bnh->bnk", params["U_r"], da_r)
        for gate, da in (("z", da_z), ("r", da_r), ("n", da_n)):
            _ref_input_grad(grads["W_" + gate], da, obs[:, :, t], np.arange(B))
            grads["b_" + gate] += da.sum(axis=1)
        grads["U_z"] += np.einsum("bnh,bnk->bhk", da_z, hp)
        grads["U_r"] += np.einsum("bnh,bnk->bhk", da_r, hp)
        grads["U_n"] += np.einsum("bnh,bnk->bhk", da_n, r * hp)
        dh_next = dhp
    return grads


def _ref_episode(params, obs, lengths):
    """The learners' episode with the reference: every step of every row, gradients in the packed layout."""
    values, cache = ref_forward(params, obs)
    return values, lambda g: G._pack(ref_backward(params, cache, g))


# ---- checks --------------------------------------------------------------------------------------------------
def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    if a.dtype.kind == "f":
        a, b = a.view(np.int64), b.view(np.int64)
    return np.array_equal(a, b)


def _params(B, I, H, scale, seed):
    p = G.gru_init([np.random.default_rng(seed + i) for i in range(B)], I, H)
    return {k: v * scale for k, v in p.items()}  # scale 4: saturated gates, sigmoid's two branches


@pytest.mark.parametrize("B, N, T, H, I, ids, scale", [
    c for c in itertools.product((1, 3), (1, 2), (1, 7, 70), (1, 3, 10), (1, 19), (False, True), (1.0, 4.0))
    if not (c[5] and c[4] == 1)])
def test_forward_backward_and_predict_give_the_per_step_floats(B, N, T, H, I, ids, scale):
    rng = np.random.default_rng(B * 1000 + N * 100 + T + H + I)
    p = _params(B, I, H, scale, seed=T)
    obs = (rng.integers(0, I, (B, N, T)) if ids
           else rng.standard_normal((B, N, T, I)) * np.exp(rng.uniform(-3, 3, (B, N, T, I))))
    v0, c0 = ref_forward(p, obs)
    v1, c1 = G.gru_forward(p, obs)
    assert same(v0, v1) and same(np.stack(c0["h"]), c1["h"])
    g = rng.standard_normal((B, N, T)) * (rng.random((B, N, T)) < 0.8)  # exact zeros, as on masked steps
    g0, g1 = ref_backward(p, c0, g), G.gru_backward(p, c1, g)
    for name in G.PARAM_NAMES:
        assert same(g0[name], g1[name]), name
    for lengths in (None, rng.integers(0, T + 1, (B, N)), rng.integers(0, T + 2, N)):
        assert same(ref_predict(p, obs, lengths), G.gru_predict(p, obs, lengths))


def test_gradient_sums_stay_in_step_order_with_cancelling_terms():
    """Terms of 1e16 and 1 whose sum depends on the order: the sums over steps are step after step."""
    B, N, T, H, I = 2, 1, 9, 2, 3
    p = _params(B, I, H, 1.0, seed=4)
    obs = np.random.default_rng(0).standard_normal((B, N, T, I))
    _, c0 = ref_forward(p, obs)
    _, c1 = G.gru_forward(p, obs)
    g = np.tile([1e16, 1.0, -1e16, 1.0, 3.0, 1e16, -1.0, -1e16, 1.0], (B, N, 1))
    g0, g1 = ref_backward(p, c0, g), G.gru_backward(p, c1, g)
    assert all(same(g0[name], g1[name]) for name in G.PARAM_NAMES)


def _bits_of_output(out):
    parts = [out.diverged_at, out.extras["params"]["W_z"]] + [out.extras[k] for k in sorted(out.extras)
                                                               if k != "params"]
    return parts + [out.extras["params"][k] for k in G.PARAM_NAMES]


@pytest.mark.parametrize("alpha", [0.5, np.array([0.3, 40.0, 2.0, 0.05, 80.0, 0.5])])
def test_gru_on_episodes_of_different_lengths_gives_the_reference_floats(monkeypatch, alpha):
    """The random walk's episodes differ in length, so rows skip their padded steps; rates of 40 and 80
    take parameters past the bound of 3 (marked rows keep their last parameters)."""
    mdp = random_walk(7)
    ep = sample_episodes(mdp, seed_streams(3, 6), 12)
    assert len(set(ep.lengths.ravel())) > 3
    probe = np.array([[3, 4, 5, 6, 7], [3, 2, 1, 7, 7]])
    kw = dict(alpha=alpha, lam=0.9, hidden=4, probe=probe, mdp=mdp, on_divergence="mark")
    with divergence_bound(3.0):
        new = G.gru(ep, **kw)
        monkeypatch.setattr(G, "_episode", _ref_episode)
        monkeypatch.setattr(G, "gru_predict", ref_predict)
        ref = G.gru(ep, **kw)
    if np.ndim(alpha):
        assert (new.diverged_at >= 0).sum() >= 2
    for a, b in zip(_bits_of_output(ref), _bits_of_output(new)):
        assert same(a, b)


def test_gru_with_nonzero_padding_runs_every_step(monkeypatch):
    """Padded steps with a discount other than +0 would reach the targets: every step then runs."""
    ep = sample_episodes(random_walk(5), seed_streams(1, 3), 6)
    pad = np.arange(ep.rewards.shape[-1]) >= ep.lengths[..., None]
    ep.discounts[pad] = 0.5
    assert not G._zero_padding(ep.rewards, ep.discounts, ep.lengths)
    new = G.gru(ep, alpha=0.4, lam=0.8, hidden=3)
    monkeypatch.setattr(G, "_episode", _ref_episode)
    ref = G.gru(ep, alpha=0.4, lam=0.8, hidden=3)
    assert all(same(a, b) for a, b in zip(_bits_of_output(ref), _bits_of_output(new)))


@pytest.mark.parametrize("task_name, length, alpha", [("random_walk", 7, np.array([0.3, 0.3, 30.0, 1.0])),
                                                      ("ychain", 4, 0.5)])
def test_gru_on_feature_streams_gives_the_reference_floats(monkeypatch, task_name, length, alpha):
    """The suite's path (``evaluate.run_task``): training on per-visit features, the error curve along
    evaluation episodes, divergence marks. The random walk's features are one-hot, so the learner reads
    ids there; the reference reads the feature vectors."""
    task = make_task(task_name, length)
    streams = sample_feature_streams(task, seed=2, seeds=4, episodes=15)
    hyper = dict(alpha=alpha, lam=0.9)
    new, err_new = run_task(task, "gru", streams, hyper, on_divergence="mark")
    monkeypatch.setattr(G, "_episode", _ref_episode)
    monkeypatch.setattr(G, "gru_predict", ref_predict)
    monkeypatch.setattr(G, "visit_columns", lambda stream: None)   # the reference reads the feature vectors
    ref, err_ref = run_task(task, "gru", streams, hyper, on_divergence="mark")
    assert same(err_ref, err_new)
    assert all(same(a, b) for a, b in zip(_bits_of_output(ref), _bits_of_output(new)))
