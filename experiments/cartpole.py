"""Linear policy evaluation on CartPole: TD(0), online TD(lambda), true online TD(lambda) and RTD(0).

The paper's appendix "Policy Evaluation", by default: a fixed CartPole policy; features from a
pretrained network (a small tanh MLP fitted to Monte Carlo returns on separate states, then frozen)
with a linear value on top; each method's step size (and lambda, or beta's step size) searched on
the paper's grids on separate samples; then 40 independent samples of 5000 transitions, RMSVE
against Monte Carlo values of 2000 on-policy states. Every sample and grid point runs in lock-step
on the batch axis; every method sees the same samples. RTD's error is reported for its plain V
(what the paper plots as "RVF") and for V^beta along the trajectories that lead to the
ground-truth states. A sample whose value on a ground-truth state leaves +-10 / (1 - gamma) is
reported as diverged and left out of every average.

    python -m experiments.cartpole --out runs/cartpole                     # the paper's setup
    python -m experiments.cartpole --features fourier --out runs/fourier   # Fourier basis instead
    python -m experiments.cartpole --no-search --alpha-td 0.005 ...        # fixed step sizes

Step sizes: the paper's rates were tuned on the network features, whose squared norm is about 32.
With --step-rule norm (the default for the Fourier and tile features) every rate is used as
alpha * min(1, 32 / E||x||^2) (the mean over on-policy states): on a basis with a larger squared
norm each rate moves the value no more per step than on the network features, and a basis with a
smaller norm keeps the paper's rates; --step-rule raw (the default for the network features) uses
the rates as given.

Writes ``results.json`` and ``cartpole.png`` into ``--out`` (atomically) and names them on stdout;
progress goes to stderr. The policy, gamma and the time-limit and autoreset choices are documented
in ``rvf_tabular.linear.cartpole``; the features in ``rvf_tabular.linear.features``.
"""
from __future__ import annotations

import argparse
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from rvf_tabular.core.errors import DIVERGENCE_FACTOR, DivergenceError, value_bound
from rvf_tabular.learners import method
from rvf_tabular.linear.cartpole import LinearPolicy, sample_streams
from rvf_tabular.linear.features import FEATURE_KINDS, FourierBasis, Observation, TileCoding
from rvf_tabular.linear.metrics import mean_and_stderr
from rvf_tabular.linear.policy_eval import (PROTOCOL, GroundTruth, best_config, paired_comparison, score_configs,
                                            verdict)
from rvf_tabular.linear.protocol import fit_network_features, ground_truth, mlp_training_data, step_scale
from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.cartpole import DEFAULT_METHODS, add_common_arguments, validate_common
from rvf_tabular.toolkit.cli import (EXIT_STATUS, OneLineParser, nonnegative_float, note_aliases, one_line_errors,
                                     positive_int, unit_float)
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic
from rvf_tabular.toolkit.progress import Progress
from rvf_tabular.toolkit.search import grid_points

EQUIVALENCE_MARGIN = 0.05
EVAL_EVERY, VBETA_EVERY = 100, 500   # default evaluation intervals (transitions)
# --no-search's step sizes and lambda (the paper's rates for the network features), and the settings
# of the paper's four methods each flag gives
FIXED_HYPER = {"alpha_td": 0.005, "alpha_lambda": 0.0005, "lam": 0.9, "alpha_rvf": 0.005, "alpha_beta": 0.005}
FLAG_SETTINGS = {"alpha_td": (("td0", "alpha"),),
                 "alpha_lambda": (("td_lambda", "alpha"), ("true_online_td_lambda", "alpha")),
                 "lam": (("td_lambda", "lam"), ("true_online_td_lambda", "lam")),
                 "alpha_rvf": (("rtd", "alpha"),), "alpha_beta": (("rtd", "alpha_beta"),)}
ALONG = "V^beta along trajectories"   # a path learner's second row: its prediction along the paths


