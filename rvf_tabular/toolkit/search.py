"""Searching a method's grid on separate seeds, every setting of a batch in one lock-step run.

A grid ``{name: values}`` gives its points in product order (``grid_points``). Points that differ only
in the learner's per-row settings (``Learner.stream_hyper`` and its per-state parameters) run as one
batch, one row per (point, seed) (``lock_step_batches``, ``row_settings``); any other setting (a
string, a network size) takes one batch per value. The best point has the smallest score among the
points with no diverged seed (``best_point``). ``search_tasks`` does this for a method on tasks with
noisy observations (the suite's and ptd_figure's search), by the mean area under the error curve.
"""
from __future__ import annotations

import itertools

import numpy as np

from ..evaluate import run_task_batch
from ..learners import Learner, method
from ..processes.tasks import sample_feature_streams

__all__ = ["grid_points", "lock_step_batches", "row_settings", "best_point", "search_task", "search_tasks",
           "SEARCH_CRITERION"]

SEARCH_CRITERION = "mean area under the curve"


def grid_points(grid: dict) -> list[dict]:
    """Every combination of a ``{name: values}`` grid in product order (the first name outermost), as a
    list of dicts (``[{}]`` for an empty grid)."""
    keys = list(grid)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]


def _per_row(learner: Learner) -> set:
    return set(learner.stream_hyper) | set(learner.per_state)


def lock_step_batches(learner: Learner, points: list[dict]) -> list[list[int]]:
    """The indices of ``points`` grouped into lock-step batches: points that agree on every setting the
    learner cannot take per row share a batch; batches in order of their first point."""
    rows = _per_row(learner)
    groups: dict = {}
    for i, p in enumerate(points):
        key = tuple((k, repr(v)) for k, v in p.items() if k not in rows)
        groups.setdefault(key, []).append(i)
    return list(groups.values())


def row_settings(learner: Learner, points: list[dict], seeds: int) -> dict:
    """The settings of one batch of ``points`` whose rows are ``p * seeds + i`` (point ``p``, seed ``i``):
    each per-row setting as a ``(len(points) * seeds,)`` float array (``(..., 1)``, one constant per row,
    for a per-state one), every other setting as the points' common value."""
    rows = _per_row(learner)
    out = {}
    for k in points[0]:
        if k not in rows:
            out[k] = points[0][k]
            continue
        vals = np.repeat(np.asarray([p[k] for p in points], dtype=np.float64), seeds)
        out[k] = vals[:, None] if k in learner.per_state else vals
    return out


def best_point(scores) -> int | None:
    """The index of the smallest score that is not None (None where every point diverged)."""
    valid = [i for i, s in enumerate(scores) if s is not None]
    return min(valid, key=lambda i: scores[i]) if valid else None


def search_task(spec: str, task, *, seed: int, seeds: int, episodes: int | None = None, grid: dict | None = None) -> dict:
    """``search_tasks`` on one task."""
    return search_tasks(spec, {None: task}, seed=seed, seeds=seeds, episodes=episodes, grid=grid)[None]


def search_tasks(spec: str, tasks: dict, *, seed: int, seeds: int, episodes: int | None = None,
                 grid: dict | None = None) -> dict:
    """Grid search of the method spec ``spec`` on tasks (``{key: NoisyTask}``, e.g. a chain at several
    lengths), on ``seeds`` seeds spawned from ``seed`` (keep it apart from the evaluation seed), over its
    grid (``Method.grid``, less the settings the spec fixes; or ``grid``). Each lock-step batch runs
    over every task, setting and seed at once (``evaluate.run_task_batch``, learner row ``p * seeds + i``
    reading seed ``i``'s streams in place); the results are those of a search on each task alone.
    Returns ``{key: {method, seed, seeds, criterion, best, settings}}``, ``best`` the setting with the
    smallest mean area under the curve among those with no diverged seed."""
    m = method(spec)
    points = grid_points(m.grid() if grid is None else grid)
    streams = {k: sample_feature_streams(t, seed=seed, seeds=seeds, episodes=episodes) for k, t in tasks.items()}
    scores = {k: [None] * len(points) for k in tasks}
    for idx in lock_step_batches(m.learner, points):
        hyper = row_settings(m.learner, [points[i] for i in idx], seeds)
        rows = np.tile(np.arange(seeds), len(idx)) if len(idx) > 1 else None   # each point reads the seeds' streams
        items = [(tasks[k], streams[k], hyper) for k in tasks]
        for k, (out, err) in zip(tasks, run_task_batch(items, spec, rows=rows, on_divergence="mark")):
            err = err.reshape(len(idx), seeds, -1)
            div = out.diverged_at.reshape(len(idx), seeds)
            for j, i in enumerate(idx):
                ok = not (div[j] >= 0).any()
                scores[k][i] = dict(setting=points[i], auc=float(err[j, :, 1:].mean()) if ok else None,
                                    final=float(err[j, :, -1].mean()) if ok else None,
                                    diverged=int((div[j] >= 0).sum()))
    res = {}
    for k in tasks:
        b = best_point([s["auc"] for s in scores[k]])
        res[k] = dict(method=spec, seed=seed, seeds=seeds, criterion=SEARCH_CRITERION,
                      best=None if b is None else scores[k][b], settings=scores[k])
    return res
