"""The jobs of the suite and of ptd_figure: importable functions of plain arguments.

``suite_job`` is one (task, method) of ``experiments.suite``; ``ptd_figure_job`` one task at some
chain lengths of ``experiments.ptd_figure``. They are what ``toolkit.cluster.run_jobs`` sends to a
worker (this process, a local process or a Dask worker), so they live in the library, take only
numbers, strings and lists, and return plain dicts and lists. Each is a pure function of its
arguments: its seeds are arguments, it reads no file and no state another job could change (the
per-process task objects below only cache sampled streams, which they hand out as copies), and it
writes nothing. A job computed twice, or on another machine with the same package versions, gives
the same numbers bit for bit.
"""
from __future__ import annotations

import functools
import time

import numpy as np

from ..evaluate import run_task, run_task_batch
from ..learners import load_plugin, method
from ..processes.tasks import MAX_LENGTH, PTD_LENGTHS, TASKS, make_task, sample_feature_streams
from .search import search_task, search_tasks
from .summary import learned_beta_summary, summarize

__all__ = ["parse_task", "task_of", "suite_job", "PTD_FIGURE_PROTOCOL", "paper_alpha", "paper_alphas", "paper_runs",
           "searched_runs", "ptd_figure_cell", "ptd_figure_job", "load_plugins"]

PTD_FIGURE_PROTOCOL = "ptd_figure"
PTD_TASK_NAMES = ("ychain", "elevator")


def load_plugins(plugins) -> None:
    """Import each ``--plugin`` (a worker process starts without them; loading one twice is a no-op)."""
    for p in plugins or ():
        load_plugin(p)


# ------------------------------------------------------------------------------------------- suite
def parse_task(text: str) -> tuple[str, int | None]:
    """``"name"`` or ``"name:length"`` -> ``(name, length)``; ValueError naming the allowed tasks."""
    name, sep, length = text.partition(":")
    if name not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)} (optionally name:length), got {text!r}")
    if length == "" and not sep:
        return name, None
    if name in ("rvf_ychain", "two_corridors"):
        raise ValueError(f"task {name} has no length, got {text!r}")
    if not length.isdigit() or not 2 <= int(length) <= MAX_LENGTH:
        raise ValueError(f"task length must be an integer in [2, {MAX_LENGTH}], got {text!r}")
    return name, int(length)


@functools.lru_cache(maxsize=None)
def task_of(task_text: str):
    """One task object per task text in a process, so that every job of a task shares its sampled
    streams (``tasks.sample_feature_streams`` keeps the last few per task object, as copies)."""
    return make_task(*parse_task(task_text))


def suite_job(task: str, spec: str, seeds: int, seed: int, search_seeds: int, search_seed: int,
              episodes: int | None = None, plugins=()) -> dict:
    """One (task, method) of the suite: the grid search on ``search_seeds`` seeds spawned from
    ``search_seed``, then the best setting on ``seeds`` seeds spawned from ``seed``. Returns
    ``{row, curve, search, seconds}`` (plain; ``seconds`` is the one number that is not a pure
    function of the arguments)."""
    load_plugins(plugins)
    t0 = time.perf_counter()
    task_obj = task_of(task)
    found = search_task(spec, task_obj, seed=search_seed, seeds=search_seeds, episodes=episodes)
    row = dict(task=task, task_name=task_obj.name, method=spec, label=method(spec).label)
    if found["best"] is None:
        row.update(seeds=0, diverged=seeds, final_mean=None, note="every searched setting diverged")
        return dict(row=row, curve=None, search=found, seconds=time.perf_counter() - t0)
    hyper = dict(found["best"]["setting"])
    streams = sample_feature_streams(task_obj, seed=seed, seeds=seeds, episodes=episodes)
    out, err = run_task(task_obj, spec, streams, hyper, on_divergence="mark")
    s = summarize(err, out.diverged_at)
    curve = dict(mean=s.pop("curve_mean"), se=s.pop("curve_se"))
    row.update(s, hyper=hyper)
    return dict(row=row, curve=curve, search=found, seconds=time.perf_counter() - t0)


# -------------------------------------------------------------------------------------- ptd_figure
def paper_alpha(task: str, spec: str, length: int) -> float | None:
    """The PTD paper's learning rate of a method on ``task`` (its ``ptd_figure`` protocol gives one per
    length 5, 10, 15, 20, 25; for another length, that of the nearest), or None: the method is searched."""
    given = method(spec).protocol(PTD_FIGURE_PROTOCOL).given
    if not given or task not in given.get("alpha", {}):
        return None
    i = int(np.argmin([abs(length - n) for n in PTD_LENGTHS]))
    return given["alpha"][task][i]


def paper_alphas(specs, tasks=PTD_TASK_NAMES) -> dict:
    """``{task: {spec: rates per length}}`` of the methods that run at the PTD paper's rates."""
    return {t: {m: method(m).protocol(PTD_FIGURE_PROTOCOL).given["alpha"][t] for m in specs
                if paper_alpha(t, m, PTD_LENGTHS[0]) is not None} for t in tasks}


