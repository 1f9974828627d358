r"""Tabular RTD(0) with fixed beta and eligibility threshold C, run as a stochastic approximation
(paper, Algorithm 1 with theta, omega tabular and beta fixed; "Asymptotic convergence", Eq. (stoch)).

B chains run in lock-step (leading axis = instance). At every step t, with the current V:

    e_t = beta(s_t) e_{s_t} + (1 - beta(s_t)) e_{t-1}       (e_0 = e_{s_0}: V^beta(s_0) = V(s_0))
    V^beta_t = e_t . V                                       (the whole past, as T^beta defines it)
    w_t(s) = sum_k 1{s_{t-k} = s} c_{t,k} 1{c_{t,k} >= C}    (= e_t when C = 0)
    delta_t = r(s_t) + gamma V(s_{t+1}) - V^beta_t
    N(s) += w_t(s);   V(s) += N(s)^(-kappa) w_t(s) delta_t

The step size N(s)^(-kappa) (kappa in (1/2, 1]) decays with the eligibility a state has received,
so every updated state runs on the same clock and the mean ODE is dV/dt = T^beta V - V, which is
stable iff every eigenvalue of M has real part < 1 (in particular when the spectral radius is < 1).
"""
from __future__ import annotations

import math

import numpy as np

from rvf_tabular.core.rvf import rvf_trace_step_index

from .markov import stationary_distribution

__all__ = ["simulate_rtd0", "RTD0Run", "DIVERGENCE_BOUND"]

#: |V| above this (or non-finite) counts as divergence.
DIVERGENCE_BOUND = 1e8


class RTD0Run:
    """Result of ``simulate_rtd0``: final V (B, n), V at ``checkpoints`` (K, B, n), and ``diverged_at``
    (B,) = the step at which an instance's V left [-1e8, 1e8] or became non-finite (-1 if never;
    diverged instances stop updating and keep their last finite V)."""

    def __init__(self, V, checkpoints, history, diverged_at):
        self.V, self.checkpoints, self.history, self.diverged_at = V, checkpoints, history, diverged_at


def _threshold_lags(beta_min: float, C: float) -> int:
    # Lags k with (1 - beta_min)^k >= C are the only ones that can pass the threshold.
    if beta_min >= 1.0:
        return 1
    return int(math.floor(math.log(C) / math.log1p(-beta_min))) + 1


def _finite(name, value, shape_text):
    arr = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
    if arr is None or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite array {shape_text}, got {value!r:.60}")
    return arr


