r"""``python -m theory.verify``: check Theorem 1's claims about T^beta numerically.

Samples random instances within the assumptions (ergodic P, rewards in [R_min, R_min / D] with
R_min = 1, beta in [C, 1], V_0 in X), builds T^beta = b + M V exactly (``theory.operator``), and
reports the largest ||M||_inf against the claimed gamma + (1 - D), whether T^beta maps X into X,
whether fixed-point iteration converges, and whether simulated RTD(0) with threshold C and decaying
steps approaches the fixed point, as fractions of the instances; then hill-climbs adversarially for
the largest modulus and the worst X-mapping margin (``theory.checks``). The worst counterexamples are
saved as JSON and can be replayed with ``--replay FILE``. ``--find-c`` bisects on C.

With ``--C`` omitted, C = c_min_printed of ``theory.select_c`` (the smallest C satisfying the paper's
printed inequality). It always exists in [0, 1) for valid (gamma, D); should it not, the code falls
back to c_min_worst_case and then to C = 1 and says so in ``C_source``. At C = 0, beta is sampled in
[0.05, 1] (beta must be > 0) unless ``--beta-low`` says otherwise.

Outputs (default folder ``runs/theory_verify``): ``results.json`` (the run header of
``rvf_tabular.toolkit.output.run_header``, then the numbers; quantities that are undefined, such as the
modulus of an operator with never-updated states, are null), ``moduli.png`` and the counterexamples.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.output import save_figure_atomic

from . import select_c
from ._cli import (OneLineParser, check_out_dir, dumps, finite_float, int_in, nonnegative_int, run_header,
                   write_json_atomic)
from .checks import (MODULUS_ATOL, adversarial_search, beta_low_for, box_bounds, evaluate_claims,
                     find_c, fixed_point, fixed_point_iteration, map_margin, sample_instances)
from .markov import check_beta, check_chain, check_vector
from .operator import inf_norm, rtd_operator
from .simulate import simulate_rtd0

__all__ = ["run", "replay", "main", "DEFAULTS"]

DEFAULTS = dict(gamma=0.5, D=0.8, instances=200, states=5, seed=0, rtd_steps=20_000,
                search_population=48, search_iters=250)


# Theorem 1 assumes beta(s) >= C for every state; a --beta-low below C is allowed (it is how the
# undefined cases are studied) but never silently.
BELOW_C_NOTE = ("beta_low {lo:g} < C {C:g}: beta is sampled outside Theorem 1's assumption beta >= C; "
                "states with beta < C are never updated and their operator is undefined")


def _progress(msg: str) -> None:
    print(f"[theory.verify] {msg}", file=sys.stderr, flush=True)


def default_c(gamma: float, D: float) -> tuple[float, str]:
    """c_min_printed if it exists in [0, 1], else c_min_worst_case, else 1 (with the reason)."""
    c = select_c.c_min_printed(gamma, D)
    if c is not None and 0.0 <= c <= 1.0:
        return c, "c_min_printed (theory.select_c)"
    c = select_c.c_min_worst_case(gamma, D)
    if c is not None and 0.0 <= c <= 1.0:
        return c, "c_min_worst_case (c_min_printed has no value in [0, 1])"
    return 1.0, "1.0 (neither closed form has a value in [0, 1])"


def _instance_record(P, r, beta, gamma, D, C, claims: dict, i: int, source: str) -> dict:
    claimed = gamma + (1.0 - D)
    return {
        "source": source, "gamma": gamma, "D": D, "C": C, "claimed_modulus": claimed,
        "P": np.asarray(P).tolist(), "r": np.asarray(r).tolist(), "beta": np.asarray(beta).tolist(),
        "modulus": float(claims["modulus"][i]),
        "spectral_radius": float(claims["spectral_radius"][i]),
        "max_real_eigenvalue": float(claims["max_real_eigenvalue"][i]),
        "modulus_within_claim": bool(claims["modulus_within_claim"][i]),
        "map_margin": float(claims["map_margin"][i]),
        "maps_X": bool(claims["maps_X"][i]),
        "fixed_point_iteration": bool(claims["fixed_point_iteration"][i]),
        "rtd0_approaches": bool(claims["rtd0_approaches"][i]),
        "rtd0_error_initial": float(claims["rtd0_error_initial"][i]),
        "rtd0_error_final": float(claims["rtd0_error_final"][i]),
        "min_stationary": float(claims["min_stationary"][i]),
        "replay": "python -m theory.verify --replay FILE",
    }


def _summary(P, r, beta, gamma, D, C, claims, i, what) -> dict:
    rec = _instance_record(P, r, beta, gamma, D, C, claims, i, f"adversarial search ({what})")
    return {k: v for k, v in rec.items() if k not in ("P", "r", "beta", "replay")}


def _plot(path: str, moduli: np.ndarray, claimed: float, adv: float, title: str) -> None:
    """Histogram of ||M||_inf over the random instances, with the claimed modulus, the adversarial
    maximum and 1 marked (``rvf_tabular.toolkit.plotting`` style, legend outside the data)."""
    plt = plotting.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    finite = moduli[np.isfinite(moduli)]
    if finite.size:
        spread = np.ptp(finite) > 1e-9 * max(1.0, float(np.abs(finite).max()))
        ax.hist(finite, bins=40 if spread else 1, range=None if spread else (finite.min() - 0.005, finite.max() + 0.005),
                color="0.6", label="random instances")
    ax.axvline(claimed, color="C0", lw=2, label=f"claimed $\\gamma + (1 - D)$ = {claimed:.3f}")
    if np.isfinite(adv):
        ax.axvline(adv, color="C3", lw=2, ls="--", label=f"adversarial max = {adv:.3f}")
    ax.axvline(1.0, color="k", lw=1, ls=":", label="1 (contraction limit)")
    ax.set_xlabel(r"$\|M\|_\infty$ of $T^\beta$")
    ax.set_ylabel("instances")
    ax.set_title(title)
    plotting.legend_outside(fig, ax, ncol=2)
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


def _frac(x: np.ndarray, mask: np.ndarray) -> float | None:
    return float(x[mask].mean()) if mask.any() else None


#: Adversarial searches: (objective, P floor, output file). The eigenvalue searches keep P >= 0.02/n
#: so that the chains they find mix and RTD(0) can be simulated on them.
SEARCHES = (("modulus", 0.0, "worst_counterexample.json"),
            ("mapping", 0.0, "worst_mapping_counterexample.json"),
            ("spectral_radius", 0.02, "worst_spectral_counterexample.json"),
            ("max_real_eigenvalue", 0.02, "worst_ode_counterexample.json"))


def run(gamma: float = 0.5, D: float = 0.8, C: float | None = None, instances: int = 200,
        states: int = 5, seed: int = 0, out: str | None = "runs/theory_verify",
        beta_low: float | None = None, rtd_steps: int = 20_000, search_population: int = 48,
        search_iters: int = 250, do_find_c: bool = False, progress=_progress, header: dict | None = None) -> dict:
    """Run all checks; write results.json (``header`` first, default ``run_header("theory.verify")``),
    moduli.png and the counterexamples into ``out``."""
    t0 = time.perf_counter()
    progress = progress or (lambda msg: None)
    select_c.validate_assumptions(gamma, D)
    for name, value, low in (("states", states, 2), ("search_iters", search_iters, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if C is None:
        C, c_source = default_c(gamma, D)
    else:
        if not 0.0 <= C <= 1.0:
            raise ValueError(f"C must be in [0, 1], got {C}")
        c_source = "--C"
    lo = beta_low_for(C, beta_low)
    claimed = gamma + (1.0 - D)
    s_inst, s_claims, s_adv_claims, *s_search = np.random.SeedSequence(seed).spawn(3 + len(SEARCHES))
    progress(f"gamma={gamma:g} D={D:g} C={C:.6f} ({c_source}), beta in [{lo:g}, 1], "
             f"{instances} instances of {states} states, seed {seed}")
    outside = lo < C
    if outside:
        progress(BELOW_C_NOTE.format(lo=lo, C=C))
    inst = sample_instances(np.random.default_rng(s_inst), instances, states, D, lo)
    progress(f"random instances: exact T^beta, fixed-point iteration, RTD(0) for {rtd_steps} steps")
    cl = evaluate_claims(inst["P"], inst["r"], inst["beta"], gamma, D, C, np.random.default_rng(s_claims),
                         rtd_steps=rtd_steps)
    ok = cl["all_updated"]
    progress(f"adversarial searches ({search_population} x {search_iters} hill-climbing steps each): "
             + ", ".join(obj for obj, _, _ in SEARCHES))
    found = [adversarial_search(gamma, D, C, states, np.random.default_rng(s), lo, obj, search_population,
                                search_iters, p_floor=floor)
             for (obj, floor, _), s in zip(SEARCHES, s_search)]
    aP = np.stack([f["P"] for f in found])
    ar = np.stack([f["r"] for f in found])
    ab = np.stack([f["beta"] for f in found])
    acl = evaluate_claims(aP, ar, ab, gamma, D, C, np.random.default_rng(s_adv_claims), rtd_steps=rtd_steps)

    # Worst instance per criterion: the random instance or the adversarial one, whichever is worse.
    keys = {"modulus": ("modulus", 1), "mapping": ("map_margin", -1),
            "spectral_radius": ("spectral_radius", 1), "max_real_eigenvalue": ("max_real_eigenvalue", 1)}
    worst = {}
    for j, (obj, _, _) in enumerate(SEARCHES):
        key, sign = keys[obj]
        vals = np.where(ok, sign * cl[key], -np.inf)
        i = int(np.argmax(vals)) if ok.any() else None
        if i is not None and vals[i] >= sign * acl[key][j]:
            worst[obj] = _instance_record(inst["P"][i], inst["r"][i], inst["beta"][i], gamma, D, C, cl, i,
                                          f"random instance {i}")
        else:
            worst[obj] = _instance_record(aP[j], ar[j], ab[j], gamma, D, C, acl, j,
                                          f"adversarial search ({obj})")
    max_random = float(np.max(cl["modulus"][ok])) if ok.any() else None
    max_adv = float(acl["modulus"][0])
    finite = [v for v in (max_random, max_adv) if v is not None and np.isfinite(v)]
    max_modulus = max(finite) if finite else None  # undefined (null) when every operator has never-updated states
    fr = {k: _frac(cl[k], ok) for k in ("modulus_within_claim", "contraction", "maps_X",
                                         "fixed_point_iteration", "rtd0_approaches")}
    sc = select_c.report(gamma, D)

    def best(key, fn):
        return float(fn(cl[key][ok])) if ok.any() else None
    result = {
        **(header if header is not None else run_header("theory.verify", [], seed)),
        "gamma": gamma, "D": D, "C": C, "C_source": c_source, "beta_low": lo, "states": states,
        "instances": instances, "seed": seed,
        "claimed_modulus": claimed,
        "max_modulus": max_modulus,
        "fraction_within_claim": fr["modulus_within_claim"],
        "max_modulus_random": max_random,
        "max_modulus_adversarial": max_adv,
        "sup_modulus_derived": gamma + 2.0 * (1.0 - C) if C > 0 else None,
        "fractions": fr,
        "instances_with_never_updated_states": int((~ok).sum()),
        "min_map_margin_random": best("map_margin", np.min),
        "min_map_margin_adversarial": float(acl["map_margin"][1]),
        "max_spectral_radius_random": best("spectral_radius", np.max),
        "max_spectral_radius_adversarial": float(acl["spectral_radius"][2]),
        "max_real_eigenvalue_random": best("max_real_eigenvalue", np.max),
        "max_real_eigenvalue_adversarial": float(acl["max_real_eigenvalue"][3]),
        "adversarial": {obj: _summary(aP[j], ar[j], ab[j], gamma, D, C, acl, j, obj)
                        for j, (obj, _, _) in enumerate(SEARCHES)},
        "rtd0": {"steps": rtd_steps, "kappa": 0.6, "rtol": 0.2,
                 "median_error_initial": best("rtd0_error_initial", np.median),
                 "median_error_final": best("rtd0_error_final", np.median),
                 "diverged": int((cl["rtd0_diverged_at"] >= 0).sum())},
        "select_c": {k: sc[k] for k in ("c_min_printed", "c_min_worst_case", "c_min_printed_literal",
                                        "c_min_modulus", "paper_example_c")},
        "notes": ["null: undefined for these instances (an operator with never-updated states, beta < C, "
                  "has no modulus, spectrum or margin; a fraction over no instance is undefined)"]
                 + ([BELOW_C_NOTE.format(lo=lo, C=C)] if outside else []),
    }
    if do_find_c:
        progress("find-c: bisection on C (random instances + adversarial search at each C)")
        fc = find_c(gamma, D, states, seed, progress=progress)
        result["c_numerical"] = fc["c_numerical"]
        result["find_c"] = {"bracket": fc["bracket"], "points": fc["points"],
                            "c_min_printed": sc["c_min_printed"], "c_min_worst_case": sc["c_min_worst_case"],
                            "c_min_modulus": sc["c_min_modulus"]}
    if out:
        os.makedirs(out, exist_ok=True)
        result["counterexamples"] = {}
        for obj, _, fname in SEARCHES:
            path = os.path.join(out, fname)
            write_json_atomic(path, worst[obj])
            result["counterexamples"][obj] = path
        result["worst_counterexample"] = result["counterexamples"]["modulus"]
        png = os.path.join(out, "moduli.png")
        _plot(png, cl["modulus"][ok], claimed, max_adv, f"$\\gamma$ = {gamma:g}, D = {D:g}, C = {C:.4f}, {states} states")
        result["figure"] = png
    result["elapsed_seconds"] = time.perf_counter() - t0
    if out:
        result["results"] = os.path.join(out, "results.json")
        write_json_atomic(result["results"], result)
    return result


def replay(path: str, rtd_steps: int = 20_000, seed: int = 0) -> dict:
    """Recompute a saved instance (P, r, beta, gamma, D, C) exactly and compare with the stored modulus;
    then run RTD(0) for ``rtd_steps`` steps started exactly at the fixed point V* and report its
    distance to V* at log-spaced steps (it stays near V* if V* is stable, and leaves it otherwise)."""
    try:
        with open(path) as fh:
            rec = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"--replay: cannot read {path!r}: {exc}") from None
    if not isinstance(rec, dict):
        raise ValueError(f"--replay: {path!r} must hold a JSON object, got {type(rec).__name__}")
    missing = [k for k in ("P", "r", "beta", "gamma", "D", "C") if k not in rec]
    if missing:
        raise ValueError(f"--replay: {path!r} lacks keys {missing}")
    for key in ("P", "r", "beta", "gamma", "D", "C"):
        try:
            np.asarray(rec[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"--replay: {path!r}: {key} must be a number or an array of numbers, "
                             f"got {str(rec[key])[:60]!r}") from None
    gamma, D, C = float(rec["gamma"]), float(rec["D"]), float(rec["C"])
    try:
        select_c.validate_assumptions(gamma, D)
        P = check_chain(rec["P"])
        n = P.shape[0]
        r = check_vector(rec["r"], n, "r")
        beta = check_beta(rec["beta"], n)
    except ValueError as exc:
        raise ValueError(f"--replay: {path!r}: {exc}") from None
    op = rtd_operator(P, r, beta, gamma, C, "exact")
    claimed = gamma + (1.0 - D)
    modulus = float(inf_norm(op.M))
    M = np.where(op.updated[:, None], op.M, 0.0)
    b = np.where(op.updated, op.b, 0.0)
    vmin, vmax = box_bounds(r, gamma, D)
    V_star = fixed_point(M[None], b[None])
    fp = fixed_point_iteration(M[None], b[None], np.full((1, n), 0.5 * (vmin + vmax)), V_star)
    out = {
        "file": path, "gamma": gamma, "D": D, "C": C, "claimed_modulus": claimed, "modulus": modulus,
        "modulus_within_claim": modulus <= claimed + MODULUS_ATOL,
        "stored_modulus": rec.get("modulus"),
        "reproduced": rec.get("modulus") is not None and abs(modulus - rec["modulus"]) <= 1e-12,
        "spectral_radius": float(np.abs(np.linalg.eigvals(M)).max()),
        "max_real_eigenvalue": float(np.linalg.eigvals(M).real.max()),
        "map_margin": float(map_margin(op.M[None], op.b[None], np.array([vmin]), np.array([vmax]))[0]),
        "fixed_point_iteration": bool(fp[0]),
        "never_updated": op.never_updated,
        "row_norms": np.abs(op.M).sum(-1).tolist(),
    }
    out["maps_X"] = out["map_margin"] >= -1e-12
    if np.isfinite(V_star).all() and op.updated.all():
        run = simulate_rtd0(P[None], r[None], beta[None], gamma, C, V_star, rtd_steps,
                            np.random.default_rng(np.random.SeedSequence(seed)), kappa=0.6)
        dist = np.abs(run.history[:, 0] - V_star[0]).max(-1)
        out["rtd0_from_fixed_point"] = {"steps": run.checkpoints.tolist(), "distance": dist.tolist(),
                                        "diverged_at": int(run.diverged_at[0])}
    return out


def _text(res: dict) -> str:
    f = res["fractions"]

    def pct(x):
        return "n/a" if x is None else f"{100 * x:.1f}%"

    def num(x, fmt=".6f"):
        return "undefined" if x is None or not np.isfinite(x) else format(x, fmt)
    lines = [
        f"gamma={res['gamma']:g} D={res['D']:g} C={res['C']:.6f} [{res['C_source']}], beta in "
        f"[{res['beta_low']:g}, 1], {res['instances']} instances x {res['states']} states, seed {res['seed']}",
        f"claimed modulus gamma + (1 - D)          = {res['claimed_modulus']:.6f}",
        f"largest ||M||_inf: random {num(res['max_modulus_random'])}, adversarial "
        f"{num(res['max_modulus_adversarial'])}" + (f" (derived sup gamma + 2(1 - C) = {res['sup_modulus_derived']:.6f})"
                                                  if res["sup_modulus_derived"] is not None else ""),
        f"random instances with ||M||_inf <= claim: {pct(f['modulus_within_claim'])}; with ||M||_inf < 1: "
        f"{pct(f['contraction'])}",
        f"T^beta maps X into X: {pct(f['maps_X'])} of random instances; worst margin: random "
        f"{num(res['min_map_margin_random'], '+.4g')}, adversarial {num(res['min_map_margin_adversarial'], '+.4g')} (< 0 fails)",
        f"spectral radius of M: random max {num(res['max_spectral_radius_random'])}, adversarial "
        f"{num(res['max_spectral_radius_adversarial'])} (> 1: fixed-point iteration diverges; > claim: no norm "
        f"gives the claimed modulus)",
        f"max Re eig(M): random {num(res['max_real_eigenvalue_random'])}, adversarial "
        f"{num(res['max_real_eigenvalue_adversarial'])} (> 1: RTD(0)'s mean ODE is unstable)",
        f"fixed-point iteration converges: {pct(f['fixed_point_iteration'])}; RTD(0) ({res['rtd0']['steps']} "
        f"steps) approaches the fixed point: {pct(f['rtd0_approaches'])} (median distance "
        f"{num(res['rtd0']['median_error_initial'], '.3g')} -> {num(res['rtd0']['median_error_final'], '.3g')}, "
        f"{res['rtd0']['diverged']} diverged)",
    ]
    adv = res["adversarial"]
    lines.append("adversarial instances (modulus / mapping / spectral / ODE search): RTD(0) approaches V*: "
                 + " / ".join(str(adv[k]["rtd0_approaches"]) for k in adv))
    if res["instances_with_never_updated_states"]:
        lines.append(f"{res['instances_with_never_updated_states']} instances have never-updated states "
                     f"(beta < C): T^beta undefined there, left out of the fractions ('undefined' above)")
    if "c_numerical" in res:
        fc = res["find_c"]
        lines.append(f"find-c: smallest C with no instance above the claim c_numerical = "
                     f"{res['c_numerical']:.6f} (bracket {fc['bracket'][0]:.6f}..{fc['bracket'][1]:.6f}); "
                     f"closed forms: c_min_printed {fc['c_min_printed']:.6f}, c_min_worst_case "
                     f"{fc['c_min_worst_case']:.6f}, derived (1+D)/2 {fc['c_min_modulus']:.6f}")
    if "counterexamples" in res:
        lines.append("worst instances (replay: python -m theory.verify --replay FILE): "
                     + ", ".join(f"{k} -> {v}" for k, v in res["counterexamples"].items()))
        lines.append(f"wrote {res['results']} and {res['figure']} ({res['elapsed_seconds']:.1f} s)")
    return "\n".join(lines)


def _replay_text(rep: dict) -> str:
    ok = {True: "holds", False: "FAILS"}
    return "\n".join([
        f"replay {rep['file']}: gamma={rep['gamma']:g} D={rep['D']:g} C={rep['C']:.6f}",
        f"||M||_inf = {rep['modulus']:.12f} (stored {rep['stored_modulus']}, reproduced: {rep['reproduced']})"
        f"; claimed {rep['claimed_modulus']:.6f}: {ok[rep['modulus_within_claim']]}",
        f"row norms {np.round(rep['row_norms'], 6).tolist()}; spectral radius {rep['spectral_radius']:.6f}; "
        f"max Re eig {rep['max_real_eigenvalue']:.6f}",
        f"maps X into X: {ok[rep['maps_X']]} (margin {rep['map_margin']:+.4g}); fixed-point iteration "
        f"converges: {rep['fixed_point_iteration']}; never-updated states: {rep['never_updated']}",
    ] + (["RTD(0) started at V*: distance to V* after steps "
          + ", ".join(f"{s}: {d:.3g}" for s, d in zip(rep["rtd0_from_fixed_point"]["steps"],
                                                      rep["rtd0_from_fixed_point"]["distance"])
                      if s in _log_marks(rep["rtd0_from_fixed_point"]["steps"]))]
         if "rtd0_from_fixed_point" in rep else []))


def _log_marks(steps: list) -> set:
    # About one checkpoint per decade for the text output (all of them are in the JSON).
    marks, last = set(), None
    for s in steps:
        dec = int(np.log10(s))
        if dec != last:
            marks.add(s)
            last = dec
    marks.add(steps[-1])
    return marks


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="python -m theory.verify",
                      description="Check Theorem 1's claims about T^beta (modulus gamma + (1 - D), X -> X, "
                                  "fixed-point convergence, RTD(0) convergence) on random and adversarial "
                                  "ergodic chains.")
    p.add_argument("--gamma", type=finite_float, default=DEFAULTS["gamma"], help="discount (default 0.5)")
    p.add_argument("--D", type=finite_float, default=DEFAULTS["D"], help="Assumption 2's D (default 0.8)")
    p.add_argument("--C", type=finite_float, default=None,
                   help="eligibility threshold in [0, 1] (default: c_min_printed from theory.select_c)")
    p.add_argument("--instances", type=int_in(1, 1_000_000), default=DEFAULTS["instances"],
                   help="random instances, at most 10^6 (default 200)")
    p.add_argument("--states", type=int_in(2, 100), default=DEFAULTS["states"],
                   help="states per chain, in [2, 100] (default 5; one state has M = gamma whatever beta: "
                        "nothing to check)")
    p.add_argument("--seed", type=nonnegative_int, default=DEFAULTS["seed"], help="integer seed (default 0)")
    p.add_argument("--beta-low", type=finite_float, default=None,
                   help="sample beta in [beta_low, 1], beta_low in (0, 1] (default: C, or 0.05 when C = 0). "
                        "Theorem 1 assumes beta >= C: a beta_low below C samples outside it on purpose (states "
                        "with beta < C are never updated, so their operator is undefined: null in the JSON), "
                        "and the run says so on stderr and in results.json's notes")
    p.add_argument("--rtd-steps", type=int_in(1, 100_000_000), default=DEFAULTS["rtd_steps"],
                   help="steps of simulated RTD(0) per instance (default 20000)")
    p.add_argument("--search-iters", type=int_in(1, 1_000_000), default=DEFAULTS["search_iters"],
                   help="hill-climbing steps of the adversarial search, >= 1 (default 250)")
    p.add_argument("--search-population", type=int_in(1, 10_000), default=DEFAULTS["search_population"],
                   help="parallel hill-climbers (default 48)")
    p.add_argument("--find-c", action="store_true",
                   help="also bisect on C in [0, 1] for the smallest C with no instance above the claimed "
                        "modulus; the bisection picks its own C values, seeded by --seed on --states states with "
                        "its own sizes (64 instances, 32 x 150 search steps), while --C, --beta-low, "
                        "--instances, --search-* and --rtd-steps set the main checks, which still run")
    p.add_argument("--out", default="runs/theory_verify",
                   help="output folder for results.json, moduli.png, counterexamples, checked before the run "
                        "(default runs/theory_verify)")
    p.add_argument("--replay", metavar="FILE", default=None, help="recompute a saved counterexample and exit")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.replay:
            rep = replay(args.replay, rtd_steps=args.rtd_steps, seed=args.seed)
            print(dumps(rep) if args.json else _replay_text(rep))
            return 0
        select_c.validate_assumptions(args.gamma, args.D)
        if args.C is not None and not 0.0 <= args.C <= 1.0:
            raise ValueError(f"--C must be in [0, 1], got {args.C}")
        if args.beta_low is not None and not 0.0 < args.beta_low <= 1.0:
            raise ValueError(f"--beta-low must be in (0, 1], got {args.beta_low}")
        check_out_dir(parser, args.out)
        res = run(header=run_header("theory.verify", sys.argv[1:] if argv is None else argv, args.seed),gamma=args.gamma, D=args.D, C=args.C, instances=args.instances, states=args.states,
                  seed=args.seed, out=args.out, beta_low=args.beta_low, rtd_steps=args.rtd_steps,
                  search_population=args.search_population, search_iters=args.search_iters,
                  do_find_c=args.find_c)
    except ValueError as exc:
        parser.error(str(exc))
    print(dumps(res) if args.json else _text(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
