r"""The claims of Theorem 1, checked on concrete chains (used by ``python -m theory.verify``).

For an instance (P, r, beta) with rewards in [R_min, R_min / D] (Assumption 2), Theorem 1 defines
X = {V : V_min <= V(s) <= V_max}, V_min = R_min / (2 - D - gamma), V_max = R_max / (D - gamma)
(R_min, R_max: the instance's smallest and largest reward) and claims that T^beta = b + M V maps X
into X and is a contraction with modulus gamma + (1 - D). Checked per instance:

* modulus:    ||M||_inf = max_s sum_j |M(s, j)| <= gamma + (1 - D)   (the inf-norm modulus, exact);
* maps_X:     max over V in X of (b + M V)(s) <= V_max and min >= V_min, exactly: the extremes of an
              affine map over a box are at its vertices, sum_j max/min(M_sj V_max, M_sj V_min);
* fixed-point iteration V <- b + M V from V_0 in X reaches V* = (I - M)^{-1} b;
* RTD(0) (``theory.simulate``) from the same V_0 ends within ``rtd_rtol`` of its initial distance
  to V* (finite-sample check: "approaches the fixed point").
Only states that are updated (beta(s) >= C when C > 0) have a row; instances with a never-updated
state are counted separately and left out of the fractions.

``adversarial_search`` hill-climbs over P (row-wise softmax of logits, so every P > 0 is ergodic),
beta in [beta_low, 1] and r in [1, 1/D] (sigmoids) to maximise ||M||_inf or to minimise the
X-mapping margin; ``find_c`` bisects on C for the smallest C at which neither the random instances
nor the search exceed the claimed modulus.
"""
from __future__ import annotations

import numpy as np

from .markov import random_ergodic_chains
from .operator import apply_operator, inf_norm, rtd_operator
from .simulate import simulate_rtd0

__all__ = ["box_bounds", "sample_instances", "map_margin", "fixed_point", "fixed_point_iteration",
           "evaluate_claims", "adversarial_search", "OBJECTIVES", "find_c", "beta_low_for", "LOGIT_MAX",
           "MODULUS_ATOL"]

LOGIT_MAX = 12.0
#: ||M||_inf counts as above the claim only beyond this (float rounding of the exact operator).
MODULUS_ATOL = 1e-9
BETA_FLOOR_C0 = 0.05


def beta_low_for(C: float, beta_low: float | None = None) -> float:
    """Lower end of sampled beta: ``beta_low`` if given, else C (C > 0) or 0.05 (C = 0, beta > 0)."""
    if beta_low is not None:
        if not 0.0 < beta_low <= 1.0:
            raise ValueError(f"beta_low must be in (0, 1], got {beta_low}")
        return float(beta_low)
    return float(C) if C > 0 else BETA_FLOOR_C0


def box_bounds(r: np.ndarray, gamma: float, D: float) -> tuple[np.ndarray, np.ndarray]:
    """(V_min, V_max) of Theorem 1 per instance: min(r) / (1 - (gamma - (1-D))), max(r) / (1 - (gamma + (1-D)))."""
    r = np.asarray(r)
    return r.min(-1) / (1.0 - (gamma - (1.0 - D))), r.max(-1) / (1.0 - (gamma + (1.0 - D)))


def sample_instances(rng: np.random.Generator, batch: int, n: int, D: float, beta_low: float) -> dict:
    """Random instances within the assumptions: ergodic P (half Dirichlet(1), half Dirichlet(0.2) rows,
    i.e. near-sparse, all mixed with 1e-3 uniform), r ~ U[1, 1/D], beta ~ U[beta_low, 1]."""
    half = batch // 2
    P = np.concatenate([random_ergodic_chains(half, n, rng, 1.0),
                        random_ergodic_chains(batch - half, n, rng, 0.2)]) if half else \
        random_ergodic_chains(batch, n, rng, 0.2)
    r = rng.uniform(1.0, 1.0 / D, size=(batch, n))
    beta = rng.uniform(beta_low, 1.0, size=(batch, n))
    return {"P": P, "r": r, "beta": beta}


