"""CartPole under partial observability: does RVF's V^beta help a linear learner that cannot see the state?

The learner observes ``o = observe(s)`` instead of the state ``s``: the full state; the state with
Gaussian sensor noise of standard deviation sigma (default 0.05, 0.1, 0.3) added to the normalised
state (each variable scaled to [0, 1] by its bound, then clipped back); or the state with both
velocities hidden, so its features are functions of (x, theta) alone. The pretrained network is
fitted on the same observations it will see (its targets are Monte Carlo returns of the true states),
then frozen; the linear learners run on its features. The ground truth stays the Monte Carlo value of
the true state, and V^beta is run along the observed on-policy path that leads to each ground-truth
state.

For each observation case every method's grid (the paper's) is searched on separate samples (TD
variants and RVF's V by the final RMSVE of V, RVF's V^beta by the final RMSVE of V^beta), then the
best setting runs on 40 samples x 5000 transitions (the same true-state samples in every case, each
case with its own noise) and the final RMSVEs are compared pairwise over samples.

    python -m experiments.cartpole_po --out runs/cartpole_po

Writes ``results.json``, ``table.md`` and ``cartpole_po.png`` (RMSVE vs observation quality per
method, and RVF's paired differences) into ``--out``; progress with elapsed time and ETA on stderr.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from rvf_tabular.core.errors import DIVERGENCE_FACTOR, value_bound
from rvf_tabular.learners import method
from rvf_tabular.learners.builtin import CARTPOLE_GRID
from rvf_tabular.linear.cartpole import LinearPolicy, sample_streams
from rvf_tabular.linear.features import FourierBasis, Observation, observe_stream
from rvf_tabular.linear.metrics import mean_and_stderr
from rvf_tabular.linear.policy_eval import (PROTOCOL, GroundTruth, best_config, paired_comparison, score_configs,
                                            verdict)
from rvf_tabular.linear.protocol import fit_network_features, ground_truth, mlp_training_data, step_scale
from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.cartpole import add_common_arguments, validate_common
from rvf_tabular.toolkit.cli import (CommaList, EXIT_STATUS, OneLineParser, finite_float, nonnegative_float, note_aliases,
                                     one_line_errors)
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic, write_text_atomic
from rvf_tabular.toolkit.progress import Progress
from rvf_tabular.toolkit.search import grid_points

DEFAULT_NOISES = (0.05, 0.1, 0.3)
MAX_NOISE = 1.0   # sigma on the state scaled to [0, 1]: beyond its whole width the observation is mostly noise
#: the paper's comparisons: RVF's V^beta and its plain V against each TD method
PAIRS = (("rtd_vbeta", "td0"), ("rtd_vbeta", "td_lambda"), ("rtd_vbeta", "true_online_td_lambda"),
         ("rtd", "td0"), ("rtd_vbeta", "rtd"))


def rows_of(methods) -> list[str]:
    """The table's rows: each method, and after a path learner its prediction along the paths."""
    return [r for m in methods for r in ([m, f"{m}_vbeta"] if method(m).learner.path_values is not None else [m])]


def name(row: str) -> str:
    """A row's label: the method's; ``NAME_vbeta``: its V^beta along the observed paths."""
    return f"{method(row[:-6]).label} (V^beta)" if row.endswith("_vbeta") else method(row).label


def color(row: str) -> str:
    """A row's colour: its method's."""
    return method(row[:-6] if row.endswith("_vbeta") else row).style.color


def log(msg: str) -> None:
    print(f"[cartpole_po] {msg}", file=sys.stderr, flush=True)


def parse_args(argv=None):
    p = OneLineParser(prog="python -m experiments.cartpole_po", description=__doc__, epilog=EXIT_STATUS + ".")
    add_common_arguments(p, "runs/cartpole_po")
    p.add_argument("--noises", action=CommaList, item=finite_float, default=list(DEFAULT_NOISES), metavar="SIGMAS",
                   help=f"comma-separated sensor noise sigmas on the normalised state, each in (0, {MAX_NOISE:g}] "
                        f"and given once ({','.join(map(str, DEFAULT_NOISES))}); the state is scaled to [0, 1], so "
                        f"beyond sigma {MAX_NOISE:g} the clipped observation is mostly noise")
    p.add_argument("--beta-rates", action=CommaList, item=nonnegative_float, default=list(CARTPOLE_GRID["alpha_beta"]),
                   metavar="RATES",
                   help="comma-separated beta step sizes of RVF to search (default the paper's grid, "
                        f"{','.join(map(str, CARTPOLE_GRID['alpha_beta']))}); 0 alone holds beta at 0.5, a control")
    p.add_argument("--features", choices=("mlp", "fourier"), default="mlp",
                   help="mlp: the pretrained network, fitted per observation case (default); fourier: order-3 basis "
                        "with rates x min(1, 32 / E||x||^2)")
    a = p.parse_args(argv)
    try:
        validate_common(a)
        bad = [s for s in a.noises if not s > 0.0]
        if bad:
            raise ValueError(f"--noises must all be > 0 (the noise-free case is always run), got {bad}")
        bad = [s for s in a.noises if s > MAX_NOISE]
        if bad:
            raise ValueError(f"--noises must all be at most {MAX_NOISE:g} (the width of the normalised state: "
                             f"beyond it the clipped observation is mostly noise), got {bad}")
        dup = next((s for i, s in enumerate(a.noises) if s in a.noises[:i]), None)
        if dup is not None:
            raise ValueError(f"--noises lists {dup:g} more than once: each sigma is one observation case")
    except ValueError as exc:
        p.error(str(exc))
    note_aliases(a.methods_text, context="")
    return a


