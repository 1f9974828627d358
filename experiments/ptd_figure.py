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

Writes ``results.json`` (``rows``: one per task, length and method with the final error's mean and
standard error over seeds; the curves; the searches; RTD's learned beta) and ``ptd_figure.png``.

    python -m experiments.ptd_figure --out runs/ptd_figure
    python -m experiments.ptd_figure --lengths 10 --seeds 5 --out /tmp/quick
"""
from __future__ import annotations

import sys
import time
from concurrent.futures import as_completed
from pathlib import Path

import numpy as np

from rvf_tabular.evaluate import run_task, run_task_batch
from rvf_tabular.learners import load_plugin, method
from rvf_tabular.processes.tasks import MAX_LENGTH, PTD_LENGTHS, make_task, sample_feature_streams
from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.cli import (OneLineParser, add_plugin_argument, check_out_dir, load_plugins, nonnegative_int,
                                     note_aliases, parse_methods, positive_int)
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic
from rvf_tabular.toolkit.pool import available_cores, worker_pool
from rvf_tabular.toolkit.progress import Progress
from rvf_tabular.toolkit.search import search_task, search_tasks
from rvf_tabular.toolkit.summary import error_curves, learned_beta_summary, summarize

ALL_METHODS = ("ptd", "td_lambda_sd", "etd:interest=variable", "etd:interest=fixed", "ortd", "rtd",
               "rtd:beta_features=observation_type", "ortd:lam=0.9:view=offline", "rtd:lam=0.9:view=offline", "gru")
TASK_NAMES = ("ychain", "elevator")
PTD_EPISODES = {"ychain": 100, "elevator": 200}   # the episodes per seed, for the order of the jobs
PROTOCOL = "ptd_figure"


def paper_alpha(task: str, spec: str, length: int) -> float | None:
    """The PTD paper's learning rate of a method on ``task`` (its ``ptd_figure`` protocol gives one per
    length 5, 10, 15, 20, 25; for another length, that of the nearest), or None: the method is searched."""
    given = method(spec).protocol(PROTOCOL).given
    if not given or task not in given.get("alpha", {}):
        return None
    i = int(np.argmin([abs(length - n) for n in PTD_LENGTHS]))
    return given["alpha"][task][i]


def paper_runs(task_name: str, lengths, methods, args) -> dict:
    """The methods run at the paper's rates, at every length, as one lock-step batch
    (``evaluate.run_task_batch``: the lengths' streams stacked, the linear-trace methods together).
    Returns ``{(length, method): (task, streams, out, err)}``; every number is that of a run per
    length and method (rows are independent)."""
    tasks = {n: make_task(task_name, n) for n in lengths}
    streams = {n: sample_feature_streams(tasks[n], seed=args.seed, seeds=args.seeds, episodes=args.episodes)
               for n in lengths}
    keys = [(n, m) for m in methods if paper_alpha(task_name, m, lengths[0]) is not None for n in lengths]
    items = [(tasks[n], streams[n], dict(method(m).fixed, alpha=paper_alpha(task_name, m, n))) for n, m in keys]
    done = {}
    for (n, m), (t, st, _), (out, err) in zip(keys, items, run_task_batch(items, [m for _, m in keys])):
        done[(n, m)] = (t, st, out, err)
    return done, tasks, streams


def run_cell(task_name: str, length: int, methods, args, progress: Progress | None, paper=None, task=None,
             streams=None, found_searches=None) -> tuple[list, dict, dict, dict]:
    """One task and length: every method on the same ``args.seeds`` seeds (common random numbers);
    ``paper``: the runs at the paper's rates already done (``paper_runs``); ``found_searches``: the
    searches already done (``search_tasks``, every length at once)."""
    found_searches = {} if found_searches is None else found_searches
    task = make_task(task_name, length) if task is None else task
    if streams is None:
        streams = sample_feature_streams(task, seed=args.seed, seeds=args.seeds, episodes=args.episodes)
    paper = {} if paper is None else paper
    rows, curves, searches, betas = [], {}, {}, {}
    for m in methods:
        if paper_alpha(task_name, m, length) is not None:
            hyper = dict(alpha=paper_alpha(task_name, m, length))
        else:
            found = found_searches[m] if m in found_searches else \
                search_task(m, task, seed=args.search_seed, seeds=args.search_seeds, episodes=args.episodes)
            searches[m] = found
            if found["best"] is None:
                rows.append(dict(task=task_name, length=length, method=m, final_mean=None, final_se=None,
                                 seeds=0, note="every searched setting diverged"))
                if progress is not None:
                    progress.step(f"{task.name} {m}: every setting diverged in the search")
                continue
            hyper = dict(found["best"]["setting"])
        if (length, m) in paper:
            out, err = paper[(length, m)][2:]
        else:
            out = run_task(task, m, streams, hyper, on_divergence="mark")[0]
            err = error_curves(task, out)
        s = summarize(err, out.diverged_at)
        rows.append(dict(task=task_name, length=length, method=m, final_mean=s["final_mean"], final_se=s["final_se"],
                         seeds=s["seeds"], diverged=s["diverged"], final_median=s["final_median"], auc_mean=s["auc_mean"], auc_se=s["auc_se"],
                         hyper=hyper))
        curves[m] = dict(mean=s["curve_mean"], se=s["curve_se"])
        if "beta" in out.extras and "omega" in out.extras:    # a learned emphasis: what it became
            betas[m] = learned_beta_summary(task, streams, out)
        fm = "diverged" if s["final_mean"] is None else f"{s['final_mean']:.4f}"
        if progress is not None:
            progress.step(f"{task.name} {m}: final MSE {fm} ({s['seeds']} seeds)")
    return rows, curves, searches, betas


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


def paper_alphas(specs, tasks=TASK_NAMES) -> dict:
    """``{task: {spec: rates per length}}`` of the methods that run at the PTD paper's rates."""
    return {t: {m: method(m).protocol(PROTOCOL).given["alpha"][t] for m in specs
                if paper_alpha(t, m, PTD_LENGTHS[0]) is not None} for t in tasks}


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
                   help="worker processes, one (task, length) job each at a time (default: the cores available, "
                        "at most one per job; 1: every length of a task in one batch in this process)")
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
    if args.workers is None:
        args.workers = available_cores()
    args.out = check_out_dir(parser, args.out)
    note_aliases(methods_text)
    return args