def label(m: str) -> str:
    """The label of a row: its method's (a row ``NAME_vbeta`` is a path learner's prediction along the
    trajectories)."""
    return f"{method(m[:-6]).label}, {ALONG}" if m.endswith("_vbeta") else method(m).label


def color(m: str) -> str:
    """The colour of a row: its method's."""
    return method(m[:-6] if m.endswith("_vbeta") else m).style.color


def short(m: str) -> str:
    """A row's label wrapped for a tick label."""
    return "\n".join(textwrap.wrap(label(m).replace(f", {ALONG}", ", V^beta"), 16))


def log(msg: str) -> None:
    print(f"[cartpole] {msg}", file=sys.stderr, flush=True)


def parse_args(argv=None):
    p = OneLineParser(prog="python -m experiments.cartpole", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXIT_STATUS + ".")
    add_common_arguments(p, "runs/cartpole")
    p.add_argument("--features", choices=FEATURE_KINDS, default="mlp",
                   help="feature kind: mlp (pretrained network, default), fourier or tiles")
    p.add_argument("--order", type=int, default=3, help="Fourier order: (order+1)^4 features (3)")
    p.add_argument("--tilings", type=int, default=8, help="tile coding: number of tilings (8)")
    p.add_argument("--tiles", type=int, default=4, help="tile coding: tiles per dimension (4)")
    p.add_argument("--step-rule", choices=("auto", "raw", "norm"), default="auto",
                   help="raw: rates as given; norm: rates / E||x||^2; auto (default): raw for mlp, norm otherwise")
    p.add_argument("--eval-every", type=positive_int, default=None,
                   help="transitions between RMSVE evaluations, at most --transitions (100)")
    p.add_argument("--vbeta-every", type=positive_int, default=None,
                   help="transitions between V^beta evaluations, at most --transitions (500)")
    p.add_argument("--search", action=argparse.BooleanOptionalAction, default=True,
                   help="pick each method's step sizes (and lambda) on the paper's grids, on separate samples "
                        "(default); --no-search uses the --alpha-* / --lam values, which only apply with it")
    p.add_argument("--alpha-td", type=nonnegative_float, default=None,
                   help=f"--no-search: TD(0) step size ({FIXED_HYPER['alpha_td']:g})")
    p.add_argument("--alpha-lambda", type=nonnegative_float, default=None,
                   help=f"--no-search: online and true online TD(lambda) step size ({FIXED_HYPER['alpha_lambda']:g})")
    p.add_argument("--lam", type=unit_float, default=None,
                   help=f"--no-search: TD(lambda) lambda ({FIXED_HYPER['lam']:g})")
    p.add_argument("--alpha-rvf", type=nonnegative_float, default=None,
                   help=f"--no-search: RTD value step size ({FIXED_HYPER['alpha_rvf']:g})")
    p.add_argument("--alpha-beta", type=nonnegative_float, default=None,
                   help=f"--no-search: RTD beta step size ({FIXED_HYPER['alpha_beta']:g})")
    args = p.parse_args(argv)
    try:
        validate_common(args)
        check_schedule_and_hyper(args)
        if args.vbeta_every % args.eval_every:
            raise ValueError(f"--vbeta-every must be a multiple of --eval-every ({args.eval_every}), "
                             f"got {args.vbeta_every}")
        features_probe(args)
    except ValueError as exc:
        p.error(str(exc))
    note_aliases(args.methods_text, context="")
    return args


def check_schedule_and_hyper(a):
    """Raise ValueError naming the flag for an evaluation interval beyond --transitions, or a fixed
    step size (or lambda) given with --search, which picks them itself; then fill in the defaults."""
    for flag, name, default in (("--eval-every", "eval_every", EVAL_EVERY),
                                ("--vbeta-every", "vbeta_every", VBETA_EVERY)):
        value = getattr(a, name)
        if value is not None and value > a.transitions:
            raise ValueError(f"{flag} must be at most --transitions ({a.transitions}), got {value}")
        setattr(a, name, default if value is None else value)
    given = [name for name in FIXED_HYPER if getattr(a, name) is not None]
    if a.search and given:
        flag = "--" + given[0].replace("_", "-")
        raise ValueError(f"{flag} does not apply with --search (the default), which picks the step sizes and "
                         f"lambda on the paper's grids; add --no-search to use {flag}")
    for name, default in FIXED_HYPER.items():
        if getattr(a, name) is None:
            setattr(a, name, default)


