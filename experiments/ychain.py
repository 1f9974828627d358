"""The aliased Y-chain (paper, "Partially observable multi-chain domain"; geometry in ``rvf_tabular.envs.y_chain``).

Methods of the learner registry (``rvf_tabular.learners``) learn on the same sampled episodes
(common random numbers), every seed in lock-step. By default the paper's five, at the settings of
its appendix (each learner's ``ychain`` protocol; each setting is a flag ``--NAME-SETTING``):

    name       label      target
    td0        TD(0)      one-step TD, one-hot of the observation
    td_lambda  TD(lambda) lambda-return (backward view, accumulating traces), lambda 0.9
    gru        GRU        lambda-return of its own predictions, lambda 0.9, 10 hidden units, BPTT
    rtd        RTD        lambda-return on V^beta, lambda 0.9 (forward view), beta learned
    ortd       O-RTD      the same with beta = Y_CHAIN_ORTD_BETA

(the paper's figure labels the recurrent ones "RTD(0)" although its runs use the lambda-return
target; the earlier names ``rtd0`` and ``ortd0`` are accepted by ``--methods``). Any other registered
learner or spec ``name:key=value`` can be added to ``--methods`` (``--plugin FILE`` for your own): one
that has no Y-chain settings is tuned on its own grid first, on ``--search-seeds`` seeds spawned from
``--search-seed`` (separate episodes), by the score of ``--search`` below, and runs at the best point.
The error on the aliased states, after each episode with that episode's parameters, is the mean over
T1 and B1 (the paper's S4, S5) of ``|estimate - V_true|``: V^beta along the path from the start to the
state for RTD and O-RTD, the GRU's prediction at that step of the path, and V of the shared
observation for TD. Writes ``results.json`` (the run header of ``rvf_tabular.toolkit.output.run_header``; per
method the per-episode mean and standard error over seeds and every seed's curve, the final beta per
observation, divergences; the config) and ``ychain.png`` into ``--out`` (default ``runs/ychain``).

    python -m experiments.ychain                     # the paper's figure at its appendix's settings
    python -m experiments.ychain --search            # + the appendix's learning-rate / lambda grid
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from rvf_tabular.core import stats
from rvf_tabular.core.errors import beyond_bound, divergence_bound, value_bound
from rvf_tabular.evaluate import initial_weights
from rvf_tabular.learners import LEARNERS, method
from rvf_tabular.learners import run as run_method_on
from rvf_tabular.processes.envs import Y_CHAIN_ALIASED, y_chain
from rvf_tabular.processes.sampling import as_paths, check_paths, path_from_start, sample_episodes, seed_streams
from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.cli import (EXIT_STATUS, OneLineParser, add_plugin_argument, check_out_dir, load_plugins,
                                     nonnegative_int, note_aliases, one_line_errors, parse_methods, positive_int,
                                     setting_flag)
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic
from rvf_tabular.toolkit.search import best_point, grid_points, lock_step_batches, row_settings

ALL_METHODS = ("td0", "td_lambda", "gru", "rtd", "ortd")
PROTOCOL = "ychain"
REPORT_EPISODES = (20, 50, 100, 200, 500)
SCORE = "mean over episodes 1..E of the seed-mean aliased error"


# ---- the problem ------------------------------------------------------------------------------------
def observation_names(mdp) -> list[str]:
    return ["/".join(mdp.state_name(s) for s in np.flatnonzero(mdp.obs == o)) for o in range(mdp.n_obs)]


def method_kwargs(hp: dict) -> dict:
    """The learner's keyword arguments for an experiment's settings (a list, e.g. O-RTD's beta, as an array)."""
    return {k: (np.asarray(v, dtype=np.float64) if isinstance(v, list) else v) for k, v in hp.items()}


def target_description(spec: str, hp: dict) -> str:
    """The method's description and the settings it runs at."""
    return f"{method(spec).learner.description}; " + ", ".join(f"{k}={v}" for k, v in hp.items()
                                                                if not isinstance(v, list))


# ---- running ----------------------------------------------------------------------------------------
def probe_paths(mdp):
    """The paths from the start to each aliased state (checked against the process)."""
    return check_paths(as_paths([path_from_start(mdp, s) for s in Y_CHAIN_ALIASED], mdp.n_states), mdp)


def aliased_errors(spec, out, mdp, phi):
    """``(rows, E + 1, 2)`` signed errors on the aliased states, before training and after each episode:
    the learner's prediction at the end of the path to each (``predicts="paths"``) or V of its observation."""
    aliased = np.array(Y_CHAIN_ALIASED)
    v_true = mdp.true_values()[aliased]
    if method(spec).learner.predicts == "values":
        est = (out.weights @ phi[: mdp.n_states].T)[:, :, aliased]
    else:
        est = out.extras["probe_predictions"][:, :, :, -1]
    return est - v_true


def run_learner(spec, hp, mdp, batch, phi, rows=None, seed=0):
    """Run one method on ``batch`` through the registry (``rows``: the seed row of each learner row,
    settings per row); a learner with random initial parameters (the GRU) draws them from ``seed``."""
    with divergence_bound(value_bound(1.0, mdp.gamma)):  # |reward| <= 1: ten times 1 / (1 - gamma)
        out = run_method_on(spec, batch, phi, initial_weights(mdp, phi, 0.0), mdp=mdp, probe=probe_paths(mdp), rows=rows,
                  seed=seed, on_divergence="mark", **method_kwargs(hp))
    if not np.isnan(out.weights).all():  # a learner without linear weights (the GRU) checks its own parameters
        out.diverged_at = beyond_bound(out.weights, out.diverged_at)
    return out


def seed_stats(x, ok):
    """Mean and standard error (``rvf_tabular.core.stats``) over the rows ``ok`` of ``x (rows, ...)``, and the
    number of rows used; None where no row (mean) or fewer than two rows (s.e.) are left."""
    mean, se = stats.mean_and_se(x[ok])
    return mean, se, int(ok.sum())


def run_method(key, hp, mdp, batch, phi, seed):
    t0 = time.perf_counter()
    out = run_learner(key, hp, mdp, batch, phi, seed=seed)
    runtime = time.perf_counter() - t0
    err = aliased_errors(key, out, mdp, phi)
    ok = out.diverged_at < 0
    abs_err, sq_err = np.abs(err).mean(-1), (err ** 2).mean(-1)
    mean, se, n = seed_stats(abs_err, ok)
    sq_mean, sq_se, _ = seed_stats(sq_err, ok)
    res = dict(label=method(key).label, target=target_description(key, hp), hyper=hp, n_seeds_used=n,
               mean=mean, stderr=se, sq_mean=sq_mean, sq_stderr=sq_se, runtime_s=round(runtime, 3),
               per_seed=np.where(np.isfinite(abs_err), abs_err, np.nan),  # (seeds, E + 1); diverged: null
               diverged=dict(seeds=np.flatnonzero(~ok).tolist(), episodes=out.diverged_at[~ok].tolist()))
    E = abs_err.shape[1] - 1
    res["at_episodes"] = {str(k): (None if mean is None else float(mean[k])) for k in REPORT_EPISODES if k <= E}
    if "beta_obs" in out.extras:
        beta = out.extras["beta_obs"][:, -1]  # (seeds, n_obs) after the last episode
        b_mean, b_se, _ = seed_stats(beta, ok)
        res["final_beta"] = dict(observations=observation_names(mdp), mean=b_mean, stderr=b_se,
                                 per_seed=beta, aliased_observation=int(mdp.obs[Y_CHAIN_ALIASED[0]]))
    return res


def _summary(r) -> str:
    if "error" in r:
        return r["error"]
    final = "n/a" if r["mean"] is None else f"{r['mean'][-1]:.3f}"
    div = f", diverged seeds {r['diverged']['seeds']}" if r["diverged"]["seeds"] else ""
    return f"{r['runtime_s']:.2f}s, final error {final}{div}"


def run(args, progress=True) -> dict:
    """Every requested method on one batch of episodes; the content of ``results.json``."""
    mdp = y_chain()
    phi = mdp.one_hot_features()
    t0 = time.perf_counter()
    batch = sample_episodes(mdp, seed_streams(args.seed, args.seeds), args.episodes)
    hps, tuned = hyper_parameters(args, mdp, phi)
    results = {}
    for key in args.methods:
        try:
            results[key] = run_method(key, hps[key], mdp, batch, phi, args.seed)
        except (ArithmeticError, RuntimeError) as exc:  # a failure of one method must not lose the others
            results[key] = dict(label=method(key).label, hyper=hps[key], error=f"{type(exc).__name__}: {exc}")
        if key in tuned:
            results[key]["tuned"] = tuned[key]
        if progress:
            print(f"[ychain] {key}: {_summary(results[key])}", file=sys.stderr)
    aliased = list(Y_CHAIN_ALIASED)
    return dict(
        **run_header("experiments.ychain", getattr(args, "argv", None), args.seed),
        config=dict(seeds=args.seeds, episodes=args.episodes, seed=args.seed, methods=list(args.methods),
                    gamma=mdp.gamma, hyper={k: hps[k] for k in args.methods}, search_seed=args.search_seed,
                    search_seeds=args.search_seeds),
        metric=("error on the aliased states: mean over T1 and B1 of |estimate - V_true|, after each episode "
                "(index 0: before the first); estimate = V^beta along the path from the start (rtd, ortd), "
                "the GRU's prediction at that step of the path (gru), V of the shared observation (td0, "
                "td_lambda). sq_mean: the same with squared errors. per_seed: every seed's curve of the error "
                "(rows in seed order; null after a divergence)."),
        aliased_states=[mdp.state_name(s) for s in aliased], true_values=mdp.true_values()[aliased],
        episodes=list(range(args.episodes + 1)), methods=results,
        runtime_s=round(time.perf_counter() - t0, 3))


# ---- search -----------------------------------------------------------------------------------------
def search_method(spec, given: dict, mdp, phi, batch, S, seed, grid=None) -> dict:
    """Every point of the method's grid (its ``ychain`` protocol's, or its own; or ``grid``), each
    lock-step batch in one run (rows = points x seeds), over ``given`` settings. Score: the mean over
    episodes 1..E of the seed-mean aliased error (lower is better); a point with a diverged seed is
    reported and not ranked."""
    t0 = time.perf_counter()
    m = method(spec)
    points = grid_points(m.grid(PROTOCOL) if grid is None else grid)
    rows = []
    for idx in lock_step_batches(m.learner, points):
        group = [points[i] for i in idx]
        hp = {**given, **row_settings(m.learner, group, S)}
        tiles = np.tile(np.arange(S), len(group))
        out = run_learner(spec, hp, mdp, batch, phi, rows=tiles, seed=seed)
        err = np.abs(aliased_errors(spec, out, mdp, phi)).mean(-1).reshape(len(group), S, -1)
        ok = (out.diverged_at < 0).reshape(len(group), S)
        for c, e, k in zip(group, err, ok):
            curve = e.mean(0)
            rows.append(dict(config=c, score=float(curve[1:].mean()) if k.all() else None,
                             final=float(curve[-1]) if k.all() else None, diverged_seeds=int((~k).sum())))
    ranked = sorted([r for r in rows if r["score"] is not None], key=lambda r: r["score"])
    best = rows[best_point([r["score"] for r in rows])] if ranked else None
    # The TD methods' error on the aliased states is exactly 0.9 for every setting: say so.
    ties = sum(abs(r["score"] - best["score"]) <= 1e-12 for r in ranked) if best else 0
    return dict(best=best, n_tied_with_best=ties, top5=ranked[:5], n_configs=len(rows),
                n_diverged=sum(r["diverged_seeds"] > 0 for r in rows), all=rows,
                runtime_s=round(time.perf_counter() - t0, 2))


def appendix_search(args, progress=True) -> dict:
    """The appendix's grid for every requested method on the evaluation episodes (``search_method``)."""
    mdp = y_chain()
    phi = mdp.one_hot_features()
    S = args.seeds
    batch = sample_episodes(mdp, seed_streams(args.seed, S), args.episodes)
    hps, _ = hyper_parameters(args, mdp, phi, tune=False)
    report = dict(grid={k: list(v) for k, v in _appendix_grid(args.methods).items()}, score=SCORE, methods={})
    for key in args.methods:
        r = report["methods"][key] = search_method(key, hps[key], mdp, phi, batch, S, args.seed)
        best = r["best"]
        if progress:
            print(f"[ychain search] {key}: best {best['config'] if best else None} score "
                  f"{best['score'] if best else float('nan'):.4f} ({r['n_configs']} configs, {r['n_tied_with_best']} "
                  f"tied, {r['runtime_s']:.1f}s)", file=sys.stderr)
    return report


def _appendix_grid(specs) -> dict:
    """The union of the methods' ``ychain`` grids (the appendix's values), for the record."""
    out: dict = {}
    for spec in specs:
        for k, v in method(spec).grid(PROTOCOL).items():
            out.setdefault(k, tuple(v))
    return out


# ---- figure -----------------------------------------------------------------------------------------
def plot(results: dict, path: Path):
    """The paper's figure: aliased error against episodes, mean and +-1 s.e. band over seeds per method."""
    plt = plotting.pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    x = np.asarray(results["episodes"])
    for key in sorted(results["methods"], key=lambda k: method(k).order):
        r, m = results["methods"][key], method(key)
        if r.get("mean") is None:
            continue
        se = None if r["stderr"] is None else np.asarray(r["stderr"], dtype=float)
        line = plotting.band(ax, x, np.asarray(r["mean"], dtype=float), se, label=plotting.mathify(m.label),
                             style=m.style)
        line.set_zorder(2 if m.style.linestyle == "-" else 3)   # a dashed line on top, where curves coincide
    cfg = results["config"]
    ax.set_xlabel("episode")
    ax.set_ylabel(r"error on the aliased states, $|\hat v(s) - v_\pi(s)|$")
    ax.set_xlim(0, x[-1])
    ax.set_ylim(bottom=0)
    ax.set_title(f"Aliased Y-chain: mean $\\pm$ s.e. over {cfg['seeds']} seeds")
    plotting.legend_outside(fig, ax)
    fig.text(0.01, -0.08, "targets: TD(0) one-step; TD($\\lambda$), GRU, RTD, O-RTD $\\lambda$-return ($\\lambda$ = 0.9),"
             " RTD/O-RTD bootstrapping on $V^\\beta$.\nEstimate: $V^\\beta$ (RTD, O-RTD) and the GRU's output along the"
             " path from the start; V of the shared observation (TD).", fontsize=7, color="0.3", va="top")
    save_figure_atomic(fig, path, dpi=120)
    plt.close(fig)


# ---- command line -----------------------------------------------------------------------------------
def given_settings(spec: str) -> dict | None:
    """The method's Y-chain settings (its ``ychain`` protocol), or None: it is tuned on its grid."""
    given = method(spec).protocol(PROTOCOL).given
    return None if given is None else dict(given)


def _dest(name: str, key: str) -> str:
    return f"{name}_{key}"


def hyper_parameters(args, mdp=None, phi=None, tune: bool = True):
    """``(settings, tuned)``: each method's settings: its Y-chain settings with the flags' values and
    the spec's; for a method without them, the best point of its own grid on the search seeds
    (``tune``; else its defaults), with the search reported in ``tuned``."""
    hps, tuned = {}, {}
    for spec in args.methods:
        m = method(spec)
        given = given_settings(spec)
        if given is not None:
            flags = {k: getattr(args, _dest(m.name, k)) for k in given if hasattr(args, _dest(m.name, k))}
            hps[spec] = {**given, **flags, **m.fixed}
            continue
        base = {**{k: v for k, v in m.learner.defaults.items() if k in m.learner.stream_hyper}, **m.fixed}
        hps[spec] = base
        if tune and mdp is not None and m.grid(PROTOCOL):
            batch = sample_episodes(mdp, seed_streams(args.search_seed, args.search_seeds), args.episodes)
            tuned[spec] = search_method(spec, base, mdp, phi, batch, args.search_seeds, args.search_seed)
            tuned[spec].update(seed=args.search_seed, seeds=args.search_seeds, score=SCORE)
            if tuned[spec]["best"] is not None:
                hps[spec] = {**base, **tuned[spec]["best"]["config"]}
    return hps, tuned


def add_setting_flags(p) -> None:
    """``--NAME-SETTING`` for each scalar Y-chain setting of every registered learner that has them."""
    for name, learner in LEARNERS.items():
        given = learner.protocols.get(PROTOCOL, None)
        if given is None or given.given is None:
            continue
        g = p.add_argument_group(f"{learner.label} ({learner.description})")
        for key, value in given.given.items():
            kind = learner.allowed.get(key)
            if kind is None or isinstance(value, (list, tuple)):
                continue
            flag = f"--{name.replace('_', '-')}-{key.replace('_', '-')}"
            g.add_argument(flag, dest=_dest(name, key), default=value, **setting_flag(kind),
                           help=f"{kind.help or key} (default {value})")


def build_parser() -> argparse.ArgumentParser:  # a OneLineParser
    p = OneLineParser(prog="python -m experiments.ychain", description=__doc__.split("\n\n")[0],
                      formatter_class=argparse.RawDescriptionHelpFormatter,
                      epilog="Defaults follow the paper's appendix "
                             "(RTD: lr 0.5, beta lr 1.0, lambda 0.9; GRU: 10 units, lr 0.5, lambda 0.9). "
                             "Step sizes are not bounded above: a seed whose values leave ten times the "
                             "largest true value (or become non-finite) is reported as diverged and left out "
                             "of the mean; a method that diverges on every seed has no curve, is named on "
                             "stderr and makes the exit status 1 (results.json is still written). "
                             + EXIT_STATUS + ".")
    p.add_argument("--seeds", type=positive_int, default=20, help="number of seeds (default 20)")
    p.add_argument("--episodes", type=positive_int, default=500, help="episodes per seed (default 500)")
    p.add_argument("--methods", default=",".join(ALL_METHODS),
                   help=f"comma-separated registered learners or specs name:key=value, each once (default "
                        f"{','.join(ALL_METHODS)}; rtd0 / ortd0 are accepted for rtd / ortd)")
    add_plugin_argument(p)
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the one integer seed (default 0)")
    p.add_argument("--search-seed", type=nonnegative_int, default=None,
                   help="integer seed of the tuning of methods without Y-chain settings (default --seed + 1000)")
    p.add_argument("--search-seeds", type=positive_int, default=10, help="seeds of that tuning (default 10)")
    p.add_argument("--out", type=Path, default=Path("runs/ychain"),
                   help="output folder, checked before the run (default runs/ychain)")
    p.add_argument("--search", action="store_true",
                   help="also run the appendix's grid (lr, lambda, beta lr, GRU cells) and report the best settings")
    p.add_argument("--no-plot", action="store_true", help="write results.json only")
    add_setting_flags(p)
    return p


def parse_args(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--plugin", action="append", default=[])
    plugins = pre.parse_known_args(argv)[0].plugin
    parser = build_parser()
    load_plugins(parser, plugins)        # before the flags: a plugin's learner may have Y-chain settings
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    methods_text, args.methods = args.methods, parse_methods(parser, args.methods, driver="episodes")
    if args.search_seed is None:
        args.search_seed = args.seed + 1000
    if args.search_seed == args.seed:
        parser.error("--search-seed must differ from --seed (the tuning runs on separate seeds)")
    # Let the learners validate their own options on a one-episode batch before the real run.
    mdp = y_chain()
    tiny = sample_episodes(mdp, seed_streams(0, 1), 1)
    hps, _ = hyper_parameters(args, tune=False)
    for key in args.methods:
        try:
            run_learner(key, hps[key], mdp, tiny, mdp.one_hot_features())
        except ValueError as exc:
            parser.error(f"{key}: {exc}")
    check_out_dir(parser, args.out)
    note_aliases(methods_text, context="")
    return args


def failed_methods(results: dict) -> list[str]:
    """One line per method without a curve: it failed (``error``) or diverged on every seed."""
    lines = []
    for key, r in results["methods"].items():
        if "error" in r:
            lines.append(f"{key}: {r['error']}")
        elif r["n_seeds_used"] == 0:
            eps = sorted(set(r["diverged"]["episodes"]))
            lines.append(f"{key} ({r['target']}) diverged on every seed ({len(r['diverged']['seeds'])}), in episode"
                         f"{'s' * (len(eps) > 1)} {', '.join(map(str, eps[:5]))}{', ...' if len(eps) > 5 else ''}: "
                         "no curve; try a smaller step size")
    return lines


@one_line_errors
def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    results = run(args)
    if args.search:
        results["search"] = appendix_search(args)
        for key, r in results["search"]["methods"].items():
            b = r["best"]
            tie = f" ({r['n_tied_with_best']} settings tie: no preference)" if r["n_tied_with_best"] > 1 else ""
            print(f"best {key}: {b['config'] if b else 'none (all diverged)'}"
                  + (f"  score {b['score']:.4f}, final {b['final']:.4f}{tie}" if b else ""))
    out = Path(args.out)
    written = [write_json_atomic(out / "results.json", results)]
    if not args.no_plot:
        plot(results, out / "ychain.png")
        written.append(out / "ychain.png")
    print(f"[ychain] total {time.perf_counter() - t0:.2f}s", file=sys.stderr)
    print("wrote " + " and ".join(str(p) for p in written))
    failed = failed_methods(results)
    for line in failed:
        print(f"python -m experiments.ychain: error: {line}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
