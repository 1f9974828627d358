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
import time
from pathlib import Path

import numpy as np

from rvf_tabular.toolkit.cli import (OneLineParser, finite_float, name_list, nonnegative_float, out_dir_problem,
                                     positive_int, unit_float)
from rvf_tabular.core.errors import DIVERGENCE_FACTOR, DivergenceError, value_bound
from rvf_tabular.linear.cartpole import (GAMMA, LinearPolicy, mc_horizon, monte_carlo_values, sample_on_policy_states,
                                         sample_streams)
from rvf_tabular.linear.features import (FEATURE_KINDS, FourierBasis, Observation, TileCoding, REFERENCE_SQUARED_NORM,
                                         mean_squared_norm, train_mlp_features)
from rvf_tabular.learners import LEARNERS, PluginError, get_learner, load_plugin
from rvf_tabular.linear.metrics import mean_and_stderr
from rvf_tabular.linear.policy_eval import (PAPER_GRIDS, GroundTruth, Progress, best_config, grid, paired_difference,
                                            score_configs, verdict)
from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic

LABELS = {"td0": "TD(0)", "td_lambda": "online TD(lambda)", "true_online_td_lambda": "true online TD(lambda)",
          "rtd": "RVF: RTD(0), plain V", "rtd_vbeta": "RVF: RTD(0), V^beta along trajectories"}
SHORT = {"td0": "TD(0)", "td_lambda": "online\nTD(lambda)", "true_online_td_lambda": "true online\nTD(lambda)",
         "rtd": "RVF:\nplain V", "rtd_vbeta": "RVF:\nV^beta"}
VERDICT_NAMES = {"td0": "TD(0)", "td_lambda": "TD(lambda)", "true_online_td_lambda": "true online TD(lambda)",
                 "rtd": "RVF"}
EQUIVALENCE_MARGIN = 0.05
DEFAULT_METHODS = ("td0", "td_lambda", "true_online_td_lambda", "rtd")
#: the methods of this run, name -> label (``--methods``; ``select_methods`` fills it in place)
SELECTED_METHODS = {m: get_learner(m).label for m in DEFAULT_METHODS}
MAX_MC_TAIL = 0.1   # the smallest true value is 1: a neglected tail above 0.1 would bias it by > 10%
EVAL_EVERY, VBETA_EVERY = 100, 500   # default evaluation intervals (transitions)
# --no-search's step sizes and lambda (the paper's rates for the network features)
FIXED_HYPER = {"alpha_td": 0.005, "alpha_lambda": 0.0005, "lam": 0.9, "alpha_rvf": 0.005, "alpha_beta": 0.005}


def log(msg: str) -> None:
    print(f"[cartpole] {msg}", file=sys.stderr, flush=True)


def add_common_arguments(p, default_out):
    """The arguments shared by ``experiments.cartpole`` and ``experiments.cartpole_po``."""
    p.add_argument("--out", default=default_out, help="output folder (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="the one integer seed of the run (default: 0)")
    p.add_argument("--samples", type=positive_int, default=40, help="independent samples (streams), >= 2 (40)")
    p.add_argument("--transitions", type=positive_int, default=5000, help="transitions per sample (5000)")
    p.add_argument("--gamma", type=finite_float, default=GAMMA, help=f"discount in [0, 1) ({GAMMA})")
    p.add_argument("--hidden", type=positive_int, default=32, help="network features: units per hidden layer (32)")
    p.add_argument("--mlp-states", type=positive_int, default=4000, help="network features: training states (4000)")
    p.add_argument("--mlp-rollouts", type=positive_int, default=20,
                   help="network features: MC rollouts per training state (20)")
    p.add_argument("--mlp-steps", type=positive_int, default=3000, help="network features: Adam steps (3000)")
    p.add_argument("--gt-states", type=positive_int, default=2000, help="ground-truth states (2000)")
    p.add_argument("--rollouts", type=positive_int, default=1000, help="MC rollouts per ground-truth state (1000)")
    p.add_argument("--mc-tail", type=finite_float, default=1e-4,
                   help=f"largest neglected discounted tail of a rollout, in (0, {MAX_MC_TAIL}] (1e-4)")
    p.add_argument("--window", type=positive_int, default=32,
                   help="trajectory window for V^beta along trajectories (32)")
    p.add_argument("--rtd-bootstrap", choices=("v", "vbeta"), default="v",
                   help="RTD(0) target: r + gamma V(s') (v, default) or r + gamma V^beta(s') (vbeta)")
    p.add_argument("--search-samples", type=positive_int, default=None,
                   help="separate samples for the grid search, >= 1 (default: --samples)")
    p.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                   help="comma-separated registered learners with a step driver over continuous states "
                        f"(default {','.join(DEFAULT_METHODS)}); the paired comparisons cover the built-in four")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE_OR_FILE",
                   help="import a Python module or .py file that registers learners "
                        "(rvf_tabular.learners.register_learner); their names then work in --methods (repeatable)")


