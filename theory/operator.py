r"""The operator T^beta that tabular RTD(0) with fixed beta and threshold C approximates (paper,
"Asymptotic convergence", Eq. (decompose) and Theorem 1).

Definition, from the update itself. Along a stationary trajectory of an ergodic chain, the eligibility
of the state visited k steps ago is

    c_{t,k} = beta(s_{t-k}) prod_{j<k} (1 - beta(s_{t-j})),      V^beta_t = sum_{k>=0} c_{t,k} V(s_{t-k})

(the whole past; sum_k c_{t,k} = 1 almost surely), and RTD(0) adds
alpha c_{t,k} (r(s_t) + gamma V(s_{t+1}) - V^beta_t) to V(s_{t-k}) for every lag with c_{t,k} >= C.
With w_t(s) = sum_k 1{s_{t-k} = s} c_{t,k} 1{c_{t,k} >= C}, the mean update defines

    T^beta V(s) = V(s) + E[w_t(s) (r(s_t) + gamma V(s_{t+1}) - V^beta_t)] / E[w_t(s)],

the paper's E[r_t + gamma V(s_{t+1}) + Delta_t(s_i)] weighted by eligibility. It is affine,
T^beta V = b + M V, and undefined on states with E[w_t(s)] = 0 (never updated; for C > 0 these are
exactly the states with beta(s) < C): their rows are NaN and flagged in ``updated``, never invented.

Facts used by the checks (each is a test):
* Constant V: V^beta_t = V, so T^beta(V + k 1) = T^beta V + gamma k 1, i.e. every row of M sums to gamma.
* C = 0 and beta = 1: w_t(s) = 1{s_t = s}, V^beta_t = V(s_t), so M = gamma P and b = r (Bellman).
* Row norms, any C > 0: row s of M is the eligibility-weighted mean of e_s + gamma e_{s_{t+1}} -
  coef(V^beta_t), and coef(V^beta_t) is a probability vector with mass >= c_{t,k} >= C on s, so
  ||e_s - coef||_1 <= 2 (1 - C) and ||M(s,.)||_1 <= gamma + 2 (1 - C).
* C > 1/2 with beta >= C: only the lag k = 0 passes the threshold (c_{t,k} <= 1 - beta(s_t) < C for
  k >= 1), so M = gamma P + diag(1 - beta)(I - H) with H the stochastic matrix of E[V^beta_{t-1} | s_t]
  below, and b = r.
* The bound is tight: on the cycle 0 -> 1 -> 2 -> 0 (plus eps noise) with beta = (1, C, 1), state 1 is
  updated at lag 0 only, H(1,.) ~ e_0, P(1,.) ~ e_2, so ||M(1,.)||_1 -> gamma + 2 (1 - C). The sup of
  ||M||_inf over chains with beta in [C, 1] is gamma + 2 (1 - C), not the gamma + (1 - D) of
  Theorem 1, unless C >= (1 + D)/2.

Exact method. The tail of V^beta before the updated state is handled in closed form with the
time-reversed chain P~(s, s') = pi(s') P(s', s) / pi(s): by the Markov property the past before s_{t-k}
is independent of the path after it, and E[V^beta_{t-1} | s_t = s] = (H V)(s) with

    H = P~ (diag(beta) + diag(1 - beta) H)   =>   H = (I - P~ diag(1 - beta))^{-1} P~ diag(beta).

* C > 0: the lags with c_{t,k} >= C form a finite tree of forward paths s_{t-k} -> ... -> s_t (c only
  shrinks along a path, and it is 0 beyond a state with beta = 1); they are enumerated level by level,
  carrying E[coefficients of V^beta_t | path] = beta(s_t) e_{s_t} + (1 - beta(s_t)) (...), started from
  beta(x_0) e_{x_0} + (1 - beta(x_0)) H(x_0, .).
* C = 0: every lag counts and the sums over paths are geometric series. With D1 = diag(1 - beta),
  G = (I - P D1)^{-1}, G2 = (I - P D1^2)^{-1} (for x_0 = s):
      E[w]          = pi(s) beta(s) (G 1)(s)
      E[w r(s_t)]   = pi(s) beta(s) (G r)(s)
      E[w e_{s_{t+1}}] = pi(s) beta(s) (G P)(s, .)
      E[w coef(V^beta_t)] = pi(s) beta(s) [G diag(beta) diag(G2 1) + diag((1 - beta) G2 1) H](s, .)

Monte Carlo method: one long stationary trajectory (after a burn-in that covers the truncation lag
below), eligibilities computed for every lag until prod(1 - beta) <= 1e-15 (the neglected part of
V^beta has weight below that), and ratio estimators with batch-means standard errors.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .markov import (check_beta, check_chain, check_gamma, check_threshold, check_vector,
                     reversed_chain, sample_paths, stationary_distribution)

__all__ = ["RTDOperator", "rtd_operator", "apply_operator", "past_value_matrix", "inf_norm", "MC_TRUNCATION"]

#: Monte Carlo truncates V^beta_t where prod(1 - beta) over the lags drops below this.
MC_TRUNCATION = 1e-15


def apply_operator(M: np.ndarray, b: np.ndarray, V: np.ndarray) -> np.ndarray:
    """The affine operator ``T^beta V = b + M V`` (batched over leading axes)."""
    return b + np.einsum("...ij,...j->...i", M, V)


@dataclass(frozen=True)
class RTDOperator:
    """T^beta V = b + M V on the updated states (leading batch axis if the chain was a batch).

    M (.., n, n) and b (.., n) have NaN rows where ``updated`` is False (never updated: undefined).
    ``weight`` is E[w_t(s)] per step under the stationary distribution (the denominator).
    ``stderr_M`` / ``stderr_b`` / ``stderr_weight``: Monte Carlo batch-means standard errors (None for
    "exact").
    ``n_paths``: number of enumerated paths (exact, C > 0); ``n_steps``: trajectory length (MC).
    """

    M: np.ndarray
    b: np.ndarray
    updated: np.ndarray
    weight: np.ndarray
    stationary: np.ndarray
    gamma: float
    C: float
    method: str
    stderr_M: np.ndarray | None = None
    stderr_b: np.ndarray | None = None
    stderr_weight: np.ndarray | None = None
    n_paths: int | None = None
    n_steps: int | None = None

    @property
    def never_updated(self) -> list:
        """Indices of never-updated states (a list of lists for a batch)."""
        if self.updated.ndim == 1:
            return [int(i) for i in np.flatnonzero(~self.updated)]
        return [[int(i) for i in np.flatnonzero(~u)] for u in self.updated]

    def apply(self, V: np.ndarray) -> np.ndarray:
        """T^beta V = b + M V (NaN on never-updated states)."""
        return apply_operator(self.M, self.b, V)

    def modulus(self) -> np.ndarray:
        """||M||_inf over the updated rows (the inf-norm contraction modulus of T^beta there)."""
        return inf_norm(self.M)


def inf_norm(M: np.ndarray) -> np.ndarray:
    """max_s sum_j |M(s, j)| over rows that are not NaN (nan if no row is defined)."""
    rows = np.abs(M).sum(-1)
    return np.where(np.isnan(rows).all(-1), np.nan, np.nanmax(np.where(np.isnan(rows), -np.inf, rows), -1))


def past_value_matrix(P: np.ndarray, beta: np.ndarray, pi: np.ndarray | None = None) -> np.ndarray:
    """H with E[V^beta_{t-1} | s_t = s] = (H V)(s): H = (I - P~ diag(1-beta))^{-1} P~ diag(beta)."""
    P = np.asarray(P, dtype=np.float64)
    Pr = reversed_chain(P, pi)
    n = P.shape[-1]
    A = np.eye(n) - Pr * (1.0 - beta)[..., None, :]
    return np.linalg.solve(A, Pr * beta[..., None, :])


def _finish(Z, numM, bnum, pi, gamma, C, method, **extra) -> RTDOperator:
    n = Z.shape[-1]
    updated = Z > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        M = np.eye(n) + numM / Z[..., None]
        b = bnum / Z
    M = np.where(updated[..., None], M, np.nan)
    b = np.where(updated, b, np.nan)
    return RTDOperator(M=M, b=b, updated=updated, weight=Z, stationary=pi, gamma=gamma, C=C,
                       method=method, **extra)


def _exact_c0(P, r, beta, gamma, pi, H):
    """C = 0: the geometric series over all lags in closed form (module docstring)."""
    n = P.shape[-1]
    I = np.eye(n)
    d1 = 1.0 - beta
    G = np.linalg.inv(I - P * d1[..., None, :])
    G2 = np.linalg.inv(I - P * (d1 ** 2)[..., None, :])
    g1, g21 = G.sum(-1), G2.sum(-1)
    lead = (pi * beta)[..., :, None]
    Z = (pi * beta) * g1
    bnum = (pi * beta) * np.einsum("...ij,...j->...i", G, r)
    within = G * (beta * g21)[..., None, :]
    tail = (d1 * g21)[..., :, None] * H
    numM = lead * (gamma * (G @ P) - within - tail)
    return Z, numM, bnum


def _exact_enumerate(P, r, beta, gamma, C, pi, H, max_paths):
    """C > 0: enumerate forward paths x_0 -> ... -> x_k with c = beta(x_0) prod_{i=1..k} (1-beta(x_i)) >= C.

    All instances of a batch are enumerated together (paths carry their instance index)."""
    B, n, _ = P.shape
    Z = np.zeros(B * n)
    bnum = np.zeros(B * n)
    numM = np.zeros((B * n, n))
    inst, x0 = np.divmod(np.arange(B * n), n)
    xk = x0.copy()
    prob = pi[inst, x0]
    c = beta[inst, x0]
    vb = (1.0 - c)[:, None] * H[inst, x0]
    vb[np.arange(B * n), x0] += c
    keep = c >= C
    inst, x0, xk, prob, c, vb = inst[keep], x0[keep], xk[keep], prob[keep], c[keep], vb[keep]
    total = 0
    while inst.size:
        total += inst.size
        if total > max_paths:
            raise ValueError(f"C={C:g}: the thresholded eligibility reaches more than max_paths={max_paths}"
                             f" paths; use method='monte_carlo', a larger C, or larger beta")
        w = prob * c
        key = inst * n + x0
        Z += np.bincount(key, weights=w, minlength=B * n)
        bnum += np.bincount(key, weights=w * r[inst, xk], minlength=B * n)
        np.add.at(numM, key, w[:, None] * (gamma * P[inst, xk] - vb))
        # Extend every path by one step forward to each successor y.
        newprob = prob[:, None] * P[inst, xk]
        newc = c[:, None] * (1.0 - beta[inst])
        ok = (newprob > 0) & (newc >= C)
        i_path, y = np.nonzero(ok)
        if not i_path.size:
            break
        by = beta[inst[i_path], y]
        vb = vb[i_path] * (1.0 - by)[:, None]
        vb[np.arange(i_path.size), y] += by
        inst, x0, xk = inst[i_path], x0[i_path], y
        prob, c = newprob[i_path, y], newc[i_path, y]
    return Z.reshape(B, n), numM.reshape(B, n, n), bnum.reshape(B, n), total


def _monte_carlo(P, r, beta, gamma, C, rng, n_steps, n_batches, max_lag):
    """One stationary trajectory; eligibilities per lag (forward products, as in the enumeration)."""
    n = P.shape[0]
    bmin = float(beta.min())
    if bmin >= 1.0:
        n_lags = 1
    else:
        n_lags = int(math.ceil(math.log(MC_TRUNCATION) / math.log1p(-bmin))) + 1
    if n_lags > max_lag:
        raise ValueError(f"beta: min beta={bmin:g} needs {n_lags} lags for the Monte Carlo truncation "
                         f"(more than max_lag={max_lag}); use larger beta")
    burn = n_lags
    total = burn + n_steps + 1
    s = sample_paths(P[None], total, rng)[0]
    omb = 1.0 - beta[s]
    c = beta[s].copy()          # c[tau] = eligibility of the state at time tau, k steps later
    vb = np.zeros((n_steps, n))  # coefficients of V^beta_t
    W = np.zeros((n_steps, n)) if C > 0 else vb
    rows = np.arange(n_steps)
    for k in range(n_lags):
        if k:
            c[:total - k] *= omb[k:]
        ck, sk = c[burn - k: burn + n_steps - k], s[burn - k: burn + n_steps - k]
        vb[rows, sk] += ck
        if C > 0:
            m = ck >= C
            if m.any():
                W[rows[m], sk[m]] += ck[m]
    cur, nxt = s[burn: burn + n_steps], s[burn + 1: burn + n_steps + 1]
    L = n_steps // n_batches
    used = L * n_batches
    Wb = W[:used].reshape(n_batches, L, n)
    Gb = -vb[:used].copy()
    Gb[rows[:used], nxt[:used]] += gamma
    Gb = Gb.reshape(n_batches, L, n)
    num_b = np.einsum("bls,blj->bsj", Wb, Gb)
    z_b = Wb.sum(1)
    bnum_b = np.einsum("bls,bl->bs", Wb, r[cur[:used]].reshape(n_batches, L))
    Z, numM, bnum = z_b.sum(0), num_b.sum(0), bnum_b.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio_M, ratio_b = numM / Z[:, None], bnum / Z
        zbar = Z / n_batches
        se_M = np.sqrt(((num_b - ratio_M * z_b[:, :, None]) ** 2).sum(0) / (n_batches * (n_batches - 1))) \
            / zbar[:, None]
        se_b = np.sqrt(((bnum_b - ratio_b * z_b) ** 2).sum(0) / (n_batches * (n_batches - 1))) / zbar
    se_w = z_b.std(0, ddof=1) / np.sqrt(n_batches) / L
    # Per-step normalisation so that weight matches the exact E[w_t(s)].
    return Z / used, numM / used, bnum / used, se_M, se_b, se_w, used


def rtd_operator(P, r, beta, gamma, C: float = 0.0, method: str = "exact", *,
                 rng: np.random.Generator | None = None, seed: int | None = None,
                 n_steps: int = 200_000, n_batches: int = 50, max_paths: int = 2_000_000,
                 max_lag: int = 100_000, validate: bool = True) -> RTDOperator:
    """(M, b) of T^beta V = b + M V for RTD(0) with fixed beta and eligibility threshold C (module doc).

    P: (n, n) ergodic row-stochastic (or a batch (B, n, n) for method="exact"); r: reward r(s) per
    state; beta: beta(s) in (0, 1]; gamma in [0, 1); C in [0, 1].
    method="exact": closed form (C = 0) or path enumeration (C > 0; ValueError past ``max_paths``).
    method="monte_carlo": one trajectory of ``n_steps`` steps from ``rng`` (or ``seed``), standard
    errors from ``n_batches`` batch means.
    """
    if method not in ("exact", "monte_carlo"):
        raise ValueError(f"method must be 'exact' or 'monte_carlo', got {method!r}")
    gamma = check_gamma(gamma)
    C = check_threshold(C)
    if validate:
        P = check_chain(P)
    else:
        P = np.asarray(P, dtype=np.float64)
    n = P.shape[-1]
    batch = P.shape[0] if P.ndim == 3 else None
    r = check_vector(r, n, "r", batch)
    beta = check_beta(beta, n, batch)
    if batch is not None:
        r = np.broadcast_to(r, (batch, n))
        beta = np.broadcast_to(beta, (batch, n))
    if method == "monte_carlo":
        if P.ndim != 2:
            raise ValueError(f"P must have shape (n, n) for method='monte_carlo', got {P.shape}")
        for name, val, lo in (("n_steps", n_steps, 2), ("n_batches", n_batches, 2)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {val!r}")
        if n_steps < 2 * n_batches:
            raise ValueError(f"n_steps must be >= 2 * n_batches = {2 * n_batches}, got {n_steps}")
        if rng is None:
            rng = np.random.default_rng(np.random.SeedSequence(0 if seed is None else seed))
        Z, numM, bnum, se_M, se_b, se_w, used = _monte_carlo(P, r, beta, gamma, C, rng, n_steps, n_batches,
                                                       max_lag)
        pi = stationary_distribution(P)
        op = _finish(Z, numM, bnum, pi, gamma, C, method, n_steps=used)
        se_M = np.where(op.updated[:, None], se_M, np.nan)
        se_b = np.where(op.updated, se_b, np.nan)
        return RTDOperator(**{**op.__dict__, "stderr_M": se_M, "stderr_b": se_b, "stderr_weight": se_w})
    Pb, rb, bb = (P, r, beta) if batch is not None else (P[None], r[None], beta[None])
    pi = stationary_distribution(Pb)
    H = past_value_matrix(Pb, bb, pi)
    if C == 0.0:
        Z, numM, bnum = _exact_c0(Pb, rb, bb, gamma, pi, H)
        n_paths = None
    else:
        Z, numM, bnum, n_paths = _exact_enumerate(Pb, rb, bb, gamma, C, pi, H, max_paths)
    op = _finish(Z, numM, bnum, pi, gamma, C, method, n_paths=n_paths)
    if batch is None:
        op = RTDOperator(**{**op.__dict__, "M": op.M[0], "b": op.b[0], "updated": op.updated[0],
                            "weight": op.weight[0], "stationary": op.stationary[0]})
    return op
