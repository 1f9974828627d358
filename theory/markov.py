"""Ergodic Markov chains for the theory checks: validation, stationary and time-reversed chains, sampling.

Everything accepts one chain ``P`` of shape (n, n) or a batch of shape (B, n, n) (leading axis =
instance); vectors (r, beta) have shape (n,) or (B, n). float64 throughout.
"""
from __future__ import annotations

import bisect
import math

import numpy as np
from scipy.sparse.csgraph import connected_components, shortest_path

__all__ = ["as_real", "check_chain", "check_vector", "check_beta", "check_gamma", "check_threshold", "period",
           "stationary_distribution", "reversed_chain", "sample_paths", "random_ergodic_chains"]

ROW_SUM_ATOL = 1e-10


def _as_batch(P: np.ndarray) -> tuple[np.ndarray, bool]:
    return (P[None], True) if P.ndim == 2 else (P, False)


def period(P: np.ndarray) -> int:
    """Period of an irreducible chain: gcd over edges u->v of (d(u) + 1 - d(v)), d = BFS distance."""
    A = (np.asarray(P) > 0).astype(np.int8)
    dist = shortest_path(A, method="D", unweighted=True, indices=0)
    u, v = np.nonzero(A)
    diffs = (dist[u] + 1 - dist[v]).astype(np.int64)
    return int(np.gcd.reduce(np.abs(diffs))) if diffs.size else 0


def as_real(name: str, value) -> float:
    """``value`` as a Python float: ints, floats, NumPy real scalars (``np.float32(0.5)``) and 0-d real
    arrays are accepted; booleans, strings, complex numbers, larger arrays and NaN/inf give a one-line
    ``ValueError`` naming ``name``."""
    arr = value if isinstance(value, np.ndarray) else None
    if isinstance(value, (bool, np.bool_)) or (arr is not None and arr.dtype == bool):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    if arr is not None:
        if arr.ndim != 0 or not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
            raise ValueError(f"{name} must be a finite real number (a scalar or 0-d array), got {value!r}")
        value = arr.item()
    if isinstance(value, (np.integer, np.floating)):
        value = value.item()
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    return float(value)