def parse_args(argv=None):
    p = OneLineParser(prog="python -m experiments.cartpole", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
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


def validate_common(a):
    """Range checks of the shared arguments, and the output folder, before any expensive work."""
    if a.samples < 2:
        raise ValueError(f"--samples must be at least 2 (standard errors over samples), got {a.samples}")
    if a.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {a.seed}")
    if not 0.0 <= a.gamma < 1.0:
        raise ValueError(f"--gamma must be in [0, 1), got {a.gamma}")
    if not 0.0 < a.mc_tail <= MAX_MC_TAIL:
        raise ValueError(f"--mc-tail must be in (0, {MAX_MC_TAIL}] (the bias a cut rollout may add to a true "
                         f"value of at least 1), got {a.mc_tail:g}")
    select_methods(a)
    problem = out_dir_problem(a.out)
    if problem:
        raise ValueError(problem)


def select_methods(a):
    """Load ``--plugin`` modules, then set ``SELECTED_METHODS`` from ``--methods`` (ValueError naming the flag)."""
    for source in a.plugin:
        try:
            load_plugin(source)
        except PluginError as exc:
            raise ValueError(f"--plugin: {exc}") from None
    usable = [k for k, v in LEARNERS.items() if v.stream is not None and not v.per_state]
    try:
        names = name_list(usable, what="learners with a step driver over continuous states")(a.methods)
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"argument --methods: {exc}") from None
    SELECTED_METHODS.clear()
    SELECTED_METHODS.update({m: get_learner(m).label for m in names})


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
def ground_truth(policy, gamma, n_states, rollouts, window, tail, ss_states, ss_mc, logger=log):
    """On-policy states (with their trajectory windows) and their Monte Carlo values, with progress."""
    t = time.perf_counter()
    ops = sample_on_policy_states(policy, np.random.default_rng(ss_states), n_states, window=window)
    logger(f"ground truth: {n_states} on-policy states x {rollouts} rollouts, horizon {mc_horizon(gamma, tail)} ...")
    mc = monte_carlo_values(policy, ops.states, rollouts, gamma, np.random.default_rng(ss_mc), tail_tol=tail,
                            progress=Progress("ground truth rollouts", logger))
    logger(f"ground truth done in {time.perf_counter() - t:.1f} s: values {mc.values.min():.2f}..{mc.values.max():.2f}, "
           f"RMS standard error {np.sqrt(np.mean(mc.stderr ** 2)):.4f}")
    return ops, mc, time.perf_counter() - t


def mlp_training_data(policy, gamma, n_states, rollouts, ss):
    """On-policy states and their Monte Carlo returns for fitting the network features (its own seeds)."""
    ss_states, ss_mc = ss.spawn(2)
    ops = sample_on_policy_states(policy, np.random.default_rng(ss_states), n_states, window=1)
    mc = monte_carlo_values(policy, ops.states, rollouts, gamma, np.random.default_rng(ss_mc))
    return ops.states, mc.values


def fit_network_features(states, targets, observation, hidden, ss, steps=3000, logger=log):
    """The pretrained network on what the learner observes: fit to Monte Carlo returns of the true
    states from ``observation(states)``, then frozen."""
    t = time.perf_counter()
    ss_obs, ss_fit = ss.spawn(2)
    obs = observation(states, np.random.default_rng(ss_obs))
    feats = train_mlp_features(obs, targets, np.random.default_rng(ss_fit), hidden=hidden, steps=steps)
    logger(f"network features ({observation.name}): trained on {states.shape[0]} states in "
           f"{time.perf_counter() - t:.1f} s, loss {feats.training['initial_loss']:.3f} -> "
           f"{feats.training['final_loss']:.3f}")
    return feats


