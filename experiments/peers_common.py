"""Shared pieces of ``experiments.ptd_figure`` and ``experiments.suite``: methods on a ``NoisyTask``
by their registry spec (``rvf_tabular.learners``, run by ``rvf_tabular.evaluate.run_task``), the
``--methods`` / ``--plugin`` front end, summaries over seeds, a grid search on separate seeds (each
learner's declared grid), the output-folder check and progress lines."""
from __future__ import annotations

import itertools
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor
import time
from pathlib import Path

import numpy as np

from rvf_tabular.core import stats
from rvf_tabular.toolkit.cli import add_plugin_argument, check_out_dir, load_plugins, parse_names
from rvf_tabular.evaluate import run_task, run_task_batch
from rvf_tabular.learners import (ALIASES, LEARNERS, get_learner, learner_names, method_key, method_label,
                                           parse_method, resolve_alias, search_grid)
from rvf_tabular.toolkit.output import write_bytes_atomic
from rvf_tabular.core.rvf import sigmoid
from rvf_tabular.processes.tasks import NoisyTask, sample_feature_streams

__all__ = ["run_method", "error_curves", "summarize", "grid", "search", "check_out_dir", "write_text_atomic",
           "Progress", "learned_beta_summary", "parse_methods", "search_tasks", "load_plugins", "add_plugin_argument", "label",
           "available_cores", "worker_pool", "note_aliases"]


def parse_methods(parser, text: str, *, context: str = "tasks") -> list[str]:
    """``--methods``: comma-separated specs ``name[:key=value...]`` of learners that run on streams of
    per-visit features (call it after ``load_plugins``, so a plugin's names are allowed). Returns the
    canonical specs (``learners.method_key``) in the given order; ``note_aliases`` then says what
    earlier names now mean.

    An empty name (``td0,,rtd``), an unknown name, a name without a step or streams driver, a bad
    setting, or a method given twice is ``parser.error`` (one line, exit 2) before anything runs.
    Twice means the same canonical spec: an earlier name and its current spec (``etd_fixed`` and
    ``etd:interest=fixed``), or the same settings in another order or spelling (``rtd:lam=0.9:view=offline``
    and ``rtd:view=offline:lam=0.90``).
    """
    allowed = learner_names("task")
    items = [t.strip() for t in str(text).split(",")]
    canonical, by_content = {}, {}
    for t in items:
        if not t or t in canonical:
            continue                                   # empty or repeated: parse_names says so below
        spec = ALIASES[t][0] if t in ALIASES else t    # the note waits until the whole list is good
        name = spec.split(":")[0]
        if name not in allowed:
            if name in LEARNERS:
                parser.error(f"argument --methods: {name!r} has no step or streams driver, so it cannot run "
                             f"on these tasks; methods here: {','.join(allowed)}")
            parser.error(f"argument --methods: expected methods from {','.join(allowed)} (optionally "
                         f"name:key=value), got {t!r}")
        try:
            name, fixed = parse_method(spec)
        except ValueError as exc:
            parser.error(f"argument --methods: {exc}")
        key = method_key(name, fixed)
        # the same settings in another order are the same method: map both to the first one's spec
        content = method_key(name, dict(sorted(fixed.items())))
        canonical[t] = by_content.setdefault(content, key)
    return parse_names(parser, "--methods", text, list(allowed) + list(canonical.values()), canonical, "methods")


def note_aliases(text: str, *, context: str = "tasks") -> None:
    """Say once, on stderr, what each earlier name in ``--methods`` now means (``learners.resolve_alias``);
    call it when every argument has been checked, so that a bad argument is the only line."""
    for t in str(text).split(","):
        resolve_alias(t.strip(), context=context)


def label(spec: str) -> str:
    """The plain-text label of a method spec (``learners.method_label``)."""
    return method_label(spec)


def run_method(method: str, task: NoisyTask, streams, hyper: dict):
    """Run the method spec ``method`` on ``streams`` of ``task`` with ``hyper`` (scalars or ``(B,)``
    arrays), marking diverged rows (``rvf_tabular.evaluate.run_task``); returns the ``LearnerOutput``."""
    return run_task(task, method, streams, hyper, on_divergence="mark")[0]


def error_curves(task: NoisyTask, out) -> np.ndarray:
    """``(B, E + 1)`` the task's error (MSE over its observed states) before and after each episode;
    for the GRU, of its mean prediction along evaluation episodes (``gru.gru_stream``)."""
    if "observed_error" in out.extras:
        return out.extras["observed_error"]
    return task.error(out.weights)


def summarize(err: np.ndarray, diverged_at: np.ndarray) -> dict:
    """Mean and standard error over the seeds that did not diverge, of the final error and of the area
    under the curve (mean error over episodes 1..E), with a 95% Student-t interval; diverged seeds are
    counted, never averaged. Statistics from ``rvf_tabular.core.stats`` (Student-t interval)."""
    ok = diverged_at < 0
    n = int(ok.sum())
    res = dict(seeds=n, diverged=int((~ok).sum()))
    for key, vals in (("final", err[ok, -1]), ("auc", err[ok, 1:].mean(axis=1))):
        s = stats.summary(vals)
        res[f"{key}_mean"], res[f"{key}_se"] = s["mean"], s["se"]
        ci = stats.confidence_interval(vals) if n > 1 else None
        res[f"{key}_ci95"] = None if ci is None else list(ci)
    res["final_median"] = float(np.median(err[ok, -1])) if n else None
    res["final_max"] = float(np.max(err[ok, -1])) if n else None
    res["curve_mean"], res["curve_se"] = stats.mean_and_se(err[ok]) if n else (None, None)
    return res