def run_lengths(task_name: str, lengths, args, progress: Progress | None = None) -> dict:
    """One task at ``lengths``: the paper-rate runs as one batch (``paper_runs``), each search as one
    batch over the lengths (``search_tasks``), then ``run_cell`` per length. Returns ``{length:
    (rows, curves, searches, betas)}``; the numbers do not depend on which lengths run together."""
    for source in args.plugin:   # a worker process starts without the plugins
        load_plugin(source)
    paper, tasks, streams = paper_runs(task_name, lengths, args.methods, args)
    found = {}
    for m in args.methods:
        if paper_alpha(task_name, m, lengths[0]) is None:
            for n, f in search_tasks(m, tasks, seed=args.search_seed, seeds=args.search_seeds,
                                     episodes=args.episodes).items():
                found.setdefault(n, {})[m] = f
    return {n: run_cell(task_name, n, args.methods, args, progress, paper, tasks[n], streams[n], found.get(n))
            for n in lengths}


def jobs_for(args) -> list[tuple[str, list]]:
    """The ``(task, lengths)`` jobs: in one process, one per task (every length in one lock-step
    batch); with workers, one per task and length, the longest streams first (a batch's step costs
    grow with its rows, so on several cores smaller batches side by side finish sooner)."""
    if args.workers == 1:
        return [(t, list(args.lengths)) for t in args.tasks]
    return sorted(((t, [n]) for t in args.tasks for n in args.lengths),
                  key=lambda job: -(job[1][0] * PTD_EPISODES[job[0]]))


def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    progress = Progress("ptd_figure", len(args.tasks) * len(args.lengths) * len(args.methods))
    results = dict(**run_header("experiments.ptd_figure", args.argv, args.seed),
                   rows=[], curves={}, searches={}, learned_beta={},
                   config=dict(tasks=args.tasks, lengths=args.lengths, methods=args.methods, seeds=args.seeds,
                               seed=args.seed, search_seeds=args.search_seeds, search_seed=args.search_seed,
                               episodes=args.episodes, paper_alphas=paper_alphas(args.methods), gamma=1.0, plugins=args.plugin,
                               workers=args.workers,
                               error="mean over the fully observed states of (w . x(s) - v_pi(s))^2"))
    jobs = jobs_for(args)
    done = {}
    if args.workers == 1:
        for t, lengths in jobs:
            done.update({(t, n): cell for n, cell in run_lengths(t, lengths, args, progress).items()})
    else:
        with worker_pool(min(args.workers, len(jobs))) as pool:
            futures = {pool.submit(run_lengths, t, lengths, args): t for t, lengths in jobs}
            plotting.pyplot()   # while the workers compute
            for fut in as_completed(futures):
                for n, cell in fut.result().items():
                    done[(futures[fut], n)] = cell
                    for r in cell[0]:
                        fm = "diverged" if r["final_mean"] is None else f"{r['final_mean']:.4f}"
                        progress.step(f"{futures[fut]}{n} {r['method']}: final MSE {fm} ({r['seeds']} seeds)")
    for t in args.tasks:
        for n in args.lengths:
            rows, curves, searches, betas = done[(t, n)]
            results["rows"] += rows
            results["curves"].setdefault(t, {})[str(n)] = curves
            results["searches"].setdefault(t, {})[str(n)] = searches
            results["learned_beta"].setdefault(t, {})[str(n)] = betas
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