def build_features(a, policy, gamma, ss):
    if a.features == "fourier":
        return FourierBasis(a.order)
    if a.features == "tiles":
        return TileCoding(a.tilings, a.tiles)
    ss_data, ss_fit = ss.spawn(2)
    states, targets = mlp_training_data(policy, gamma, a.mlp_states, a.mlp_rollouts, ss_data)
    return fit_network_features(states, targets, Observation(), a.hidden, ss_fit, a.mlp_steps)


def step_scale(rule, features, states):
    """``(scale, note, E||x||^2)``: rates are multiplied by ``scale`` = 1 (raw) or
    ``min(1, REFERENCE_SQUARED_NORM / E||x||^2)`` (norm), the mean taken over ``states``: a basis
    with a larger squared norm than the network features gets proportionally smaller rates, one
    with a smaller norm keeps the paper's rates (scaling them up made RTD diverge on tiles)."""
    msn = mean_squared_norm(features, states)
    if rule == "raw":
        return 1.0, f"rates used as given (E||x||^2 = {msn:.4g} on the search samples)", msn
    return min(1.0, REFERENCE_SQUARED_NORM / msn), (
        f"rates x min(1, {REFERENCE_SQUARED_NORM:g} / E||x||^2), E||x||^2 = {msn:.4g} on the search samples"), msn


def method_hyper(a):
    """--no-search settings: the flags for the built-in four, a user learner's defaults of its step sizes."""
    flags = {"td0": {"alpha": a.alpha_td},
             "td_lambda": {"alpha": a.alpha_lambda, "lam": a.lam},
             "true_online_td_lambda": {"alpha": a.alpha_lambda, "lam": a.lam},
             "rtd": {"alpha": a.alpha_rvf, "alpha_beta": a.alpha_beta}}
    return {m: flags.get(m, {k: get_learner(m).defaults[k] for k in get_learner(m).stream_hyper}) for m in SELECTED_METHODS}


def search(stream, features, truth, gamma, bound, scale, bootstrap, logger=log):
    """Every grid point of every method on ``stream`` (one batch per method); the best is the lowest
    mean RMSVE of V after the last transition among grid points with no diverged sample."""
    T = stream.shape[1]
    table, best = {}, {}
    for method in SELECTED_METHODS:
        configs = grid(method)
        ev = score_configs(method, stream, features, configs, truth, gamma=gamma, checkpoints=[T], bound=bound,
                      bootstrap=bootstrap, step_scale=scale)
        i, means = best_config(ev)
        table[method] = [{**c, "final_rmsve_mean": None if m is None else round(m, 4),
                          "diverged_samples": int((~ok).sum())} for c, m, ok in zip(configs, means, ev.ok)]
        if i is None:
            raise DivergenceError(SELECTED_METHODS[method], int(np.flatnonzero(~ev.ok.all(axis=0))[0]), -1,
                                  "every grid point diverged on some search sample; try --step-rule norm")
        best[method] = configs[i]
        logger(f"search {SELECTED_METHODS[method]}: {len(configs)} grid points x {stream.shape[0]} samples in "
               f"{ev.seconds:.1f} s; best {configs[i]} (final RMSVE {means[i]:.3f}); "
               f"{sum(m is None for m in means)} grid points with a diverged sample")
    return table, best