def paper_runs(task_name: str, tasks: dict, streams: dict, methods) -> dict:
    """The methods run at the paper's rates, at every length of ``tasks`` (``{length: task}``, their
    ``streams``), as one lock-step batch (``evaluate.run_task_batch``: the lengths' streams stacked, the
    linear-trace methods together). Returns ``{(length, method): (out, err)}``; every number is that
    of a run per length and method (rows are independent)."""
    lengths = list(tasks)
    keys = [(n, m) for m in methods if paper_alpha(task_name, m, lengths[0]) is not None for n in lengths]
    items = [(tasks[n], streams[n], dict(method(m).fixed, alpha=paper_alpha(task_name, m, n))) for n, m in keys]
    return dict(zip(keys, run_task_batch(items, [m for _, m in keys])))


def searched_runs(task_name: str, tasks: dict, streams: dict, methods, found: dict) -> dict:
    """The searched methods at the setting each length's search chose (``found[length][method]``), the
    lengths whose choices agree but for the per-row rates (``Learner.stream_hyper``) as one lock-step
    batch (``evaluate.run_task_batch``, as ``paper_runs``). Returns ``{(length, method): (out, err)}``;
    every number is that of ``run_task`` per length and method (rows are independent)."""
    runs = {}
    for m in methods:
        if paper_alpha(task_name, m, next(iter(tasks))) is not None:
            continue
        rates, groups = method(m).learner.stream_hyper, {}
        for n in tasks:
            best = found[n][m]["best"]
            if best is not None:
                key = repr(sorted((k, v) for k, v in best["setting"].items() if k not in rates))
                groups.setdefault(key, []).append(n)
        for lengths in groups.values():
            items = [(tasks[n], streams[n], dict(found[n][m]["best"]["setting"])) for n in lengths]
            runs.update(zip([(n, m) for n in lengths], run_task_batch(items, m)))
    return runs


def ptd_figure_cell(task_name: str, length: int, methods, task, streams, paper: dict, found: dict) -> dict:
    """One task and length: every method on the same seeds (common random numbers), from the runs
    already done (``paper``, by ``(length, method)``: at the paper's rates, ``paper_runs``, and at the
    searched settings, ``searched_runs``; a method missing there runs here) and the searches (``found``,
    by method). Returns ``{length, rows, curves, searches, learned_beta}``."""
    rows, curves, searches, betas = [], {}, {}, {}
    for m in methods:
        if paper_alpha(task_name, m, length) is not None:
            hyper = dict(alpha=paper_alpha(task_name, m, length))
        else:
            searches[m] = found[m]
            if found[m]["best"] is None:
                rows.append(dict(task=task_name, length=length, method=m, final_mean=None, final_se=None,
                                 seeds=0, note="every searched setting diverged"))
                continue
            hyper = dict(found[m]["best"]["setting"])
        if (length, m) in paper:
            out, err = paper[(length, m)]
        else:
            out, err = run_task(task, m, streams, hyper, on_divergence="mark")
        s = summarize(err, out.diverged_at)
        rows.append(dict(task=task_name, length=length, method=m, final_mean=s["final_mean"], final_se=s["final_se"],
                         seeds=s["seeds"], diverged=s["diverged"], final_median=s["final_median"],
                         auc_mean=s["auc_mean"], auc_se=s["auc_se"], hyper=hyper))
        curves[m] = dict(mean=s["curve_mean"], se=s["curve_se"])
        if "beta" in out.extras and "omega" in out.extras:    # a learned emphasis: what it became
            betas[m] = learned_beta_summary(task, streams, out)
    return dict(length=length, rows=rows, curves=curves, searches=searches, learned_beta=betas)


def ptd_figure_job(task: str, lengths, methods, seeds: int, seed: int, search_seeds: int, search_seed: int,
                   episodes: int | None = None, plugins=()) -> list[dict]:
    """One task of ptd_figure at ``lengths``: the paper-rate runs as one batch (``paper_runs``), each
    search as one batch over the lengths (``search_tasks``), the searched methods' runs batched over
    the lengths that chose alike (``searched_runs``), then ``ptd_figure_cell`` per length.
    Returns one cell per length, in order; the numbers do not depend on which lengths run together."""
    load_plugins(plugins)
    lengths, methods = [int(n) for n in lengths], list(methods)
    tasks = {n: make_task(task, n) for n in lengths}
    streams = {n: sample_feature_streams(tasks[n], seed=seed, seeds=seeds, episodes=episodes) for n in lengths}
    paper = paper_runs(task, tasks, streams, methods)
    found = {n: {} for n in lengths}
    for m in methods:
        if paper_alpha(task, m, lengths[0]) is None:
            for n, f in search_tasks(m, tasks, seed=search_seed, seeds=search_seeds, episodes=episodes).items():
                found[n][m] = f
    runs = {**paper, **searched_runs(task, tasks, streams, methods, found)}
    return [ptd_figure_cell(task, n, methods, tasks[n], streams[n], runs, found[n]) for n in lengths]