def features_probe(a):
    """Raise ValueError now, naming the flag, for a basis that cannot be built (before any expensive work;
    checked whatever --features says, so a bad value is never silently ignored)."""
    for flag, build in (("--order", lambda: FourierBasis(a.order)),
                        ("--tilings/--tiles", lambda: TileCoding(a.tilings, a.tiles))):
        try:
            build()
        except ValueError as exc:
            raise ValueError(f"{flag}: {exc}") from None


# ---- pieces ---------------------------------------------------------------------------------------
def build_features(a, policy, gamma, ss):
    if a.features == "fourier":
        return FourierBasis(a.order)
    if a.features == "tiles":
        return TileCoding(a.tilings, a.tiles)
    ss_data, ss_fit = ss.spawn(2)
    states, targets = mlp_training_data(policy, gamma, a.mlp_states, a.mlp_rollouts, ss_data)
    return fit_network_features(states, targets, Observation(), a.hidden, ss_fit, a.mlp_steps, logger=log)


def method_hyper(a):
    """--no-search settings: the flags for the paper's four methods (``FLAG_SETTINGS``), a user
    learner's defaults of its rates."""
    out = {}
    for m in a.methods:
        skip = set(method(m).fixed) | set(method(m).protocol(PROTOCOL).fixed)
        out[m] = {k: method(m).learner.defaults[k] for k in method(m).learner.stream_hyper if k not in skip}
    for flag, targets in FLAG_SETTINGS.items():
        for m, key in targets:
            if m in out:
                out[m][key] = getattr(a, flag)
    return out


def search_grids(a, stream, features, truth, gamma, bound, scale, bootstrap, logger=log):
    """Every grid point of every method on ``stream`` (one batch per method; the grid of its
    ``cartpole`` protocol, or its own); the best is the lowest mean RMSVE of V after the last
    transition among grid points with no diverged sample."""
    T = stream.shape[1]
    table, best, grids = {}, {}, {}
    for m in a.methods:
        grids[m] = method(m).grid(PROTOCOL)
        configs = grid_points(grids[m])
        ev = score_configs(m, stream, features, configs, truth, gamma=gamma, checkpoints=[T], bound=bound,
                           bootstrap=bootstrap, step_scale=scale)
        i, means = best_config(ev)
        table[m] = [{**c, "final_rmsve_mean": None if v is None else round(v, 4),
                     "diverged_samples": int((~ok).sum())} for c, v, ok in zip(configs, means, ev.ok)]
        if i is None:
            raise DivergenceError(label(m), int(np.flatnonzero(~ev.ok.all(axis=0))[0]), -1,
                                  "every grid point diverged on some search sample; try --step-rule norm")
        best[m] = configs[i]
        logger(f"search {label(m)}: {len(configs)} grid points x {stream.shape[0]} samples in "
               f"{ev.seconds:.1f} s; best {configs[i]} (final RMSVE {means[i]:.3f}); "
               f"{sum(v is None for v in means)} grid points with a diverged sample")
    return table, best, grids