def map_margin(M: np.ndarray, b: np.ndarray, vmin: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """min over updated rows of (V_max - max_X T V, min_X T V - V_min) / (V_max - V_min or 1); >= 0 iff T(X) in X."""
    vmin, vmax = np.asarray(vmin)[..., None, None], np.asarray(vmax)[..., None, None]
    hi = b + np.maximum(M * vmax, M * vmin).sum(-1)
    lo = b + np.minimum(M * vmax, M * vmin).sum(-1)
    vmin, vmax = vmin[..., 0], vmax[..., 0]
    margin = np.minimum(vmax - hi, lo - vmin)
    scale = np.where(vmax - vmin > 0, vmax - vmin, 1.0)
    return np.nanmin(np.where(np.isnan(margin), np.inf, margin), -1) / scale[..., 0]


def fixed_point(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """V* = (I - M)^{-1} b (NaN where I - M is singular)."""
    n = M.shape[-1]
    A = np.eye(n) - M
    out = np.full(b.shape, np.nan)
    ok = np.isfinite(A).all((-1, -2)) & (np.abs(np.linalg.det(np.where(np.isfinite(A), A, 0))) > 1e-13)
    if ok.any():
        out[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return out


def fixed_point_iteration(M, b, V0, V_star, iters: int = 5000, rtol: float = 1e-8) -> np.ndarray:
    """Whether V <- b + M V from V0 reaches V_star (within rtol * max(1, |V*|)) within ``iters``."""
    V = np.array(V0, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(iters):
            V = apply_operator(M, b, V)
        err = np.abs(V - V_star).max(-1)
    tol = rtol * np.maximum(1.0, np.abs(V_star).max(-1))
    return np.isfinite(err) & (err <= tol)


def evaluate_claims(P, r, beta, gamma: float, D: float, C: float, rng: np.random.Generator,
                    rtd_steps: int = 20_000, rtd_rtol: float = 0.2, kappa: float = 0.6,
                    fp_iters: int = 5000) -> dict:
    """All per-instance checks of Theorem 1 for a batch (module docstring); arrays of shape (B,)."""
    op = rtd_operator(P, r, beta, gamma, C, "exact")
    all_updated = op.updated.all(-1)
    M = np.where(op.updated[..., None], op.M, 0.0)
    b = np.where(op.updated, op.b, 0.0)
    vmin, vmax = box_bounds(r, gamma, D)
    V0 = vmin[:, None] + (vmax - vmin)[:, None] * rng.random(np.shape(r))
    modulus = inf_norm(op.M)
    ev = np.linalg.eigvals(M)
    rho = np.where(all_updated, np.abs(ev).max(-1), np.nan)
    re_max = np.where(all_updated, ev.real.max(-1), np.nan)
    V_star = fixed_point(M, b)
    fp_ok = fixed_point_iteration(M, b, V0, V_star, fp_iters)
    run = simulate_rtd0(P, r, beta, gamma, C, V0, rtd_steps, rng, kappa=kappa)
    err0 = np.abs(V0 - V_star).max(-1)
    err1 = np.abs(run.V - V_star).max(-1)
    claimed = gamma + (1.0 - D)
    margin = map_margin(op.M, op.b, vmin, vmax)
    in_X = ((V_star >= vmin[:, None] - 1e-9) & (V_star <= vmax[:, None] + 1e-9)).all(-1)
    return {
        "modulus": modulus,
        "spectral_radius": rho,
        "max_real_eigenvalue": re_max,
        "modulus_within_claim": modulus <= claimed + MODULUS_ATOL,
        "contraction": modulus < 1.0,
        "map_margin": margin,
        "maps_X": margin >= -1e-12,
        "fixed_point_in_X": in_X,
        "fixed_point_iteration": fp_ok,
        "rtd0_error_initial": err0,
        "rtd0_error_final": err1,
        "rtd0_diverged_at": run.diverged_at,
        "rtd0_approaches": (run.diverged_at < 0) & np.isfinite(err1) & (err1 <= rtd_rtol * err0),
        "all_updated": all_updated,
        "min_stationary": op.stationary.min(-1),
        "V_star": V_star,
    }


def _decode(params, beta_low: float, D: float, p_floor: float = 0.0):
    logits, zb, zr = params
    L = np.clip(logits, -LOGIT_MAX, LOGIT_MAX)
    P = np.exp(L - L.max(-1, keepdims=True))
    P /= P.sum(-1, keepdims=True)
    if p_floor:
        P = (1.0 - p_floor) * P + p_floor / P.shape[-1]
    beta = beta_low + (1.0 - beta_low) / (1.0 + np.exp(-np.clip(zb, -30, 30)))
    r = 1.0 + (1.0 / D - 1.0) / (1.0 + np.exp(-np.clip(zr, -30, 30)))
    return P, r, beta


OBJECTIVES = ("modulus", "mapping", "spectral_radius", "max_real_eigenvalue")


def _score(P, r, beta, gamma, D, C, objective):
    op = rtd_operator(P, r, beta, gamma, C, "exact", validate=False)
    if objective == "modulus":
        return inf_norm(op.M), op
    if objective == "mapping":
        vmin, vmax = box_bounds(r, gamma, D)
        return -map_margin(op.M, op.b, vmin, vmax), op
    M = np.where(np.isfinite(op.M), op.M, 0.0)
    ev = np.linalg.eigvals(M)
    return (np.abs(ev).max(-1) if objective == "spectral_radius" else ev.real.max(-1)), op


def adversarial_search(gamma: float, D: float, C: float, n: int, rng: np.random.Generator,
                       beta_low: float, objective: str = "modulus", population: int = 48,
                       iters: int = 250, sigma0: float = 1.5, sigma1: float = 0.05,
                       p_floor: float = 0.0) -> dict:
    """(1+1)-style hill-climbing of a population (lock-step) over (P, beta, r) within the assumptions.

    objective="modulus" maximises ||M||_inf; "mapping" minimises the X-mapping margin;
    "spectral_radius" maximises max |eig(M)| (> 1: fixed-point iteration diverges);
    "max_real_eigenvalue" maximises max Re eig(M) (> 1: the mean ODE dV/dt = T V - V of RTD(0) is
    unstable for any positive per-state step scaling, so RTD(0) moves away from V*). ``p_floor`` mixes
    P with p_floor/n uniform (keeps found chains well mixed, so that simulation can confirm). Each member
    proposes a Gaussian step (scale decaying geometrically from sigma0 to sigma1) on the logits of P
    and on the pre-sigmoid beta and r, and keeps it if its score improves. Returns the best instance.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    params = [rng.normal(0.0, 3.0, (population, n, n)), rng.normal(0.0, 3.0, (population, n)),
              rng.normal(0.0, 3.0, (population, n))]
    score, _ = _score(*_decode(params, beta_low, D, p_floor), gamma, D, C, objective)
    sigmas = np.geomspace(sigma0, sigma1, iters)
    for sigma in sigmas:
        prop = [p + sigma * rng.normal(size=p.shape) for p in params]
        # A third of the proposals move one row of P only: sharp, near-deterministic rows are reachable.
        row_only = rng.random(population) < 1 / 3
        mask = np.zeros((population, n, 1))
        mask[np.arange(population), rng.integers(0, n, population)] = 1.0
        prop[0] = np.where(row_only[:, None, None], params[0] + (prop[0] - params[0]) * mask, prop[0])
        new, _ = _score(*_decode(prop, beta_low, D, p_floor), gamma, D, C, objective)
        better = new > score
        for p, q in zip(params, prop):
            p[better] = q[better]
        score = np.where(better, new, score)
    best = int(np.argmax(score))
    P, r, beta = _decode([p[best:best + 1] for p in params], beta_low, D, p_floor)
    return {"P": P[0], "r": r[0], "beta": beta[0], "score": float(score[best]),
            "scores": score}


def find_c(gamma: float, D: float, n: int, seed: int, instances: int = 64, population: int = 32,
           iters: int = 150, steps: int = 12, progress=None) -> dict:
    """Bisection on C in [0, 1] for the smallest C at which neither random instances nor the
    adversarial search (beta in [C, 1]; beta in [0.05, 1] at C = 0) exceed the claimed modulus.

    Assumes the violation is monotone in C (true for the derived sup gamma + 2 (1 - C) when C > 1/2).
    Returns c_numerical (the upper end of the final bracket), the bracket and the evaluated points.
    """
    claimed = gamma + (1.0 - D)
    seq = np.random.SeedSequence([seed, 7])

    def max_modulus(C: float, child: np.random.SeedSequence) -> float:
        r1, r2 = (np.random.default_rng(s) for s in child.spawn(2))
        lo = beta_low_for(C)
        inst = sample_instances(r1, instances, n, D, lo)
        op = rtd_operator(inst["P"], inst["r"], inst["beta"], gamma, C, "exact", validate=False)
        adv = adversarial_search(gamma, D, C, n, r2, lo, "modulus", population, iters)
        return float(max(np.nanmax(inf_norm(op.M)), adv["score"]))

    children = seq.spawn(steps + 1)
    points = []
    m0 = max_modulus(0.0, children[0])
    points.append((0.0, m0))
    lo, hi = 0.0, 1.0
    if m0 <= claimed + MODULUS_ATOL:
        return {"c_numerical": 0.0, "bracket": [0.0, 0.0], "points": points}
    for i in range(steps):
        mid = 0.5 * (lo + hi)
        m = max_modulus(mid, children[i + 1])
        points.append((mid, m))
        if progress:
            progress(f"find-c: C={mid:.6f} max ||M||_inf found {m:.6f} "
                     f"({'above' if m > claimed + MODULUS_ATOL else 'within'} claim {claimed:.6f})")
        if m > claimed + MODULUS_ATOL:
            lo = mid
        else:
            hi = mid
    return {"c_numerical": hi, "bracket": [lo, hi], "points": points}
