"""The Preferential TD paper's linear comparison, redone, with RTD and O-RTD added.

Tasks: the Y-chain (100 episodes) and the elevator (200 episodes) of lengths 5, 10, 15, 20, 25
(``rvf_tabular.processes.tasks``); gamma = 1, a fair coin, weights start at 0; the error after each episode is
the mean squared error of ``w . x(s)`` over the fully observed states. Methods at the PTD paper's
settings (per-state parameters in ``NoisyTask.params``, learning rates in each method's ``ptd_figure``
protocol of the learner registry):

    ptd                    PTD, beta = 1 on fully observed states, 0 elsewhere
    td_lambda_sd           TD(lambda) with a state-dependent lambda: 0 on fully observed states,
                           1 (Y-chain) / 0.99 (elevator) elsewhere
    etd:interest=variable  ETD(lambda), interest 0.5 on fully observed states, 0 elsewhere, lambda = 1 - beta
    etd:interest=fixed     ETD(lambda), interest 0.01 everywhere, lambda = 1 - beta

and, at settings found by a grid search on separate seeds (``--search-seed``; the learner's declared
grid; best mean area under the curve, no diverged seed):

    ortd                                    O-RTD(0), beta = PTD's beta (given)
    rtd                                     RTD(0), beta = sigmoid(omega . x) learned on the value's features
    rtd:beta_features=observation_type      RTD(0), beta learned on the observation type [fully observed, noisy]
    ortd:lam=0.9:view=offline               O-RTD(lambda), beta given, lambda-return targets (forward view)
    rtd:lam=0.9:view=offline                RTD(lambda), beta learned, lambda-return targets (forward view)
    gru                                     the GRU on the per-visit features

Any other registered learner with a step or streams driver (``--plugin FILE_OR_MODULE`` for your
own) is searched the same way. Earlier names (``etd_variable``, ``etd_fixed``, ``rtd_typed``) are
accepted and say once what they now mean; ``td_lambda`` is TD(lambda) with one constant lambda
(searched), the paper's state-dependent one is ``td_lambda_sd``.

Jobs (``toolkit.jobs.ptd_figure_job``) run in ``--workers`` local processes, one per task and length,
or in this process with ``--workers 1`` (every length of a task in one batch), or on a Dask cluster
with ``--scheduler`` (``local``: one of ``--workers`` processes on this machine; an address: a running
scheduler's workers; docs/cluster.md). The numbers are the same wherever the jobs run.

Writes ``results.json`` (``rows``: one per task, length and method with the final error's mean and
standard error over seeds; the curves; the searches; RTD's learned beta) and ``ptd_figure.png``.

    python -m experiments.ptd_figure --out runs/ptd_figure
    python -m experiments.ptd_figure --lengths 10 --seeds 5 --out /tmp/quick
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from rvf_tabular.learners import method
from rvf_tabular.processes.tasks import MAX_LENGTH, PTD_LENGTHS
from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.cli import (OneLineParser, add_plugin_argument, check_out_dir, load_plugins,
                                     nonnegative_int, note_aliases, one_line_errors, parse_methods,
                                     plugin_sources, positive_int)
from rvf_tabular.toolkit.cluster import add_scheduler_argument, check_scheduler, run_jobs
from rvf_tabular.toolkit.jobs import PTD_TASK_NAMES as TASK_NAMES
from rvf_tabular.toolkit.jobs import paper_alphas, ptd_figure_job
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic
from rvf_tabular.toolkit.progress import Progress

ALL_METHODS = ("ptd", "td_lambda_sd", "etd:interest=variable", "etd:interest=fixed", "ortd", "rtd",
               "rtd:beta_features=observation_type", "ortd:lam=0.9:view=offline", "rtd:lam=0.9:view=offline", "gru")
PTD_EPISODES = {"ychain": 100, "elevator": 200}   # the episodes per seed, for the order of the jobs


def plot(results: dict, path: Path, curve_length: int) -> None:
    """Top: final MSE (mean +- s.e.) against the chain length; bottom: learning curves at one length."""
    plt = plotting.pyplot()
    tasks = results["config"]["tasks"]
    fig, axes = plt.subplots(2, len(tasks), figsize=(5.5 * len(tasks), 7), squeeze=False)
    for j, t in enumerate(tasks):
        ax = axes[0, j]
        for m in _in_order(results["config"]["methods"]):
            pts = [r for r in results["rows"] if r["task"] == t and r["method"] == m and r["final_mean"] is not None]
            if pts:
                x = [r["length"] for r in pts]
                y = np.array([r["final_mean"] for r in pts])
                se = np.array([r["final_se"] or 0.0 for r in pts])
                meth = method(m)
                ax.errorbar(x, y, yerr=se, label=plotting.mathify(meth.label), ms=4, capsize=3, **meth.style.kwargs())
        ax.set(title=f"{t}: MSE after the last episode", xlabel="chain length $n$",
               ylabel="MSE (fully observed states)", yscale="log")
        plotting.plain_log_labels(ax)
        ax = axes[1, j]
        cur = results["curves"].get(t, {}).get(str(curve_length), {})
        for m in _in_order(cur):
            mean, c, meth = np.array(cur[m]["mean"], dtype=float), cur[m], method(m)
            plotting.band(ax, np.arange(mean.size), mean, None if c["se"] is None else np.array(c["se"], dtype=float),
                          label=plotting.mathify(meth.label), style=meth.style)
        ax.set(title=f"{t}, $n$ = {curve_length}: mean $\\pm$ s.e. over seeds", xlabel="episode", ylabel="MSE",
               yscale="log")
        plotting.plain_log_labels(ax)
    plotting.legend_outside(fig, axes, ncol=4)
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


def _in_order(specs) -> list:
    """Method specs in their order in tables (``Method.order``)."""
    return sorted(specs, key=lambda m: method(m).order)


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="python -m experiments.ptd_figure", description=__doc__)
    p.add_argument("--tasks", default=",".join(TASK_NAMES), help="comma-separated subset of ychain,elevator")
    p.add_argument("--lengths", default=",".join(map(str, PTD_LENGTHS)),
                   help=f"comma-separated chain lengths in [2, {MAX_LENGTH}] (default 5,10,15,20,25)")
    p.add_argument("--methods", default=",".join(ALL_METHODS),
                   help=f"comma-separated methods, name or name:key=value (default {','.join(ALL_METHODS)}); "
                        "methods without the paper's rates are searched")
    add_plugin_argument(p)
    p.add_argument("--seeds", type=positive_int, default=25, help="evaluation seeds (default 25)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="integer seed of the evaluation runs (default 0)")
    p.add_argument("--search-seeds", type=positive_int, default=10, help="seeds of the search (default 10)")
    p.add_argument("--search-seed", type=nonnegative_int, default=None,
                   help="integer seed of the search runs (default: --seed + 1000, apart from the evaluation seeds)")
    p.add_argument("--episodes", type=positive_int, default=None,
                   help="episodes per seed (default: the paper's, 100 Y-chain / 200 elevator)")
    p.add_argument("--curve-length", type=positive_int, default=None,
                   help="length whose curves are plotted, one of --lengths (default 10 if run, else the first)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="local worker processes, alone or as the cluster of --scheduler local, one (task, length) job "
                        "each at a time (default: the cores available, at most one per job; 1 without --scheduler: "
                        "every length of a task in one batch in this process)")
    add_scheduler_argument(p)
    p.add_argument("--out", type=Path, default=Path("runs/ptd_figure"), help="output folder (default runs/ptd_figure)")
    return p


def _csv(parser, flag, text, allowed=None, kind=str):
    items = [t.strip() for t in text.split(",") if t.strip()]
    try:
        vals = [kind(t) for t in items]
    except ValueError:
        parser.error(f"{flag} must be a comma-separated list of {'integers' if kind is int else 'names'}, got {text!r}")
    if not vals or (allowed is not None and any(v not in allowed for v in vals)):
        parser.error(f"{flag} must be a comma-separated subset of {','.join(allowed)}, got {text!r}")
    return list(dict.fromkeys(vals))


def parse_args(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    args.tasks = _csv(parser, "--tasks", args.tasks, TASK_NAMES)
    load_plugins(parser, args.plugin)
    methods_text, args.methods = args.methods, parse_methods(parser, args.methods)
    args.lengths = _csv(parser, "--lengths", args.lengths, kind=int)
    if min(args.lengths) < 2 or max(args.lengths) > MAX_LENGTH:
        parser.error(f"--lengths must be integers in [2, {MAX_LENGTH}], got {','.join(map(str, args.lengths))}")
    if args.curve_length is None:
        args.curve_length = 10 if 10 in args.lengths else args.lengths[0]
    elif args.curve_length not in args.lengths:
        parser.error(f"--curve-length must be one of --lengths ({','.join(map(str, args.lengths))}), "
                     f"got {args.curve_length}")
    if args.search_seed is None:
        args.search_seed = args.seed + 1000
    if args.search_seed == args.seed:
        parser.error("--search-seed must differ from --seed (the search runs on separate seeds)")
    check_scheduler(parser, args)
    args.out = check_out_dir(parser, args.out)
    note_aliases(methods_text)
    return args


def jobs_for(args) -> list[tuple[str, list]]:
    """The ``(task, lengths)`` jobs: in this process, one per task (every length in one lock-step
    batch); with workers or a cluster, one per task and length, the longest streams first (a batch's
    step costs grow with its rows, so on several cores smaller batches side by side finish sooner)."""
    if args.workers == 1 and args.scheduler is None:
        return [(t, list(args.lengths)) for t in args.tasks]
    return sorted(((t, [n]) for t in args.tasks for n in args.lengths),
                  key=lambda job: -(job[1][0] * PTD_EPISODES[job[0]]))


def _report(progress: Progress, task: str, cells: list) -> None:
    """One progress line per method of a finished job."""
    for cell in cells:
        for r in cell["rows"]:
            fm = "every setting diverged in the search" if r.get("note") else \
                "final MSE " + ("diverged" if r["final_mean"] is None else f"{r['final_mean']:.4f}")
            progress.step(f"{task}{cell['length']} {r['method']}: {fm} ({r['seeds']} seeds)")


@one_line_errors
def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    progress = Progress("ptd_figure", len(args.tasks) * len(args.lengths) * len(args.methods))
    jobs = jobs_for(args)
    workers = args.workers and min(args.workers, len(jobs))     # None: the cluster's at an address
    results = dict(**run_header("experiments.ptd_figure", args.argv, args.seed),
                   rows=[], curves={}, searches={}, learned_beta={},
                   config=dict(tasks=args.tasks, lengths=args.lengths, methods=args.methods, seeds=args.seeds,
                               seed=args.seed, search_seeds=args.search_seeds, search_seed=args.search_seed,
                               episodes=args.episodes, paper_alphas=paper_alphas(args.methods), gamma=1.0,
                               plugins=args.plugin, workers=args.workers, scheduler=args.scheduler,
                               error="mean over the fully observed states of (w . x(s) - v_pi(s))^2"))
    common = dict(methods=args.methods, seeds=args.seeds, seed=args.seed, search_seeds=args.search_seeds,
                  search_seed=args.search_seed, episodes=args.episodes, plugins=plugin_sources(args.plugin))
    found = run_jobs(ptd_figure_job, [dict(task=t, lengths=lengths, **common) for t, lengths in jobs],
                     workers=workers, scheduler=args.scheduler, waiting=plotting.pyplot,   # while the workers compute
                     on_result=lambda i, cells: _report(progress, jobs[i][0], cells))
    done = {(t, cell["length"]): cell for (t, _), cells in zip(jobs, found) for cell in cells}
    for t in args.tasks:
        for n in args.lengths:
            cell = done[(t, n)]
            results["rows"] += cell["rows"]
            results["curves"].setdefault(t, {})[str(n)] = cell["curves"]
            results["searches"].setdefault(t, {})[str(n)] = cell["searches"]
            results["learned_beta"].setdefault(t, {})[str(n)] = cell["learned_beta"]
    results["wall_time_s"] = time.perf_counter() - t0
    js = write_json_atomic(args.out / "results.json", results)
    png = args.out / "ptd_figure.png"
    plot(results, png, args.curve_length)
    print(table(results))
    print(f"wrote {js} and {png} ({results['wall_time_s']:.1f}s)")
    return 0


def table(results: dict) -> str:
    """The rows as a text table: final MSE mean +- s.e. (seeds) per task, length and method."""
    lines = [f"{'task':<9} {'n':>3} {'method':<28} {'final MSE':>22} seeds"]
    for r in results["rows"]:
        val = "all diverged" if r["final_mean"] is None else f"{r['final_mean']:.4f} +- {r['final_se'] or 0:.4f}"
        lines.append(f"{r['task']:<9} {r['length']:>3} {method(r['method']).label:<28} {val:>22} {r['seeds']}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