def grid(spec: dict) -> list[dict]:
    """Every combination of a ``{name: values}`` grid, as a list of dicts (``[{}]`` for an empty grid)."""
    keys = list(spec)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(spec[k] for k in keys))]


def search(method: str, task: NoisyTask, *, seed: int, seeds: int, episodes: int | None = None,
           grid_spec: dict | None = None) -> dict:
    """Grid search for the method spec ``method`` on ``seeds`` seeds spawned from ``seed`` (keep it
    apart from the evaluation seed), over the learner's declared grid (``learners.search_grid``)
    less the settings the spec fixes: every setting runs in one batch (settings x seeds rows); the
    best setting has the smallest mean area under the curve among those with no diverged seed."""
    return search_tasks(method, {None: task}, seed=seed, seeds=seeds, episodes=episodes, grid_spec=grid_spec)[None]


def search_tasks(method: str, tasks: dict, *, seed: int, seeds: int, episodes: int | None = None,
                 grid_spec: dict | None = None) -> dict:
    """``search`` on several tasks at once (``{key: task}``, e.g. a chain at several lengths): each
    string-valued choice of the grid is one lock-step batch over every task, setting and seed
    (``evaluate.run_task_batch``); the results are those of ``search`` on each task alone."""
    name, fixed = parse_method(method)
    learner = get_learner(name)
    spec = {k: v for k, v in search_grid(learner).items() if k not in fixed} if grid_spec is None else grid_spec
    settings = grid(spec)
    streams = {k: sample_feature_streams(t, seed=seed, seeds=seeds, episodes=episodes) for k, t in tasks.items()}
    H = len(settings)
    by_kind = {}
    for i, s in enumerate(settings):  # string-valued choices (bootstrap) need one call each
        kind = tuple((k, v) for k, v in s.items() if isinstance(v, str))
        by_kind.setdefault(kind, []).append(i)
    scores = {k: [None] * H for k in tasks}
    for kind, idx in by_kind.items():
        hyper = dict(kind)
        for k in settings[idx[0]]:
            if k not in hyper:
                vals = np.repeat([settings[i][k] for i in idx], seeds)
                hyper[k] = vals[:, None] if k in learner.per_state else vals  # a per-row constant
        subs = {k: (st.select(np.tile(np.arange(seeds), len(idx))) if len(idx) > 1 else st)
                for k, st in streams.items()}
        items = [(tasks[k], subs[k], hyper) for k in tasks]
        for k, (out, err) in zip(tasks, run_task_batch(items, method, on_divergence="mark")):
            err = err.reshape(len(idx), seeds, -1)
            div = out.diverged_at.reshape(len(idx), seeds)
            for j, i in enumerate(idx):
                ok = not (div[j] >= 0).any()
                scores[k][i] = dict(setting=settings[i], auc=float(err[j, :, 1:].mean()) if ok else None,
                                    final=float(err[j, :, -1].mean()) if ok else None,
                                    diverged=int((div[j] >= 0).sum()))
    res = {}
    for k in tasks:
        valid = [s for s in scores[k] if s["auc"] is not None]
        best = min(valid, key=lambda s: s["auc"]) if valid else None
        res[k] = dict(method=method, seed=seed, seeds=seeds, criterion="mean area under the curve", best=best,
                      settings=scores[k])
    return res


def learned_beta_summary(task: NoisyTask, streams, out) -> dict:
    """What RTD learned: mean beta on visits of fully observed states (not at an episode start, where
    beta := 1) and of noisy states, per seed averaged over the last 10% of the steps (seeds that
    diverged left out)."""
    ok = out.diverged_at < 0
    beta = out.extras["beta"][ok]
    streams = streams.select(np.flatnonzero(ok))
    B, K = beta.shape
    late = np.zeros_like(streams.valid)
    for b in range(B):  # the last tenth of each seed's valid steps
        kb = int(streams.valid[b].sum())
        late[b, kb - max(1, kb // 10): kb] = True
    noisy = np.append(task.noisy, False)[streams.states]
    base = streams.valid & late & ~streams.first
    res = {}
    for name, mask in (("fully_observed", base & ~noisy), ("noisy", base & noisy)):
        per_seed = np.array([beta[b][mask[b]].mean() if mask[b].any() else np.nan for b in range(B)])
        per_seed = per_seed[np.isfinite(per_seed)]
        s = stats.summary(per_seed)
        res[name] = dict(mean=s["mean"], se=s["se"])
    om = out.extras["omega"][ok, -1]
    res["sigmoid_omega"] = sigmoid(om).mean(axis=0)  # sigmoid(omega_d) per beta feature, mean over seeds
    return res


def available_cores() -> int:
    """The number of cores this process may run on (the default number of worker processes)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:   # not Linux
        return max(1, os.cpu_count() or 1)


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes for independent jobs: forked from this process where the
    platform allows it (no second start-up and import), else spawned. A job computes the same
    numbers in either, so the results do not depend on the pool."""
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(method))


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (``rvf_tabular.toolkit.output.write_bytes_atomic``)."""
    return write_bytes_atomic(path, text.encode())


class Progress:
    """Progress lines on stderr: ``[prog] i/n message (elapsed, ETA)``."""

    def __init__(self, prog: str, total: int):
        self.prog, self.total, self.done, self.t0 = prog, max(1, total), 0, time.perf_counter()

    def step(self, message: str, weight: int = 1) -> None:
        self.done += weight
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done)
        print(f"[{self.prog}] {self.done}/{self.total} {message} ({el:.1f}s elapsed, ETA {eta:.0f}s)",
              file=sys.stderr, flush=True)

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0