def _check_inputs(P, r, beta, gamma, C, V0, n_steps, rng, kappa, n_checkpoints):
    P = _finite("P", P, "(B, n, n)")
    if P.ndim != 3 or P.shape[1] != P.shape[2] or P.shape[1] < 1:
        raise ValueError(f"P must have shape (B, n, n), got {P.shape}")
    B, n, _ = P.shape
    if P.min() < 0.0 or np.abs(P.sum(-1) - 1.0).max() > 1e-9:
        raise ValueError("P must be row-stochastic (non-negative rows summing to 1)")
    out = []
    for name, value in (("r", r), ("beta", beta), ("V0", V0)):
        arr = _finite(name, value, f"(n,) or (B, n) = ({B}, {n})")
        if arr.shape not in ((n,), (B, n)) and not (name == "V0" and arr.size == B * n):
            raise ValueError(f"{name} must have shape ({n},) or ({B}, {n}), got {arr.shape}")
        out.append(arr)
    r, beta, V0 = out
    if beta.min() <= 0.0 or beta.max() > 1.0:
        raise ValueError(f"beta must be in (0, 1], got range [{beta.min()}, {beta.max()}]")
    for name, value, lo, hi in (("gamma", gamma, 0.0, 1.0), ("C", C, 0.0, 1.0)):
        if isinstance(value, (bool, np.bool_)) or not np.isscalar(value) and np.ndim(value) != 0 \
                or not np.isfinite(float(value)) or not lo <= float(value) <= hi:
            raise ValueError(f"{name} must be a number in [{lo}, {hi}], got {value!r}")
    if float(gamma) >= 1.0:
        raise ValueError(f"gamma must be < 1 (a continuing chain), got {gamma!r}")
    for name, value in (("n_steps", n_steps), ("n_checkpoints", n_checkpoints)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if not 0.5 < kappa <= 1.0:
        raise ValueError(f"kappa must be in (0.5, 1], got {kappa}")
    return P, np.broadcast_to(r, (B, n)), np.broadcast_to(beta, (B, n)), V0.copy().reshape(B, n)


def simulate_rtd0(P, r, beta, gamma: float, C: float, V0, n_steps: int, rng: np.random.Generator,
                  kappa: float = 0.7, n_checkpoints: int = 20, max_lags: int = 100_000) -> RTD0Run:
    """Run RTD(0) (module docstring) on B chains for ``n_steps`` steps from V0; s_0 ~ stationary.

    P (B, n, n) row-stochastic, r and beta (n,) or (B, n) (beta in (0, 1]), V0 (B, n) or (n,), all
    finite. The trace is Eq. (trace) over one-hot states (``rvf.rvf_trace_step_index``). Returns an
    ``RTD0Run``. Bad input gives a one-line ``ValueError`` naming the argument.
    """
    P, r, beta, V = _check_inputs(P, r, beta, gamma, C, V0, n_steps, rng, kappa, n_checkpoints)
    B, n, _ = P.shape
    rows = np.arange(B)
    cum = np.cumsum(P, axis=-1)
    cum[..., -1] = np.inf
    pi = stationary_distribution(P)
    scum = np.cumsum(pi, -1)
    scum[..., -1] = np.inf
    s = (rng.random((B, 1)) >= scum).sum(-1)
    e = np.zeros((B, n))
    e[rows, s] = 1.0
    use_buffer = C > 0
    if use_buffer:
        L = _threshold_lags(float(beta.min()), C)
        if L > max_lags:
            raise ValueError(f"C={C:g}: {L} lags can pass the threshold (more than max_lags={max_lags})")
        buf_c = np.zeros((B, L))
        buf_s = np.zeros((B, L), dtype=np.int64)
        flat_rows = np.repeat(rows * n, L)
    N = np.zeros((B, n))
    diverged_at = np.full(B, -1, dtype=np.int64)
    alive = np.ones(B, dtype=bool)
    checks = np.unique(np.geomspace(1, n_steps, n_checkpoints).astype(np.int64))
    history = np.empty((checks.size, B, n))
    ci = 0
    uniforms = rng.random((n_steps, B))
    for t in range(n_steps):
        b_s = beta[rows, s]
        if t:
            rvf_trace_step_index(e, s, b_s)                         # Eq. (trace), one-hot x_t
        if use_buffer:
            buf_c *= (1.0 - b_s)[:, None]
            p = t % L
            buf_c[:, p] = b_s
            buf_s[:, p] = s
            vals = np.where(buf_c >= C, buf_c, 0.0)
            w = np.bincount(flat_rows + buf_s.ravel(), weights=vals.ravel(), minlength=B * n).reshape(B, n)
        else:
            w = e
        s_next = (uniforms[t][:, None] >= cum[rows, s]).sum(-1)
        delta = r[rows, s] + gamma * V[rows, s_next] - (e * V).sum(-1)
        w = w * alive[:, None]
        N += w
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(w > 0, w / np.where(N > 0, N, 1.0) ** kappa, 0.0)
        V_new = V + step * delta[:, None]
        bad = alive & ~(np.isfinite(V_new).all(-1) & (np.abs(V_new) <= DIVERGENCE_BOUND).all(-1))
        if bad.any():
            diverged_at[bad] = t
            alive &= ~bad
        V = np.where(alive[:, None], V_new, V)
        s = s_next
        while ci < checks.size and checks[ci] == t + 1:
            history[ci] = V
            ci += 1
    return RTD0Run(V=V, checkpoints=checks, history=history, diverged_at=diverged_at)