def run_methods(a, stream, features, hyper, truth, gamma, bound, scale, logger=log):
    T = a.transitions
    ck = np.unique(np.r_[np.arange(0, T + 1, a.eval_every), T])
    vb_ck = ck[(ck % a.vbeta_every == 0) | (ck == T)]
    out = {}
    for m in a.methods:
        ev = score_configs(m, stream, features, [hyper[m]], truth, gamma=gamma, checkpoints=ck, bound=bound,
                           vbeta_checkpoints=vb_ck, bootstrap=a.rtd_bootstrap, step_scale=scale)
        ok = ev.ok[0]
        entry = {"label": label(m), "hyper": hyper[m],
                 "effective_step_sizes": {k: hyper[m][k] * scale for k in ("alpha", "alpha_beta") if k in hyper[m]},
                 "diverged_samples": np.flatnonzero(~ok).tolist(),
                 "diverged_at_transition": ev.diverged_at[0, ~ok].tolist()}
        entry.update(_curve(ev.rmsve[0], ok, "rmsve"))
        if "bootstrap" in method(m).learner.defaults:      # a spec's own bootstrap wins, as in the run
            entry["bootstrap"] = method(m).fixed.get("bootstrap", a.rtd_bootstrap)
        if ev.rmsve_vbeta is not None:
            entry["vbeta"] = {"transitions": vb_ck.tolist(), **_curve(ev.rmsve_vbeta[0], ok, "rmsve"),
                              "window": a.window,
                              "truncated_weight_mean": float(ev.truncated_weight[0, ok].mean()) if ok.any() else None}
        if ev.beta_final is not None:
            beta = ev.beta_final[0, ok]
            entry["beta_on_ground_truth_states"] = {
                "mean": float(beta.mean()) if beta.size else None,
                "quantiles_5_50_95": np.quantile(beta, [0.05, 0.5, 0.95]).tolist() if beta.size else None}
        out[m] = entry
        fin, se = entry["rmsve_mean"][-1], entry["rmsve_stderr"][-1]
        logger(f"{label(m)}: {ev.seconds:.1f} s, RMSVE after {T} transitions {_fmt(fin, se)}, "
               f"diverged {int((~ok).sum())}/{len(ok)}")
    return ck, out


def _fmt(mean, se, digits=4):
    if mean is None or not np.isfinite(mean):
        return "n/a (fewer than 2 samples left)"
    return f"{mean:.{digits}f} +- {se:.{digits}f}"


def _curve(err, ok, key):
    if ok.sum() >= 2:
        m, s = mean_and_stderr(err[ok])
    else:
        m = s = np.full(err.shape[1], np.nan)
    return {f"{key}_mean": m.tolist(), f"{key}_stderr": s.tolist(), "final_per_sample": err[:, -1].tolist()}


def _r(x, digits=4):
    return None if x is None or not np.isfinite(x) else round(float(x), digits)


def summary(out, T):
    """Final RMSVE per method, rounded: mean +- s.e. over the samples that did not diverge, median,
    diverged count."""
    res = {}
    for m, e in out.items():
        rows = {"V": (e["rmsve_mean"][-1], e["rmsve_stderr"][-1], e["final_per_sample"])}
        if "vbeta" in e:
            rows["V^beta"] = (e["vbeta"]["rmsve_mean"][-1], e["vbeta"]["rmsve_stderr"][-1],
                              e["vbeta"]["final_per_sample"])
        for k, (mean, se, per) in rows.items():
            ok = np.ones(len(per), dtype=bool)
            ok[e["diverged_samples"]] = False
            res[m if k == "V" else f"{m}_vbeta"] = {
                "label": e["label"] if k == "V" else label(f"{m}_vbeta"), "transitions": T,
                "rmsve_mean": _r(mean), "rmsve_stderr": _r(se),
                "rmsve_median": _r(np.median(np.asarray(per)[ok])) if ok.any() else None,
                "diverged_samples": int((~ok).sum())}
    return res