def check_chain(P, name: str = "P") -> np.ndarray:
    """Return P as float64 after checking: square (n, n) or (B, n, n), finite, >= 0, rows sum to 1,
    irreducible and aperiodic (ergodic). ValueError naming ``name`` otherwise."""
    P = np.asarray(P, dtype=np.float64)
    if P.ndim not in (2, 3) or P.shape[-1] != P.shape[-2] or P.shape[-1] < 1:
        raise ValueError(f"{name} must be a square matrix of shape (n, n) or a batch (B, n, n), "
                         f"got shape {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError(f"{name} must be finite, got non-finite entries")
    if (P < 0).any():
        raise ValueError(f"{name} must be non-negative, got min entry {P.min():g}")
    sums = P.sum(-1)
    bad = np.abs(sums - 1.0) > ROW_SUM_ATOL
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise ValueError(f"{name} must be row-stochastic (rows sum to 1 within {ROW_SUM_ATOL:g}), got "
                         f"row {tuple(int(i) for i in idx)} summing to {sums[tuple(idx)]:.12g}")
    batch, _ = _as_batch(P)
    for i, Pi in enumerate(batch):
        where = f" (instance {i})" if P.ndim == 3 else ""
        ncomp, _labels = connected_components(Pi > 0, directed=True, connection="strong")
        if ncomp != 1:
            raise ValueError(f"{name} must be an ergodic chain: it is not irreducible{where} "
                             f"({ncomp} strongly connected classes)")
        d = period(Pi)
        if d != 1:
            raise ValueError(f"{name} must be an ergodic chain: it is periodic with period {d}{where}")
    return P


def check_vector(x, n: int, name: str, batch: int | None = None) -> np.ndarray:
    """Return x as float64 of shape (n,) or (batch, n), finite; ValueError naming ``name`` otherwise."""
    x = np.asarray(x, dtype=np.float64)
    shapes = [(n,)] + ([(batch, n)] if batch is not None else [])
    if x.shape not in shapes:
        raise ValueError(f"{name} must have shape {' or '.join(map(str, shapes))}, got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} must be finite, got non-finite entries")
    return x


def check_beta(beta, n: int, batch: int | None = None) -> np.ndarray:
    """beta(s) in (0, 1] for every state."""
    beta = check_vector(beta, n, "beta", batch)
    if (beta <= 0).any() or (beta > 1).any():
        bad = beta[(beta <= 0) | (beta > 1)].flat[0]
        raise ValueError(f"beta must be in (0, 1] for every state, got {bad:g}")
    return beta


def _real_or_none(value):
    """``value`` as a float if it is a real number (a Python or NumPy scalar, or a 0-d real array; not a
    bool), else None."""
    try:
        return as_real("value", value)
    except ValueError:
        return None


def check_gamma(gamma) -> float:
    """0 <= gamma < 1 (a real scalar: Python, NumPy, or a 0-d array)."""
    g = _real_or_none(gamma)
    if g is None or not 0.0 <= g < 1.0:
        raise ValueError(f"gamma must be a number in [0, 1), got {gamma!r}")
    return g


def check_threshold(C) -> float:
    """0 <= C <= 1 (a real scalar: Python, NumPy, or a 0-d array)."""
    c = _real_or_none(C)
    if c is None or not 0.0 <= c <= 1.0:
        raise ValueError(f"C must be a number in [0, 1], got {C!r}")
    return c


def stationary_distribution(P: np.ndarray) -> np.ndarray:
    """pi with pi P = pi, sum(pi) = 1 (solves (I - P)^T pi = 0 with one equation replaced by sum = 1)."""
    P = np.asarray(P, dtype=np.float64)
    n = P.shape[-1]
    A = np.swapaxes(np.eye(n) - P, -1, -2).copy()
    A[..., -1, :] = 1.0
    rhs = np.zeros(P.shape[:-1])
    rhs[..., -1] = 1.0
    pi = np.linalg.solve(A, rhs[..., None])[..., 0]
    return np.clip(pi, 0.0, None) / np.clip(pi, 0.0, None).sum(-1, keepdims=True)


def reversed_chain(P: np.ndarray, pi: np.ndarray | None = None) -> np.ndarray:
    """Time reversal: P~(s, s') = pi(s') P(s', s) / pi(s) = Pr(s_{t-1} = s' | s_t = s) under pi."""
    P = np.asarray(P, dtype=np.float64)
    pi = stationary_distribution(P) if pi is None else pi
    return np.swapaxes(P, -1, -2) * pi[..., None, :] / pi[..., :, None]


def sample_paths(P: np.ndarray, n_steps: int, rng: np.random.Generator,
                 start: np.ndarray | None = None) -> np.ndarray:
    """States s_0..s_{n_steps-1} of B chains in lock-step, shape (B, n_steps); P of shape (B, n, n).

    s_0 ~ ``start`` (default: each chain's stationary distribution); one uniform per chain and step,
    s_{t+1} = the first s' with cumsum(P[s_t])[s'] > u (inverse CDF).
    """
    P = np.asarray(P, dtype=np.float64)
    B, n, _ = P.shape
    cum = np.cumsum(P, axis=-1)
    cum[..., -1] = np.inf  # rows sum to 1 up to rounding; never step past the last state
    if start is None:
        start = stationary_distribution(P)
    scum = np.cumsum(start, axis=-1)
    scum[..., -1] = np.inf
    u = rng.random((B, n_steps))
    out = np.empty((B, n_steps), dtype=np.int64)
    s = (u[:, 0:1] >= scum).sum(-1)
    out[:, 0] = s
    if B == 1:  # one chain: plain-Python bisection is ~10x faster than a numpy call per step
        rows_cum = [list(row[:-1]) for row in cum[0]]
        uu, path, state = u[0].tolist(), [0] * n_steps, int(s[0])
        path[0] = state
        for t in range(1, n_steps):
            state = bisect.bisect_right(rows_cum[state], uu[t])
            path[t] = state
        out[0] = path
        return out
    rows = np.arange(B)
    for t in range(1, n_steps):
        s = (u[:, t:t + 1] >= cum[rows, s]).sum(-1)
        out[:, t] = s
    return out


def random_ergodic_chains(batch: int, n: int, rng: np.random.Generator, concentration: float = 1.0,
                          floor: float = 1e-3) -> np.ndarray:
    """B random ergodic chains: Dirichlet(concentration) rows mixed with floor/n uniform (all P > 0)."""
    if n < 1 or batch < 1:
        raise ValueError(f"batch and n must be >= 1, got batch={batch}, n={n}")
    if not 0.0 < floor <= 1.0:
        raise ValueError(f"floor must be in (0, 1], got {floor}")
    g = rng.gamma(concentration, size=(batch, n, n))
    g /= np.maximum(g.sum(-1, keepdims=True), 1e-300)
    rowsum_zero = ~np.isfinite(g).all(-1, keepdims=True) | (g.sum(-1, keepdims=True) == 0)
    g = np.where(rowsum_zero, 1.0 / n, g)
    P = (1.0 - floor) * g + floor / n
    return P / P.sum(-1, keepdims=True)
