r"""``python -m theory.verify_peers``: search for chains on which a peer's expected update is unstable.

For each case below, random instances (a random episodic chain of ``--states`` states with
termination, a random start distribution, ``--features`` random Gaussian features and random
per-state parameters in the case's range) and then an adversarial hill-climb (a population of
instances, Gaussian steps on every logit, kept when they lower the score) look for an ``A``
(``theory.expected_update``) with an eigenvalue of non-positive real part: there the expected update
``w <- w + alpha (b - A w)`` is not asymptotically stable for any step size, and along that direction
the method can drift away or diverge. The score is ``min Re eig(A) / lambda_min(Phi^T K Phi)`` (``score``; scale free);
an instance with score ``< -1e-9`` is a counterexample (``A`` singular: score 0, at the boundary).

    case        method       parameters                 published guarantee
    td_const    td_lambda    lambda constant in [0, 1]  A positive definite on-policy (Tsitsiklis & Van Roy 1997)
    td_state    td_lambda_sd lambda(s) in [0, 1]        none for a state-dependent lambda
    etd         etd          lambda(s), i(s) in (0, 1]  A positive definite (Sutton, Mahmood & White 2016)
    etd_zero    etd          as etd, i(s) = 0 on some   positive semi-definite only
    ptd         ptd          beta(s) in [0, 1]          convergence with linear features (Anand & Precup 2021)

Then each case's worst instance is run online (``simulate``: the case's learner of the registry on
sampled episodes, zero rewards, ``w0 = 1``, alpha = 1e-4): a counterexample should make it diverge.
Writes ``verify_peers.json`` (per case: fraction of random counterexamples, the worst random and
adversarial scores, and the worst instance found) into ``--out``.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ._cli import (OneLineParser, check_out_dir, finite_float, int_in, nonnegative_int, run_header,
                   write_json_atomic)
from rvf_tabular.core.errors import divergence_bound
from rvf_tabular.learners import get_learner
from rvf_tabular.learners import run as run_learner
from rvf_tabular.processes.mdp import TabularMDP
from rvf_tabular.processes.tasks import NoisyTask, sample_feature_streams

from .expected_update import a_matrix, trace_decay_and_weight

__all__ = ["CASES", "decode", "score", "random_search", "adversarial_search", "simulate", "run", "main"]

#: case -> (method, description)
CASES = {
    "td_const": ("td_lambda", "TD(lambda), constant lambda"),
    "td_state": ("td_lambda_sd", "TD(lambda), state-dependent lambda"),
    "etd": ("etd", "ETD(lambda), interest > 0 everywhere"),
    "etd_zero": ("etd", "ETD(lambda), interest 0 on some states"),
    "ptd": ("ptd", "PTD, state-dependent beta"),
}
COUNTEREXAMPLE_TOL = -1e-9


def _sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def decode(case: str, params: dict, gamma: float, p_term_min: float = 0.02) -> dict:
    """An instance from unconstrained parameters: ``P = softmax(P_logits) * (1 - p_term)`` with
    ``p_term = p_term_min + (1 - p_term_min) sigmoid(t)``, start ``softmax(mu)``, features ``phi``
    as given, and the case's per-state parameters from sigmoids of ``a`` (and ``z``: where
    ``etd_zero`` puts interest 0, ``z < 0``)."""
    n = params["P"].shape[0]
    E = np.exp(params["P"] - params["P"].max(axis=1, keepdims=True))
    p_term = p_term_min + (1.0 - p_term_min) * _sigmoid(params["t"])
    P = E / E.sum(axis=1, keepdims=True) * (1.0 - p_term)[:, None]
    mu = np.exp(params["mu"] - params["mu"].max())
    inst = dict(P=P, start=mu / mu.sum(), phi=params["phi"], gamma=gamma)
    a = _sigmoid(params["a"])
    if case == "td_const":
        inst["lam"] = np.full(n, _sigmoid(params["a"][0]))
    elif case == "td_state":
        inst["lam"] = a
    elif case in ("etd", "etd_zero"):
        inst["lam"] = a
        i = 0.01 + 0.99 * _sigmoid(params["i"])
        inst["interest"] = np.where(params["z"] < 0, 0.0, i) if case == "etd_zero" else i
    elif case == "ptd":
        inst["beta"] = a
    else:
        raise ValueError(f"case must be one of {list(CASES)}, got {case!r}")
    return inst


def score(case: str, inst: dict) -> tuple[float, np.ndarray]:
    """``(min Re eig(A) / lambda_min(Phi^T K Phi), A)`` for an instance, ``K = diag(kappa)`` the expected
    trace weights: the natural scale of ``A`` (for TD(0), ``Re eig(A) >= (1 - gamma) lambda_min``), so
    that an instance cannot approach 0 merely by making ``A`` small or degenerate; ``+inf`` if
    ``Phi^T K Phi`` is singular (the instance says nothing)."""
    P, gamma = inst["P"], inst["gamma"]
    d = np.linalg.solve((np.eye(P.shape[0]) - P).T, inst["start"])
    c, kappa = trace_decay_and_weight(CASES[case][0], P, gamma, d, lam=inst.get("lam"), beta=inst.get("beta"),
                                      interest=inst.get("interest"))
    A, _ = a_matrix(P, gamma, inst["phi"], c, kappa)
    G = inst["phi"].T @ (kappa[:, None] * inst["phi"])
    scale = np.linalg.eigvalsh(0.5 * (G + G.T)).min()
    if not scale > 1e-9 * max(1.0, np.abs(G).max()):
        return np.inf, A
    return float(np.linalg.eigvals(A).real.min() / scale), A


def _random_params(rng, n, F):
    return dict(P=rng.normal(0, 2.0, (n, n)), t=rng.normal(-1.0, 1.5, n), mu=rng.normal(0, 1.0, n),
                phi=rng.normal(0, 1.0, (n, F)), a=rng.normal(0, 2.0, n), i=rng.normal(0, 2.0, n),
                z=rng.normal(0, 1.0, n))


def random_search(case: str, rng, *, instances: int, n: int, F: int, gamma: float) -> dict:
    """Score ``instances`` random instances; returns the fraction of counterexamples and the worst."""
    best, best_params, scores = np.inf, None, np.empty(instances)
    for k in range(instances):
        p = _random_params(rng, n, F)
        scores[k], _ = score(case, decode(case, p, gamma))
        if scores[k] < best:
            best, best_params = scores[k], p
    return dict(fraction_counterexamples=float(np.mean(scores < COUNTEREXAMPLE_TOL)), worst=float(best),
                median=float(np.median(scores)), params=best_params)


def adversarial_search(case: str, rng, *, population: int, iters: int, n: int, F: int, gamma: float,
                       sigma0: float = 1.0, sigma1: float = 0.02) -> dict:
    """(1+1) hill-climbing of a population: each member proposes a Gaussian step on all its parameters
    (scale decaying geometrically from ``sigma0`` to ``sigma1``) and keeps it if the score drops."""
    members = [_random_params(rng, n, F) for _ in range(population)]
    scores = np.array([score(case, decode(case, p, gamma))[0] for p in members])
    for sigma in np.geomspace(sigma0, sigma1, iters):
        for j, p in enumerate(members):
            q = {k: v + sigma * rng.normal(size=v.shape) for k, v in p.items()}
            s, _ = score(case, decode(case, q, gamma))
            if s < scores[j]:
                members[j], scores[j] = q, s
    j = int(np.argmin(scores))
    return dict(worst=float(scores[j]), counterexample=bool(scores[j] < COUNTEREXAMPLE_TOL), params=members[j],
                fraction_of_population_below_zero=float(np.mean(scores < COUNTEREXAMPLE_TOL)))


def _instance_json(case, params, gamma):
    inst = decode(case, params, gamma)
    s, A = score(case, inst)
    return dict({k: np.asarray(v).tolist() for k, v in inst.items()}, score=s, A=A.tolist(),
                eigenvalues_real=np.sort(np.linalg.eigvals(A).real).tolist())


def simulate(case: str, inst: dict, *, alpha: float = 1e-4, episodes: int = 2000, seeds: int = 5, seed: int = 0,
             max_weight: float = 1e6) -> dict:
    """Run the case's online learner (``CASES``: a learner of the registry) on sampled episodes of an
    instance with zero rewards (so ``w* = 0``), from ``w0 = 1``: how many seeds diverge (weights above
    ``max_weight``) and how many end with ``|w|`` above ten times its start (diverged ones included). A
    negative eigenvalue of ``A`` predicts growth for any small step."""
    P, phi = np.asarray(inst["P"]), np.asarray(inst["phi"])
    n, F = phi.shape
    mdp = TabularMDP(P=P, gamma=float(inst["gamma"]), start=np.asarray(inst["start"]))
    task = NoisyTask(f"{case}_instance", mdp, np.vstack([phi, np.zeros(F)]), np.zeros(n, dtype=bool), np.zeros(n),
                     np.arange(n), episodes=episodes)
    streams = sample_feature_streams(task, seed=seed, seeds=seeds)
    learner = get_learner(CASES[case][0])
    with divergence_bound(max_weight):
        out = run_learner(learner.name, streams, alpha=alpha, w0=1.0, on_divergence="mark", **_settings(learner, inst))
    ok = out.diverged_at < 0
    norms = np.linalg.norm(out.weights, axis=2)                  # (seeds, episodes + 1)
    grew = (norms[:, -1] > 10 * norms[:, 0]) | ~ok
    return dict(alpha=alpha, episodes=episodes, seeds=seeds, diverged=int((~ok).sum()),
                diverged_at=out.diverged_at.tolist(), grew_tenfold=int(grew.sum()),
                initial_norm=float(norms[0, 0]), final_norms=norms[:, -1].tolist())


def _settings(learner, inst: dict) -> dict:
    """The instance's parameters as the learner takes them: per state (``Learner.per_state``), or one
    value for the whole chain (a constant per-state array, e.g. TD(lambda)'s lambda)."""
    out = {}
    for k in ("lam", "beta", "interest"):
        if k not in inst or k not in learner.defaults:
            continue
        arr = np.asarray(inst[k], dtype=np.float64)
        if k in learner.per_state:
            out[k] = arr
        elif np.all(arr == arr.flat[0]):
            out[k] = float(arr.flat[0])
        else:
            raise ValueError(f"{learner.name} takes one {k} for every state; the instance's varies")
    return out


def run(*, cases=tuple(CASES), gamma=0.9, states=5, features=3, instances=500, population=24, iters=600,
        seed=0, simulate_episodes=0, progress=None) -> dict:
    """Random then adversarial search for every case; one ``Generator`` per case spawned from ``seed``.
    With ``simulate_episodes > 0``, the worst instance of each case is also run online (``simulate``)."""
    out = {}
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(CASES))]
    for case, rng in zip(CASES, rngs):
        if case not in cases:
            continue
        r = random_search(case, rng, instances=instances, n=states, F=features, gamma=gamma)
        a = adversarial_search(case, rng, population=population, iters=iters, n=states, F=features, gamma=gamma)
        worst = a if a["worst"] <= r["worst"] else r
        out[case] = dict(method=CASES[case][0], description=CASES[case][1],
                         random=dict(instances=instances, fraction_counterexamples=r["fraction_counterexamples"],
                                     worst_score=r["worst"], median_score=r["median"]),
                         adversarial=dict(population=population, iters=iters, worst_score=a["worst"],
                                          counterexample=a["counterexample"]),
                         counterexample_found=bool(min(r["worst"], a["worst"]) < COUNTEREXAMPLE_TOL),
                         worst_instance=_instance_json(case, worst["params"], gamma))
        if simulate_episodes > 0:
            out[case]["simulation"] = simulate(case, out[case]["worst_instance"], episodes=simulate_episodes, seed=seed)
        if progress:
            progress(f"{case}: random worst {r['worst']:+.4f} ({100 * r['fraction_counterexamples']:.1f}% < 0), "
                     f"adversarial worst {a['worst']:+.4f}")
    return out


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="python -m theory.verify_peers", description=__doc__)
    p.add_argument("--cases", default=",".join(CASES), help=f"comma-separated subset of {','.join(CASES)}")
    p.add_argument("--gamma", type=finite_float, default=0.9, help="discount in (0, 1] (default 0.9)")
    p.add_argument("--states", type=int_in(1, 100), default=5, help="states per chain, at most 100 (default 5)")
    p.add_argument("--features", type=int_in(1, 100), default=3, help="features (default 3)")
    p.add_argument("--instances", type=int_in(1, 1_000_000), default=500, help="random instances per case, at most 10^6 (default 500)")
    p.add_argument("--population", type=int_in(1, 10_000), default=24, help="adversarial population (default 24)")
    p.add_argument("--iters", type=int_in(1, 1_000_000), default=600, help="adversarial iterations (default 600)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="integer seed (default 0)")
    p.add_argument("--simulate-episodes", type=nonnegative_int, default=2000,
                   help="episodes of the online run on each case's worst instance, 5 seeds, alpha 1e-4 "
                        "(default 2000; 0 skips it)")
    p.add_argument("--out", type=Path, default=Path("runs/verify_peers"), help="output folder (default runs/verify_peers)")
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    if not cases or any(c not in CASES for c in cases):
        parser.error(f"--cases must be a comma-separated subset of {','.join(CASES)}, got {args.cases!r}")
    if not 0.0 < args.gamma <= 1.0:
        parser.error(f"--gamma must be in (0, 1], got {args.gamma}")
    if args.features > args.states:
        parser.error(f"--features must be at most --states ({args.states}), got {args.features}")
    check_out_dir(parser, args.out)
    t0 = time.perf_counter()

    def progress(msg):
        print(f"[theory.verify_peers] {msg} ({time.perf_counter() - t0:.1f}s)", file=sys.stderr, flush=True)

    res = run(cases=cases, gamma=args.gamma, states=args.states, features=args.features, instances=args.instances,
              population=args.population, iters=args.iters, seed=args.seed,
              simulate_episodes=args.simulate_episodes, progress=progress)
    summary = dict(**run_header("theory.verify_peers", sys.argv[1:] if argv is None else argv, args.seed),
                   config=vars(args) | dict(out=str(args.out)), cases=res, wall_time_s=time.perf_counter() - t0)
    path = write_json_atomic(args.out / "verify_peers.json", summary)
    for case, r in res.items():
        verdict = "COUNTEREXAMPLE" if r["counterexample_found"] else "none found"
        print(f"{case:<9} {r['description']:<40} random worst {r['random']['worst_score']:+.4f} "
              f"({100 * r['random']['fraction_counterexamples']:.1f}% < 0)  adversarial worst "
              f"{r['adversarial']['worst_score']:+.4f}  -> {verdict}"
              + (f"; online run on it: |w| grew tenfold on {r['simulation']['grew_tenfold']}/"
                 f"{r['simulation']['seeds']} seeds ({r['simulation']['diverged']} diverged)"
                 if "simulation" in r else ""))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