def compare(out):
    """Paired differences after the last transition (same samples for every method), with verdicts."""
    fin = {m: np.asarray(out[m]["final_per_sample"], dtype=float) for m in out}
    ok = np.ones_like(next(iter(fin.values())), dtype=bool)
    for m in out:
        ok[out[m]["diverged_samples"]] = False
    res = {"samples_used": int(ok.sum())}
    if not set(DEFAULT_METHODS) <= set(out):
        res["note"] = f"the paired comparisons need all of {','.join(DEFAULT_METHODS)}"
        return res
    pairs = [("rtd", "td_lambda"), ("td_lambda", "td0"), ("rtd", "td0"), ("true_online_td_lambda", "td0"),
             ("rtd", "true_online_td_lambda")]
    verdicts = []
    for x, y in pairs:
        d = paired_comparison(fin[x], fin[y], ok)
        res[f"{x}_minus_{y}"] = {"mean": _r(d["mean"], 6), "stderr": _r(d["stderr"], 6)}
        verdicts.append(verdict(label(x), label(y), d))
    res["verdicts"] = verdicts

    def better(x, y):
        r = res[f"{x}_minus_{y}"]
        return r["mean"] is not None and bool(r["mean"] + 2 * r["stderr"] < 0)

    eq = res["rtd_minus_td_lambda"]
    margin = EQUIVALENCE_MARGIN * float(np.mean(fin["td_lambda"][ok])) if ok.any() else None
    res["criteria"] = ("X better than Y: the paired mean difference of final RMSVE is below 0 by more than 2 "
                       "standard errors; RVF about equal to TD(lambda): mean difference +- 2 standard errors "
                       f"inside +-{EQUIVALENCE_MARGIN:.0%} of TD(lambda)'s final RMSVE")
    res["equivalence_margin"] = _r(margin, 6)
    res["rvf_about_equal_td_lambda"] = bool(eq["mean"] is not None and margin is not None
                                            and abs(eq["mean"]) + 2 * eq["stderr"] <= margin)
    res["td_lambda_better_than_td0"] = better("td_lambda", "td0")
    res["rvf_better_than_td0"] = better("rtd", "td0")
    res["paper_ordering_holds"] = bool(res["rvf_about_equal_td_lambda"] and res["td_lambda_better_than_td0"]
                                       and res["rvf_better_than_td0"])
    return res