def observations(noises):
    """The observation cases, best to worst information: full state, noise sigmas ascending, no velocities."""
    return [Observation()] + [Observation(noise=s) for s in sorted(set(noises))] + \
           [Observation(hide_velocities=True)]


def run_case(a, obs, ss, base, gamma, bound):
    """Search and evaluate every method under one observation case; per-sample final RMSVEs."""
    ss_fit, ss_eval, ss_search, ss_gt = ss.spawn(4)
    ops, mc, train, stream, s_stream = base
    if a.features == "mlp":
        features = fit_network_features(train[0], train[1], obs, a.hidden, ss_fit, a.mlp_steps, logger=log)
    else:
        features = FourierBasis(3)
    e_obs = observe_stream(stream, obs, [np.random.default_rng(s) for s in ss_eval.spawn(stream.shape[0])])
    s_obs = observe_stream(s_stream, obs, [np.random.default_rng(s) for s in ss_search.spawn(s_stream.shape[0])])
    hist = obs(ops.history, np.random.default_rng(ss_gt))
    truth = GroundTruth(mc.values, hist[:, -1], hist, ops.history_valid, ops.ages)
    scale, scale_note, _ = step_scale("raw" if a.features == "mlp" else "norm", features, s_obs.states)
    T = stream.shape[1]
    kw = dict(gamma=gamma, checkpoints=[T], bound=bound, bootstrap=a.rtd_bootstrap, step_scale=scale)
    finals, best, search_table, diverged, beta = {}, {}, {}, {}, {}
    for m in a.methods:
        grid = method(m).grid(PROTOCOL)
        if "alpha_beta" in grid:
            grid["alpha_beta"] = tuple(a.beta_rates)
        configs = grid_points(grid)
        ev = score_configs(m, s_obs, features, configs, truth, **kw)
        scores = ["rmsve"] + (["rmsve_vbeta"] if ev.rmsve_vbeta is not None else [])
        chosen = []
        for score in scores:
            key = m if score == "rmsve" else f"{m}_vbeta"
            i, means = best_config(ev, score)
            search_table[key] = [None if m is None else round(m, 4) for m in means]
            if i is None:
                best[key] = None
                continue
            best[key] = configs[i]
            chosen.append((key, score, configs[i]))
        for key, score, cfg in chosen:
            ev_e = score_configs(m, e_obs, features, [cfg], truth, **kw)
            finals[key] = getattr(ev_e, score)[0, :, -1]
            diverged[key] = ~ev_e.ok[0]
            if ev_e.beta_final is not None:
                b = ev_e.beta_final[0, ev_e.ok[0]]
                beta[key] = {"mean": float(b.mean()) if b.size else None,
                             "quantiles_5_50_95": np.quantile(b, [.05, .5, .95]).tolist() if b.size else None,
                             "truncated_weight_mean": float(ev_e.truncated_weight[0, ev_e.ok[0]].mean())
                             if b.size else None}
    return features, finals, diverged, best, search_table, beta, scale_note


def case_summary(finals, diverged, rows):
    """Mean +- s.e. of each row's final RMSVE over its non-diverged samples, and the paired differences."""
    out = {}
    for k in rows:
        if k not in finals:
            out[k] = {"mean": None, "stderr": None, "diverged": None, "note": "every grid point diverged"}
            continue
        ok = ~diverged[k]
        m, s = mean_and_stderr(finals[k][ok]) if ok.sum() >= 2 else (np.nan, np.nan)
        out[k] = {"mean": _r(m), "stderr": _r(s), "diverged": int((~ok).sum())}
    diffs = {}
    for x, y in PAIRS:
        if x in finals and y in finals:
            d = paired_comparison(finals[x], finals[y], ~diverged[x] & ~diverged[y])
            diffs[f"{x}_minus_{y}"] = {"mean": _r(d["mean"], 6), "stderr": _r(d["stderr"], 6),
                                       "samples": d["samples"], "verdict": verdict(name(x), name(y), d)}
    return out, diffs