def run_methods(a, stream, features, hyper, truth, gamma, bound, scale, logger=log):
    T = a.transitions
    ck = np.unique(np.r_[np.arange(0, T + 1, a.eval_every), T])
    vb_ck = ck[(ck % a.vbeta_every == 0) | (ck == T)]
    out = {}
    for method in SELECTED_METHODS:
        ev = score_configs(method, stream, features, [hyper[method]], truth, gamma=gamma, checkpoints=ck, bound=bound,
                      vbeta_checkpoints=vb_ck, bootstrap=a.rtd_bootstrap, step_scale=scale)
        ok = ev.ok[0]
        entry = {"label": LABELS.get(method, SELECTED_METHODS[method]), "hyper": hyper[method],
                 "effective_step_sizes": {k: hyper[method][k] * scale for k in ("alpha", "alpha_beta")
                                          if k in hyper[method]},
                 "diverged_samples": np.flatnonzero(~ok).tolist(),
                 "diverged_at_transition": ev.diverged_at[0, ~ok].tolist()}
        entry.update(_curve(ev.rmsve[0], ok, "rmsve"))
        if method == "rtd":
            entry["bootstrap"] = a.rtd_bootstrap
            beta = ev.beta_final[0, ok]
            entry["vbeta"] = {"transitions": vb_ck.tolist(), **_curve(ev.rmsve_vbeta[0], ok, "rmsve"),
                              "window": a.window,
                              "truncated_weight_mean": float(ev.truncated_weight[0, ok].mean()) if ok.any() else None}
            entry["beta_on_ground_truth_states"] = {
                "mean": float(beta.mean()) if beta.size else None,
                "quantiles_5_50_95": np.quantile(beta, [0.05, 0.5, 0.95]).tolist() if beta.size else None}
        out[method] = entry
        fin, se = entry["rmsve_mean"][-1], entry["rmsve_stderr"][-1]
        logger(f"{SELECTED_METHODS[method]}: {ev.seconds:.1f} s, RMSVE after {T} transitions {_fmt(fin, se)}, "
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
                "label": e["label"] if k == "V" else LABELS["rtd_vbeta"], "transitions": T,
                "rmsve_mean": _r(mean), "rmsve_stderr": _r(se),
                "rmsve_median": _r(np.median(np.asarray(per)[ok])) if ok.any() else None,
                "diverged_samples": int((~ok).sum())}
    return res


def compare(out):
    """Paired differences after the last transition (same samples for every method), with verdicts."""
    fin = {m: np.asarray(out[m]["final_per_sample"], dtype=float) for m in SELECTED_METHODS}
    ok = np.ones_like(next(iter(fin.values())), dtype=bool)
    for m in SELECTED_METHODS:
        ok[out[m]["diverged_samples"]] = False
    res = {"samples_used": int(ok.sum())}
    if not set(DEFAULT_METHODS) <= set(SELECTED_METHODS):
        res["note"] = f"the paired comparisons need all of {','.join(DEFAULT_METHODS)}"
        return res
    pairs = [("rtd", "td_lambda"), ("td_lambda", "td0"), ("rtd", "td0"), ("true_online_td_lambda", "td0"),
             ("rtd", "true_online_td_lambda")]
    verdicts = []
    for x, y in pairs:
        d = paired_difference(fin[x], fin[y], ok)
        res[f"{x}_minus_{y}"] = {"mean": _r(d["mean"], 6), "stderr": _r(d["stderr"], 6)}
        verdicts.append(verdict(VERDICT_NAMES[x], VERDICT_NAMES[y], d))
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
        ax.plot(x, mean, color=plotting.color_for(m), label=lab)
        ax.fill_between(x, mean - se, mean + se, color=plotting.color_for(m), alpha=0.2)
        if np.any(mean > top):
            notes.append(f"{e['label']}: mean leaves the axis after {x[np.argmax(mean > top)]} transitions")
        if m == "rtd":
            vb = e["vbeta"]
            vm = np.asarray([np.nan if v is None else v for v in vb["rmsve_mean"]], dtype=float)
            vs = np.asarray([np.nan if v is None else v for v in vb["rmsve_stderr"]], dtype=float)
            ax.errorbar(vb["transitions"], vm, yerr=vs, color=plotting.color_for(m), ls="--", marker="o", ms=3,
                        label=LABELS["rtd_vbeta"])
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
        cols.append(plotting.color_for(m))
        names.append(SHORT.get(m, SELECTED_METHODS.get(m, m)))
        finals.append(np.asarray([np.nan if v is None else v for v in e["final_per_sample"]], dtype=float))
        divs.append(np.asarray(e["diverged_samples"], dtype=int))
        if m == "rtd":
            cols.append("salmon")
            names.append(SHORT["rtd_vbeta"])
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
    ops, mc, t_gt = ground_truth(policy, gamma, a.gt_states, a.rollouts, a.window, a.mc_tail, ss_states, ss_mc)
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
        search_table, hyper = search(s_stream, features, truth, gamma, bound, scale, a.rtd_bootstrap)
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
        results["search"] = {"grids": {k: list(g) for k, g in PAPER_GRIDS.items()},
                             "criterion": "lowest mean final RMSVE of V among grid points with no diverged sample, "
                                          "on separate samples",
                             "table": search_table, "best": hyper}
    results["seconds_total"] = round(time.perf_counter() - t_start, 1)
    return results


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
