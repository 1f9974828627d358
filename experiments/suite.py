"""Methods x tasks x seeds, each method tuned by its own grid search on separate seeds.

For every task and method: a grid search (the learner's declared grid, ``Learner.search``; a learner
that declares none is searched over its step size alpha) on
``--search-seeds`` seeds spawned from ``--search-seed`` picks the setting with the smallest mean area
under the curve (no diverged seed); that setting then runs on ``--seeds`` evaluation seeds spawned
from ``--seed`` (the same episodes for every method of a task). Per-state parameters (PTD's beta,
TD's and ETD's lambda, ETD's interest) are the task's, as in the PTD paper (``NoisyTask.params``).

Reported per task and method: the final error (MSE of ``w . x(s)`` over the task's observed states
after the last episode) and the area under the curve (mean error over episodes), each as mean,
standard error and 95% interval over the seeds that did not diverge; diverged seeds are counted.
Writes ``results.json`` (``rows`` and the curves), ``table.md`` and ``suite.png`` (one panel per task).

Methods are registered learners (``rvf_tabular.learners``) with a step or streams driver, optionally
with settings fixed, ``name:key=value`` (``etd:interest=fixed``: ETD with the task's fixed interest;
``rtd:lam=0.9``). ``--plugin FILE_OR_MODULE`` imports your own learners first; they are searched and
reported like the built-ins. Earlier names (``etd_fixed``, ``rtd_typed``, ``true_online``, ``lstd``)
are accepted and say once what they now mean; ``td_lambda`` is TD(lambda) with one constant lambda,
the PTD paper's state-dependent one is ``td_lambda_sd``.

Tasks are ``name`` or ``name:length`` (``ychain``, ``elevator``, ``random_walk``; ``rvf_ychain`` and
``two_corridors`` have no length), lengths in [2, 1000].
Jobs (``toolkit.jobs.suite_job``), one per (task, method), run in ``--workers`` local processes
(default: the cores this process may use, at most one per job; the longest kinds first: the GRU, then
RTD's forward view), or on a Dask cluster with ``--scheduler`` (``local``: one of ``--workers``
processes on this machine; an address: a running scheduler's workers; docs/cluster.md). Every job
computes the same numbers wherever it runs, so the results do not depend on either.

    python -m experiments.suite --out runs/suite
    python -m experiments.suite --tasks ychain:5,elevator:5 --methods ptd,rtd --seeds 5 --out /tmp/s
    python -m experiments.suite --plugin examples/every_visit_mc.py --methods mc,ptd,rtd --tasks ychain:5 --seeds 3
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from rvf_tabular.learners import method
from rvf_tabular.learners.driver import takes_steps
from rvf_tabular.processes.tasks import make_task, sample_feature_streams
from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.cli import (OneLineParser, add_plugin_argument, check_out_dir, load_plugins,
                                     nonnegative_int, note_aliases, one_line_errors, parse_methods,
                                     plugin_sources, positive_int)
from rvf_tabular.toolkit.cluster import add_scheduler_argument, check_scheduler, run_jobs
from rvf_tabular.toolkit.jobs import parse_task, suite_job
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic, write_text_atomic
from rvf_tabular.toolkit.progress import Progress

DEFAULT_TASKS = ("ychain:10", "elevator:10", "random_walk:19", "rvf_ychain", "two_corridors")
DEFAULT_METHODS = ("ptd", "td_lambda_sd", "etd:interest=variable", "etd:interest=fixed", "td0",
                   "true_online_td_lambda", "lstd_lambda", "ortd", "rtd", "rtd:beta_features=observation_type",
                   "ortd:lam=0.9:view=offline", "rtd:lam=0.9:view=offline", "gru")


def table_markdown(rows) -> str:
    """The rows as a Markdown table (final error and AUC, mean +- s.e. [95% interval], the median final
    error, seeds)."""
    def cell(r, key):
        m, se, ci = r.get(f"{key}_mean"), r.get(f"{key}_se"), r.get(f"{key}_ci95")
        if m is None:
            return "diverged"
        return f"{m:.4f} +- {se or 0:.4f} [{ci[0]:.4f}, {ci[1]:.4f}]" if ci else f"{m:.4f}"
    lines = ["| task | method | final MSE | median final | area under curve | seeds (diverged) | setting |",
             "|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["task"], method(r["method"]).order)):
        hyper = ", ".join(f"{k}={v}" for k, v in (r.get("hyper") or {}).items()) or "-"
        med = "-" if r.get("final_median") is None else f"{r['final_median']:.4f}"
        lines.append(f"| {r['task']} | {r['label']} | {cell(r, 'final')} | {med} | {cell(r, 'auc')} | "
                     f"{r['seeds']} ({r['diverged']}) | {hyper} |")
    return "\n".join(lines) + "\n"


def plot(results: dict, path: Path) -> None:
    """One panel per task: each method's learning curve, mean +- s.e. over the evaluation seeds."""
    plt = plotting.pyplot()
    tasks = results["config"]["tasks"]
    cols = min(2, len(tasks))
    rows_n = int(np.ceil(len(tasks) / cols))
    fig, axes = plt.subplots(rows_n, cols, figsize=(6 * cols, 3.8 * rows_n), squeeze=False)
    for i, t in enumerate(tasks):
        ax = axes[i // cols, i % cols]
        for m in sorted(results["config"]["methods"], key=lambda spec: method(spec).order):
            c = results["curves"].get(t, {}).get(m)
            if c is None or c["mean"] is None:
                continue
            mean, meth = np.asarray(c["mean"], dtype=float), method(m)
            plotting.band(ax, np.arange(mean.size), mean, None if c["se"] is None else np.asarray(c["se"], dtype=float),
                          label=plotting.mathify(meth.label), style=meth.style)
        ax.set(title=f"{t}: mean $\\pm$ s.e. over seeds", xlabel="episode", ylabel="MSE (observed states)", yscale="log")
        plotting.plain_log_labels(ax)
    for k in range(len(tasks), rows_n * cols):
        axes[k // cols, k % cols].axis("off")
    plotting.legend_outside(fig, axes, ncol=4)
    save_figure_atomic(fig, path, dpi=100)
    plt.close(fig)


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="python -m experiments.suite", description=__doc__)
    p.add_argument("--tasks", default=",".join(DEFAULT_TASKS),
                   help=f"comma-separated tasks, name or name:length (default {','.join(DEFAULT_TASKS)})")
    p.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                   help=f"comma-separated methods, name or name:key=value (default {','.join(DEFAULT_METHODS)})")
    add_plugin_argument(p)
    p.add_argument("--seeds", type=positive_int, default=25, help="evaluation seeds (default 25)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="integer seed of the evaluation (default 0)")
    p.add_argument("--search-seeds", type=positive_int, default=10, help="seeds of each search (default 10)")
    p.add_argument("--search-seed", type=nonnegative_int, default=None,
                   help="integer seed of the searches (default --seed + 1000)")
    p.add_argument("--episodes", type=positive_int, default=None, help="episodes per seed (default: each task's)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="local worker processes, alone or as the cluster of --scheduler local (default: the cores "
                        "available, at most one per job; 1 without --scheduler runs every job in this process)")
    add_scheduler_argument(p)
    p.add_argument("--out", type=Path, default=Path("runs/suite"), help="output folder (default runs/suite)")
    return p


def parse_args(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    args.tasks = list(dict.fromkeys(t.strip() for t in args.tasks.split(",") if t.strip()))
    try:
        for t in args.tasks:
            parse_task(t)
    except ValueError as exc:
        parser.error(f"--tasks: {exc}")
    if not args.tasks:
        parser.error("--tasks must name at least one task")
    load_plugins(parser, args.plugin)
    methods_text, args.methods = args.methods, parse_methods(parser, args.methods)
    if args.search_seed is None:
        args.search_seed = args.seed + 1000
    if args.search_seed == args.seed:
        parser.error("--search-seed must differ from --seed (the search runs on separate seeds)")
    check_scheduler(parser, args)
    args.out = check_out_dir(parser, args.out)
    note_aliases(methods_text)
    return args


def longest_first(jobs):
    """The jobs in the order a pool should start them: methods with no step path (the GRU:
    backpropagation through every episode), then those whose settings take a whole-episode kernel on
    a task (RTD's forward view), then the rest, each kind in its given order."""
    probe = sample_feature_streams(make_task("ychain", 2), seed=0, seeds=1, episodes=1)

    def kind(job):
        m = method(job[1])
        if m.learner.stream is None:
            return 0
        return 2 if takes_steps(m.learner, probe, m.fixed) else 1
    return sorted(jobs, key=kind)


@one_line_errors
def main(argv=None) -> int:
    args = parse_args(argv)
    jobs = [(t, m) for t in args.tasks for m in args.methods]
    common = dict(seeds=args.seeds, seed=args.seed, search_seeds=args.search_seeds, search_seed=args.search_seed,
                  episodes=args.episodes, plugins=plugin_sources(args.plugin))
    progress = Progress("suite", len(jobs))
    workers = args.workers and min(args.workers, len(jobs))    # None: the cluster's at an address
    order = longest_first(jobs)
    found = run_jobs(suite_job, [dict(task=t, spec=m, **common) for t, m in order], workers=workers,
                     scheduler=args.scheduler, on_result=lambda i, r: _report(progress, r))
    by_key = dict(zip(order, found))
    done = [by_key[j] for j in jobs]
    rows = [r["row"] for r in done]
    results = dict(**run_header("experiments.suite", args.argv, args.seed),
                   rows=rows, curves={}, searches={}, wall_time_s=progress.elapsed,
                   config=dict(tasks=args.tasks, methods=args.methods, seeds=args.seeds, seed=args.seed,
                               search_seeds=args.search_seeds, search_seed=args.search_seed,
                               episodes=args.episodes, scheduler=args.scheduler, workers=workers, plugins=args.plugin,
                               criterion="search: smallest mean area under the curve, no diverged seed"))
    for r in done:
        results["curves"].setdefault(r["row"]["task"], {})[r["row"]["method"]] = r["curve"]
        results["searches"].setdefault(r["row"]["task"], {})[r["row"]["method"]] = r["search"]
    js = write_json_atomic(args.out / "results.json", results)
    md = args.out / "table.md"
    write_text_atomic(md, table_markdown(rows))
    png = args.out / "suite.png"
    plot(results, png)
    print(table_markdown(rows))
    print(f"wrote {js}, {md} and {png} ({progress.elapsed:.1f}s)")
    return 0


def _report(progress, r):
    row = r["row"]
    fm = "diverged" if row.get("final_mean") is None else f"final {row['final_mean']:.4f}"
    progress.step(f"{row['task']} {row['method']}: {fm} ({r['seconds']:.1f}s)")


if __name__ == "__main__":
    sys.exit(main())