def _r(x, digits=4):
    return None if x is None or not np.isfinite(x) else round(float(x), digits)


def table_markdown(results) -> str:
    """One row per observation case: each method's final RMSVE (mean +- s.e.; diverged samples) and
    RVF's paired differences (mean +- s.e., negative = RVF better)."""
    rows = rows_of(results["config"]["methods"])
    head = ["observation"] + [name(k) for k in rows] + ["V^beta - TD(0)", "V^beta - TD(lambda)",
                                                          "V^beta - true online", "V - TD(0)", "mean beta"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def ms(e):
        if e["mean"] is None:
            return "n/a"
        return f"{e['mean']:.3f} +- {e['stderr']:.3f}" + (f" ({e['diverged']} div.)" if e.get("diverged") else "")

    for c in results["cases"]:
        cells = [c["observation"]["name"]] + [ms(c["rmsve"][k]) for k in rows]
        for x, y in PAIRS[:4]:
            d = c["paired_differences"].get(f"{x}_minus_{y}")
            cells.append("n/a" if d is None or d["mean"] is None else f"{d['mean']:+.3f} +- {d['stderr']:.3f}")
        b = c["beta"].get("rtd_vbeta", {}).get("mean")
        cells.append("n/a" if b is None else f"{b:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(results, path):
    """Left: final RMSVE (mean +- s.e.) per method vs observation case. Right: RVF's paired differences
    (V^beta minus each TD method, mean +- 2 s.e.; below 0 = RVF better)."""
    plt = plotting.pyplot()

    cases = results["cases"]
    names = [plotting.mathify(c["observation"]["name"].replace(", ", "\n").replace("noise sigma=", "noise\nsigma="))
             for c in cases]
    x = np.arange(len(cases))
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 4.8))
    line = np.asarray([not c["observation"]["hide_velocities"] for c in cases])  # noise levels joined by lines
    for j, k in enumerate(rows_of(results["config"]["methods"])):
        m = np.asarray([np.nan if c["rmsve"][k]["mean"] is None else c["rmsve"][k]["mean"] for c in cases])
        s = np.asarray([np.nan if c["rmsve"][k]["stderr"] is None else c["rmsve"][k]["stderr"] for c in cases])
        off = (j - 2) * 0.06
        ax.errorbar(x[line] + off, m[line], yerr=s[line], color=color(k), marker="o", ms=4, capsize=2,
                    label=plotting.mathify(name(k)), ls="--" if k.endswith("_vbeta") else "-")
        ax.errorbar(x[~line] + off, m[~line], yerr=s[~line], color=color(k), marker="s", ms=4, capsize=2, ls="")
    ax.set_xticks(x)
    ax.set_xticklabels(names, fontsize=8)
    ax.set_ylabel(f"final RMSVE vs the true state's value ({results['config']['gt_states']} states)")
    ax.set_title(f"CartPole, {results['config']['features']} features, {results['config']['samples']} samples x "
                 f"{results['config']['transitions']} transitions; best grid point per method and case", fontsize=9)
    plotting.legend_below(ax)
    for j, (xk, yk) in enumerate(PAIRS[:4]):
        key = f"{xk}_minus_{yk}"
        d = [c["paired_differences"].get(key) for c in cases]
        m = np.asarray([np.nan if e is None or e["mean"] is None else e["mean"] for e in d])
        s = np.asarray([np.nan if e is None or e["stderr"] is None else e["stderr"] for e in d])
        off = (j - 1.5) * 0.08
        ax2.errorbar(x[line] + off, m[line], yerr=2 * s[line], marker="o", ms=4, capsize=2, color=color(yk),
                     ls="--" if xk.endswith("_vbeta") else ":", label=plotting.mathify(f"{name(xk)} - {name(yk)}"),
                     mfc="white" if xk == "rtd" else None)
        ax2.errorbar(x[~line] + off, m[~line], yerr=2 * s[~line], marker="s", ms=4, capsize=2, color=color(yk),
                     ls="", mfc="white" if xk == "rtd" else None)
    ax2.axhline(0.0, color="black", lw=0.8)
    ax2.set_xticks(x)
    ax2.set_xticklabels(names, fontsize=8)
    ax2.set_ylabel("paired difference of final RMSVE (mean ± 2 s.e.)")
    ax2.set_title("RVF minus each baseline, per case (below 0: RVF better)", fontsize=9)
    plotting.legend_below(ax2, ncol=2)
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