def plot(results, path):
    """Left: RMSVE vs transitions (mean +- s.e. over the samples that did not diverge; the y axis is cut
    at the initial error, with a note when a mean leaves it). Right: every sample's final RMSVE (log
    scale), diverged samples marked at the top. Methods with fewer than 2 samples left are named, not drawn."""
    plt = plotting.pyplot()

    x = np.asarray(results["transitions"])
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 4.8), gridspec_kw={"width_ratios": [3, 2]})
    v0 = [e["rmsve_mean"][0] for e in results["methods"].values() if e["rmsve_mean"][0] is not None]
    top = 1.1 * max(v0) if v0 and np.isfinite(max(v0)) else 1.0
    notes = []
    for m, e in results["methods"].items():
        mean = np.asarray([np.nan if v is None else v for v in e["rmsve_mean"]], dtype=float)
        se = np.asarray([np.nan if v is None else v for v in e["rmsve_stderr"]], dtype=float)
        nd = len(e["diverged_samples"])
        if not np.isfinite(mean).any():
            notes.append(f"{e['label']}: not drawn, {nd} of {len(e['final_per_sample'])} samples diverged")
            continue
        lab = e["label"] + (f" ({nd} diverged samples left out)" if nd else "")
        ax.plot(x, mean, color=color(m), label=lab)
        ax.fill_between(x, mean - se, mean + se, color=color(m), alpha=0.2)
        if np.any(mean > top):
            notes.append(f"{e['label']}: mean leaves the axis after {x[np.argmax(mean > top)]} transitions")
        if "vbeta" in e:
            vb = e["vbeta"]
            vm = np.asarray([np.nan if v is None else v for v in vb["rmsve_mean"]], dtype=float)
            vs = np.asarray([np.nan if v is None else v for v in vb["rmsve_stderr"]], dtype=float)
            ax.errorbar(vb["transitions"], vm, yerr=vs, color=color(m), ls="--", marker="o", ms=3,
                        label=label(f"{m}_vbeta"))
    ax.set_ylim(0, top)
    ax.set_xlabel("transitions")
    ax.set_ylabel(f"RMSVE on {results['ground_truth']['n_states']} on-policy states")
    plotting.legend_below(ax)
    if notes:
        ax.text(0.02, 0.03, "\n".join(notes), transform=ax.transAxes, fontsize=7, color="darkred")
    c = results["config"]
    f = c["features"]
    ax.set_title(plotting.mathify(f"CartPole, {f['kind']} features (F={f['n_features']}), gamma={c['gamma']}, "
                                  f"{c['samples']} samples, mean +- s.e."), fontsize=9)
    cols, names, finals, divs = [], [], [], []
    for m, e in results["methods"].items():
        cols.append(color(m))
        names.append(short(m))
        finals.append(np.asarray([np.nan if v is None else v for v in e["final_per_sample"]], dtype=float))
        divs.append(np.asarray(e["diverged_samples"], dtype=int))
        if "vbeta" in e:
            cols.append(color(m))
            names.append(short(f"{m}_vbeta"))
            finals.append(np.asarray([np.nan if v is None else v for v in e["vbeta"]["final_per_sample"]],
                                     dtype=float))
            divs.append(divs[-1])
    shown = [fv[(fv > 0) & np.isfinite(fv) & _ok_mask(fv.size, d)] for fv, d in zip(finals, divs)]
    shown_all = np.concatenate(shown) if shown else np.zeros(0)
    ymax = float(shown_all.max()) if shown_all.size else 1.0
    ymin = float(shown_all.min()) if shown_all.size else 0.1
    rng = np.random.default_rng(0)
    for i, (fv, d, col) in enumerate(zip(finals, divs, cols)):
        ok = _ok_mask(fv.size, d) & np.isfinite(fv) & (fv > 0)
        jitter = rng.uniform(-0.15, 0.15, fv.size)
        ax2.scatter(i + jitter[ok], fv[ok], s=10, color=col, alpha=0.7)
        if ok.any():
            ax2.plot([i - 0.3, i + 0.3], [np.median(fv[ok])] * 2, color="black", lw=1.5)
        if (~ok).any():
            ax2.scatter(i + jitter[~ok], np.full((~ok).sum(), 2 * ymax), marker="x", color=col)
    ax2.set_yscale("log")
    ax2.set_ylim(0.5 * ymin, 4 * ymax)
    ax2.set_xticks(range(len(names)))
    ax2.set_xticklabels(names, fontsize=7)
    ax2.set_title(f"each sample's RMSVE after {c['transitions']} transitions (bar: median; x: diverged)",
                  fontsize=9)
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


def _ok_mask(n, diverged):
    ok = np.ones(n, dtype=bool)
    ok[np.asarray(diverged, dtype=int)] = False
    return ok


def _seed_note(n):
    return f"SeedSequence(seed).spawn({n}): ground-truth states, MC rollouts, features, samples, search"


