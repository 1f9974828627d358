"""The aliased Y-chain (paper, "Partially observable multi-chain domain"; geometry in ``rvf_tabular.envs.y_chain``).

Five methods of the learner registry (``rvf_tabular.learners``) learn on the same sampled episodes
(common random numbers), every seed in lock-step:

    name       label      learner                           target
    td0        TD(0)      td.td0, one-hot of the observation one-step TD
    td_lambda  TD(lambda) td.td_lambda, accumulating traces  lambda-return (backward view), lambda 0.9
    gru        GRU        gru.gru, 10 hidden units, BPTT    lambda-return of its predictions, lambda 0.9
    rtd        RTD        rtd.rtd, learned beta              lambda-return on V^beta, lambda 0.9
    ortd       O-RTD      rtd.ortd, beta = Y_CHAIN_ORTD_BETA lambda-return on V^beta, lambda 0.9

(the paper calls the recurrent ones "RTD(0)" although its runs use the lambda-return; the old names
``rtd0`` and ``ortd0`` are accepted by ``--methods``). Any other registered learner can be added to
``--methods`` and runs with its registry defaults.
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

from rvf_tabular.toolkit import plotting
from rvf_tabular.core import stats
from rvf_tabular.toolkit.cli import (OneLineParser, add_plugin_argument, check_out_dir, finite_float, load_plugins,
                                     nonnegative_float, nonnegative_int, parse_names, positive_int, unit_float)
from rvf_tabular.core.errors import beyond_bound, divergence_bound, value_bound
from rvf_tabular.processes.envs import Y_CHAIN_ALIASED, Y_CHAIN_ORTD_BETA, y_chain
from rvf_tabular.evaluate import initial_weights
from rvf_tabular.learners import LEARNERS, get_learner, run_episodes
from rvf_tabular.processes.sampling import as_paths, check_paths, path_from_start, sample_episodes, seed_streams

from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic

ALL_METHODS = ("td0", "td_lambda", "gru", "rtd", "ortd")
ALIASES = {"rtd0": "rtd", "ortd0": "ortd"}  # earlier names of the recurrent methods
STYLES = {"td0": (0, (5, 3))}  # TD(0) and TD(lambda) coincide at 0.9: dash one so both show
REPORT_EPISODES = (20, 50, 100, 200, 500)
# Appendix "Hyper-parameter TOY MDP": learning rate and lambda tuned in [0, 1]; GRU cells {1,5,...,25}.
SEARCH_GRID = dict(alpha=(0.05, 0.1, 0.25, 0.5, 0.75, 1.0), lam=(0.0, 0.5, 0.9, 1.0),
                   alpha_beta=(0.1, 0.25, 0.5, 1.0), hidden=(1, 5, 10, 15, 20, 25))


# ---- the problem ------------------------------------------------------------------------------------
def observation_names(mdp) -> list[str]:
    return ["/".join(mdp.state_name(s) for s in np.flatnonzero(mdp.obs == o)) for o in range(mdp.n_obs)]


def method_kwargs(key: str, hp: dict) -> dict:
    """The learner's keyword arguments for an experiment's hyper-parameters (O-RTD's beta as an array)."""
    return {k: (np.asarray(v, dtype=np.float64) if k == "beta" else v) for k, v in hp.items()}


def target_description(key: str, hp: dict) -> str:
    if key == "td0":
        return "one-step TD target r + gamma V(s')"
    if key == "td_lambda":
        return f"lambda-return (online backward view, accumulating traces), lambda={hp['lam']}"
    if key == "gru":
        return f"lambda-return of the GRU's own predictions, lambda={hp['lam']}"
    if key not in ("rtd", "ortd"):
        return get_learner(key).description
    on = "V^beta(s')" if hp["bootstrap"] == "vbeta" else "V(s')"
    what = "TD(0) target" if hp["lam"] == 0 else f"lambda-return, lambda={hp['lam']}"
    return f"{what} bootstrapping on {on}; gradient {hp['grad']}, {hp['view'] or 'default'} view"


# ---- running ----------------------------------------------------------------------------------------
def probe_paths(mdp):
    """The paths from the start to each aliased state (checked against the process)."""
    return check_paths(as_paths([path_from_start(mdp, s) for s in Y_CHAIN_ALIASED], mdp.n_states), mdp)


def aliased_errors(key, out, mdp, phi):
    """``(rows, E + 1, 2)`` signed errors on the aliased states, before training and after each episode:
    the learner's prediction at the end of the path to each (``predicts="paths"``) or V of its observation."""
    aliased = np.array(Y_CHAIN_ALIASED)
    v_true = mdp.true_values()[aliased]
    if get_learner(key).predicts == "values":
        est = (out.weights @ phi[: mdp.n_states].T)[:, :, aliased]
    else:
        est = out.extras["probe_predictions"][:, :, :, -1]
    return est - v_true


def run_learner(key, hp, mdp, batch, phi, init_rows=None, seed=0):
    """Run one method on ``batch`` through the registry (rows may tile seeds, hyper-parameters per row)."""
    kw = method_kwargs(key, hp)
    if key == "gru":
        kw.update(init_seed=seed, init_rows=init_rows)
    with divergence_bound(value_bound(1.0, mdp.gamma)):  # |reward| <= 1: ten times 1 / (1 - gamma)
        out = run_episodes(key, batch, phi, initial_weights(mdp, phi, 0.0), mdp=mdp, probe=probe_paths(mdp),
                           on_divergence="mark", **kw)
    if key != "gru":  # the GRU records no linear weights; its monitor checks its parameters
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
    res = dict(label=get_learner(key).label, target=target_description(key, hp), hyper=hp, n_seeds_used=n,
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
    hps = hyper_parameters(args)
    results = {}
    for key in args.methods:
        try:
            results[key] = run_method(key, hps[key], mdp, batch, phi, args.seed)
        except (ArithmeticError, RuntimeError) as exc:  # a failure of one method must not lose the others
            results[key] = dict(label=get_learner(key).label, hyper=hps[key], error=f"{type(exc).__name__}: {exc}")
        if progress:
            print(f"[ychain] {key}: {_summary(results[key])}", file=sys.stderr)
    aliased = list(Y_CHAIN_ALIASED)
    return dict(
        **run_header("experiments.ychain", getattr(args, "argv", None), args.seed),
        config=dict(seeds=args.seeds, episodes=args.episodes, seed=args.seed, methods=list(args.methods),
                    gamma=mdp.gamma, hyper={k: hps[k] for k in args.methods}),
        metric=("error on the aliased states: mean over T1 and B1 of |estimate - V_true|, after each episode "
                "(index 0: before the first); estimate = V^beta along the path from the start (rtd, ortd), "
                "the GRU's prediction at that step of the path (gru), V of the shared observation (td0, "
                "td_lambda). sq_mean: the same with squared errors. per_seed: every seed's curve of the error "
                "(rows in seed order; null after a divergence)."),
        aliased_states=[mdp.state_name(s) for s in aliased], true_values=mdp.true_values()[aliased],
        episodes=list(range(args.episodes + 1)), methods=results,
        runtime_s=round(time.perf_counter() - t0, 3))


# ---- search -----------------------------------------------------------------------------------------
def search_configs(key):
    g = SEARCH_GRID
    if key == "td0":
        return [dict(alpha=a) for a in g["alpha"]]
    if key in ("td_lambda", "ortd"):
        return [dict(alpha=a, lam=l) for a in g["alpha"] for l in g["lam"]]
    if key == "rtd":
        return [dict(alpha=a, lam=l, alpha_beta=b) for a in g["alpha"] for l in g["lam"] for b in g["alpha_beta"]]
    if key == "gru":
        return [dict(hidden=h, alpha=a, lam=l) for h in g["hidden"] for a in g["alpha"] for l in g["lam"]]
    if "alpha" in get_learner(key).defaults:
        return [dict(alpha=a) for a in g["alpha"]]
    raise ValueError(f"--search has no grid for {key!r} (it takes no alpha)")


def search(args, progress=True) -> dict:
    """The appendix's grid for every requested method, each grid as one batch (rows = configs x seeds).

    Score: the mean over episodes 1..E of the seed-mean aliased error (lower is better); a config with
    a diverged seed is reported and not ranked.
    """
    mdp = y_chain()
    phi = mdp.one_hot_features()
    S = args.seeds
    batch = sample_episodes(mdp, seed_streams(args.seed, S), args.episodes)
    hps = hyper_parameters(args)
    report = dict(grid=SEARCH_GRID, score="mean over episodes 1..E of the seed-mean aliased error", methods={})
    for key in args.methods:
        t0 = time.perf_counter()
        configs = search_configs(key)
        groups = {}
        for c in configs:  # the GRU's hidden size changes the parameter shapes: one batch per size
            groups.setdefault(c.get("hidden"), []).append(c)
        rows = []
        for _, group in groups.items():
            tiled = batch.select(np.tile(np.arange(S), len(group)))
            hp = dict(hps[key])
            for name in group[0]:
                vals = np.array([c[name] for c in group], dtype=np.float64)
                hp[name] = int(vals[0]) if name == "hidden" else np.repeat(vals, S)
            out = run_learner(key, hp, mdp, tiled, phi, init_rows=np.tile(np.arange(S), len(group)), seed=args.seed)
            err = np.abs(aliased_errors(key, out, mdp, phi)).mean(-1).reshape(len(group), S, -1)
            ok = (out.diverged_at < 0).reshape(len(group), S)
            for c, e, k in zip(group, err, ok):
                curve = e.mean(0)
                rows.append(dict(config=c, score=float(curve[1:].mean()) if k.all() else None,
                                 final=float(curve[-1]) if k.all() else None, diverged_seeds=int((~k).sum())))
        ranked = sorted([r for r in rows if r["score"] is not None], key=lambda r: r["score"])
        best = ranked[0] if ranked else None
        # The TD methods' error on the aliased states is exactly 0.9 for every setting: say so.
        ties = sum(abs(r["score"] - best["score"]) <= 1e-12 for r in ranked) if best else 0
        report["methods"][key] = dict(best=best, n_tied_with_best=ties, top5=ranked[:5], n_configs=len(rows),
                                      n_diverged=sum(r["diverged_seeds"] > 0 for r in rows), all=rows,
                                      runtime_s=round(time.perf_counter() - t0, 2))
        if progress:
            print(f"[ychain search] {key}: best {best['config'] if best else None} score "
                  f"{best['score'] if best else float('nan'):.4f} ({len(rows)} configs, {ties} tied, "
                  f"{time.perf_counter() - t0:.1f}s)", file=sys.stderr)
    return report


# ---- figure -----------------------------------------------------------------------------------------
def plot(results: dict, path: Path):
    """The paper's figure: aliased error against episodes, mean and +-1 s.e. band over seeds per method."""
    plt = plotting.pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    x = np.asarray(results["episodes"])
    for key, r in results["methods"].items():
        if r.get("mean") is None:
            continue
        se = None if r["stderr"] is None else np.asarray(r["stderr"], dtype=float)
        line = plotting.band(ax, x, np.asarray(r["mean"], dtype=float), se, method=key)
        line.set_linestyle(STYLES.get(key, "-"))
        line.set_zorder(3 if key == "td0" else 2)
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
def hyper_parameters(args) -> dict:
    """Each method's hyper-parameters: the flags below for the five built-in methods, the registry's
    defaults for any other registered learner."""
    flags = dict(
        td0=dict(alpha=args.td0_alpha),
        td_lambda=dict(alpha=args.td_lambda_alpha, lam=args.td_lambda_lam),
        gru=dict(alpha=args.gru_alpha, lam=args.gru_lam, hidden=args.gru_hidden, loss=args.gru_loss),
        rtd=dict(alpha=args.rtd_alpha, alpha_beta=args.rtd_alpha_beta, lam=args.rtd_lam, grad=args.rtd_grad,
                  view=args.rtd_view, bootstrap=args.rtd_bootstrap, threshold=args.rtd_threshold,
                  beta_reg=args.rtd_beta_reg, reward_adjust=args.rtd_reward_adjust, omega0=args.rtd_omega0),
        ortd=dict(alpha=args.ortd_alpha, lam=args.ortd_lam, grad=args.ortd_grad, view=args.ortd_view,
                   bootstrap=args.ortd_bootstrap, threshold=args.ortd_threshold,
                   reward_adjust=args.ortd_reward_adjust, beta=Y_CHAIN_ORTD_BETA.tolist()),
    )
    return {k: flags.get(k, dict(get_learner(k).defaults)) for k in args.methods}


def build_parser() -> argparse.ArgumentParser:  # a OneLineParser
    p = OneLineParser(prog="python -m experiments.ychain", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Defaults follow the paper's appendix "
                                       "(RTD: lr 0.5, beta lr 1.0, lambda 0.9; GRU: 10 units, lr 0.5, lambda 0.9).")
    p.add_argument("--seeds", type=positive_int, default=20, help="number of seeds (default 20)")
    p.add_argument("--episodes", type=positive_int, default=500, help="episodes per seed (default 500)")
    p.add_argument("--methods", default=",".join(ALL_METHODS),
                   help=f"comma-separated registered learners, each once (default {','.join(ALL_METHODS)}; "
                        "rtd0 / ortd0 are accepted for rtd / ortd)")
    add_plugin_argument(p)
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the one integer seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("runs/ychain"),
                   help="output folder, checked before the run (default runs/ychain)")
    p.add_argument("--search", action="store_true",
                   help="also run the appendix's grid (lr, lambda, beta lr, GRU cells) and report the best settings")
    p.add_argument("--no-plot", action="store_true", help="write results.json only")
    g = p.add_argument_group("TD(0) / TD(lambda)")
    g.add_argument("--td0-alpha", type=nonnegative_float, default=0.5, help="TD(0) step size (default 0.5)")
    g.add_argument("--td-lambda-alpha", type=nonnegative_float, default=0.5, help="TD(lambda) step size (default 0.5)")
    g.add_argument("--td-lambda-lam", type=unit_float, default=0.9, help="TD(lambda) lambda (default 0.9)")
    g = p.add_argument_group("GRU")
    g.add_argument("--gru-alpha", type=nonnegative_float, default=0.5, help="learning rate (default 0.5)")
    g.add_argument("--gru-lam", type=unit_float, default=0.9, help="lambda of the targets (default 0.9)")
    g.add_argument("--gru-hidden", type=positive_int, default=10, help="hidden units (default 10)")
    g.add_argument("--gru-loss", choices=("mean", "sum"), default="mean",
                   help="reduction of the squared error over an episode (default mean)")
    g = p.add_argument_group("RTD with learned beta (paper: RTD(0))")
    g.add_argument("--rtd-alpha", type=nonnegative_float, default=0.5, help="value step size (default 0.5)")
    g.add_argument("--rtd-alpha-beta", type=nonnegative_float, default=1.0, help="beta step size (default 1.0)")
    g.add_argument("--rtd-lam", type=unit_float, default=0.9, help="lambda of the target, 0 = TD(0) (default 0.9)")
    g.add_argument("--rtd-grad", choices=("trace", "exact"), default="trace", help="gradient of V^beta (default trace)")
    g.add_argument("--rtd-view", choices=("online", "offline"), default="offline",
                   help="online backward view or offline forward view (default offline: the lambda-return as target)")
    g.add_argument("--rtd-bootstrap", choices=("vbeta", "v"), default="vbeta", help="bootstrap on V^beta or V (default vbeta)")
    g.add_argument("--rtd-threshold", type=unit_float, default=0.0, help="skip updates with eligibility below C (default 0)")
    g.add_argument("--rtd-beta-reg", type=nonnegative_float, default=0.0, help="beta regulariser coefficient (default 0)")
    g.add_argument("--rtd-reward-adjust", action="store_true", help="reward-adjusted recursion (default off)")
    g.add_argument("--rtd-omega0", type=finite_float, default=0.0, help="initial omega (default 0: beta = 0.5)")
    g = p.add_argument_group("O-RTD with beta fixed to Y_CHAIN_ORTD_BETA")
    g.add_argument("--ortd-alpha", type=nonnegative_float, default=0.5, help="value step size (default 0.5)")
    g.add_argument("--ortd-lam", type=unit_float, default=0.9, help="lambda of the target (default 0.9)")
    g.add_argument("--ortd-grad", choices=("trace", "exact"), default="trace", help="default trace")
    g.add_argument("--ortd-view", choices=("online", "offline"), default="offline", help="default offline")
    g.add_argument("--ortd-bootstrap", choices=("vbeta", "v"), default="vbeta", help="default vbeta")
    g.add_argument("--ortd-threshold", type=unit_float, default=0.0, help="default 0")
    g.add_argument("--ortd-reward-adjust", action="store_true", help="default off")
    return p


def parse_args(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    load_plugins(parser, args.plugin)
    args.methods = parse_names(parser, "--methods", args.methods, LEARNERS, ALIASES, "registered learners")
    # Let the learners validate their own options on a one-episode batch before the real run.
    mdp = y_chain()
    tiny = sample_episodes(mdp, seed_streams(0, 1), 1)
    hps = hyper_parameters(args)
    for key in args.methods:
        try:
            run_learner(key, hps[key], mdp, tiny, mdp.one_hot_features())
        except ValueError as exc:
            parser.error(f"{key}: {exc}")
    check_out_dir(parser, args.out)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    results = run(args)
    if args.search:
        results["search"] = search(args)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