def run(a, argv=None) -> dict:
    t0 = time.perf_counter()
    policy = LinearPolicy()
    gamma = a.gamma
    bound = value_bound(1.0, gamma)
    ss = np.random.SeedSequence(a.seed)
    ss_states, ss_mc, ss_train, ss_samples, ss_search, ss_cases = ss.spawn(6)
    ops, mc, t_gt = ground_truth(policy, gamma, a.gt_states, a.rollouts, a.window, a.mc_tail, ss_states, ss_mc,
                                 log, Progress("ground truth rollouts", log=log))
    train = mlp_training_data(policy, gamma, a.mlp_states, a.mlp_rollouts, ss_train) if a.features == "mlp" else None
    stream = sample_streams(policy, [np.random.default_rng(s) for s in ss_samples.spawn(a.samples)], a.transitions)
    n_search = a.search_samples or a.samples
    s_stream = sample_streams(policy, [np.random.default_rng(s) for s in ss_search.spawn(n_search)], a.transitions)
    base = (ops, mc, train, stream, s_stream)
    obs_list = observations(a.noises)
    cases = []
    t_cases = time.perf_counter()
    for j, (obs, ss_c) in enumerate(zip(obs_list, ss_cases.spawn(len(obs_list)))):
        tc = time.perf_counter()
        features, finals, diverged, best, table, beta, note = run_case(a, obs, ss_c, base, gamma, bound)
        rows, diffs = case_summary(finals, diverged, rows_of(a.methods))
        cases.append({"observation": obs.config(), "features": features.config(), "step_sizes": note,
                      "best": best, "rmsve": rows, "paired_differences": diffs, "beta": beta,
                      "search_final_rmsve_mean": table,
                      "final_per_sample": {k: v.tolist() for k, v in finals.items()},
                      "diverged_samples": {k: np.flatnonzero(v).tolist() for k, v in diverged.items()},
                      "seconds": round(time.perf_counter() - tc, 1)})
        el = time.perf_counter() - t_cases
        log(f"case {j + 1}/{len(obs_list)} ({obs.name}) in {time.perf_counter() - tc:.1f} s; elapsed {el:.0f} s, "
            f"ETA {el / (j + 1) * (len(obs_list) - j - 1):.0f} s; "
            + "; ".join(f"{name(k)} {rows[k]['mean']}" for k in rows))
        for d in diffs.values():
            log("  " + d["verdict"])
    return {
        "experiment": "cartpole linear policy evaluation under partial observability",
        **run_header("experiments.cartpole_po", argv, a.seed),
        "config": {"seed": a.seed, "samples": a.samples, "search_samples": n_search, "transitions": a.transitions,
                   "gamma": gamma, "features": a.features, "gt_states": a.gt_states, "rollouts": a.rollouts,
                   "window": a.window, "rtd_bootstrap": a.rtd_bootstrap, "policy": policy.config(),
                   "methods": list(a.methods),
                   "grids": {m: {k: list(a.beta_rates if k == "alpha_beta" else v) for k, v in method(m).grid(PROTOCOL).items()}
                             for m in a.methods},
                   "selection": ("per case and method, the grid point with the lowest mean final RMSVE on the search "
                                 "samples among those with no diverged sample; RVF (V) by the RMSVE of V, RVF "
                                 "(V^beta) by the RMSVE of V^beta"),
                   "divergence_bound": bound,
                   "divergence_rule": f"|V| on a ground-truth state above {DIVERGENCE_FACTOR:g} / (1 - gamma), or "
                                      "non-finite / huge weights; such samples are counted and left out",
                   "seeds": "SeedSequence(seed).spawn(6): ground-truth states, MC rollouts, network training data, "
                            "samples, search samples, cases (each: network fit, eval noise, search noise, "
                            "ground-truth noise)"},
        "ground_truth": {"n_states": a.gt_states, "rollouts": a.rollouts, "value_mean": float(mc.values.mean()),
                         "stderr_rms": float(np.sqrt(np.mean(mc.stderr ** 2))), "seconds": round(t_gt, 1),
                         "note": "Monte Carlo value of the true state, whatever the learner observes"},
        "cases": cases,
        "seconds_total": round(time.perf_counter() - t0, 1),
    }


@one_line_errors
def main(argv=None) -> int:
    a = parse_args(argv)
    out = Path(a.out)
    results = run(a, argv)
    jpath = write_json_atomic(out / "results.json", results)
    tpath = out / "table.md"
    text = table_markdown(results)
    write_text_atomic(tpath, text)
    ppath = out / "cartpole_po.png"
    plot(results, ppath)
    sys.stderr.write(text)
    log(f"done in {results['seconds_total']:.1f} s")
    print(f"wrote {jpath}, {tpath} and {ppath}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