# ---- main -----------------------------------------------------------------------------------------
def run(a, argv=None):
    t_start = time.perf_counter()
    policy = LinearPolicy()
    gamma = a.gamma
    bound = value_bound(1.0, gamma)
    ss = np.random.SeedSequence(a.seed)
    ss_states, ss_mc, ss_feat, ss_samples, ss_search = ss.spawn(5)
    ops, mc, t_gt = ground_truth(policy, gamma, a.gt_states, a.rollouts, a.window, a.mc_tail, ss_states, ss_mc, log,
                                 Progress("ground truth rollouts", log=log))
    truth = GroundTruth(mc.values, ops.states, ops.history, ops.history_valid, ops.ages)
    features = build_features(a, policy, gamma, ss_feat)
    t = time.perf_counter()
    stream = sample_streams(policy, [np.random.default_rng(s) for s in ss_samples.spawn(a.samples)], a.transitions)
    n_search = a.search_samples or a.samples
    s_stream = sample_streams(policy, [np.random.default_rng(s) for s in ss_search.spawn(n_search)], a.transitions)
    n_episodes = stream.starts.sum(axis=1)
    log(f"sampled {a.samples} + {n_search} (search) x {a.transitions} transitions in {time.perf_counter() - t:.1f} s "
        f"({n_episodes.mean():.1f} episodes per sample)")
    rule = a.step_rule if a.step_rule != "auto" else ("raw" if a.features == "mlp" else "norm")
    scale, scale_note, msn = step_scale(rule, features, s_stream.states)
    log(f"step sizes: {rule} ({scale_note})")
    hyper = method_hyper(a)
    search_table = None
    if a.search:
        search_table, hyper, grids = search_grids(a, s_stream, features, truth, gamma, bound, scale, a.rtd_bootstrap)
    ck, out = run_methods(a, stream, features, hyper, truth, gamma, bound, scale)
    se = mc.stderr
    v = mc.values
    results = {
        "experiment": "cartpole linear policy evaluation (paper appendix 'Policy Evaluation')",
        **run_header("experiments.cartpole", argv, a.seed),
        "config": {"seed": a.seed, "samples": a.samples, "transitions": a.transitions, "gamma": gamma,
                   "policy": policy.config(), "features": features.config(), "time_limit": None,
                   "time_limit_note": "time-unlimited process: no truncation in sampling, ground truth or learners",
                   "initial_weights": 0.0, "initial_omega": 0.0, "search": a.search,
                   "search_samples": n_search if a.search else None,
                   "step_rule": rule, "step_scale": scale, "step_rule_note": scale_note,
                   "mean_squared_feature_norm": msn,
                   "divergence": {"bound": bound, "rule": f"a sample is diverged once |V| on a ground-truth state "
                                  f"exceeds {DIVERGENCE_FACTOR:g} / (1 - gamma) (rewards are 1), or its weights are "
                                  "non-finite or above 1e6; it is left out of every mean"},
                   "seeds": _seed_note(5)},
        "ground_truth": {"n_states": a.gt_states, "rollouts": a.rollouts, "horizon": mc.horizon,
                         "tail_bound": mc.tail_bound, "value_mean": float(v.mean()), "value_std": float(v.std()),
                         "value_quantiles_0_10_50_90_100": np.quantile(v, [0, .1, .5, .9, 1]).tolist(),
                         "stderr_rms": float(np.sqrt(np.mean(se ** 2))), "stderr_max": float(se.max()),
                         "note": ("measured RMSVE^2 = true RMSVE^2 + mean stderr^2 in expectation; the same "
                                  "ground truth serves every method, so paired differences of MSE are unbiased"),
                         "ages_quantiles_0_50_100": np.quantile(ops.ages, [0, .5, 1]).tolist(),
                         "seconds": round(t_gt, 1)},
        "transitions": ck.tolist(),
        "methods": out,
        "episodes_per_sample_mean": float(n_episodes.mean()),
    }
    results["summary"] = summary(out, a.transitions)
    results["comparison"] = compare(out)
    if search_table is not None:
        results["search"] = {"grids": {m: {k: list(v) for k, v in g.items()} for m, g in grids.items()},
                             "criterion": "lowest mean final RMSVE of V among grid points with no diverged sample, "
                                          "on separate samples",
                             "table": search_table, "best": hyper}
    results["seconds_total"] = round(time.perf_counter() - t_start, 1)
    return results


@one_line_errors
def main(argv=None) -> int:
    a = parse_args(argv)
    out_dir = Path(a.out)
    try:
        results = run(a, argv)
    except DivergenceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    jpath = write_json_atomic(out_dir / "results.json", results)
    ppath = out_dir / "cartpole.png"
    plot(results, ppath)
    for k, r in results["summary"].items():
        log(f"{r['label']}: final RMSVE {_fmt(r['rmsve_mean'], r['rmsve_stderr'])}, "
            f"{r['diverged_samples']} diverged")
    c = results["comparison"]
    for line in c.get("verdicts", [c.get("note", "")]):
        log(line)
    holds = {True: "yes", False: "no", None: "not compared"}[c.get("paper_ordering_holds")]
    log(f"done in {results['seconds_total']:.1f} s; paper ordering (RVF about equal to TD(lambda), both better "
        f"than TD(0)) holds: {holds}")
    print(f"wrote {jpath} and {ppath}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
