"""The suite's and ptd_figure's work for ``benchmarks.bench_limit``: each learner on each task at the
setting its experiment runs it at (``limit_settings``), on the experiment's evaluation seeds; rvf's
side as the experiment calls it, the compiled side's inputs made from the same streams.

* suite: each task of ``experiments.suite``'s defaults, each method at the setting its search chose,
  on the 25 evaluation seeds of seed 0 (``toolkit.jobs.suite_job``'s ``run_task``);
* ptd_figure: the Y-chain and the elevator at lengths 5 .. 25, the methods at the paper's rates in one
  lock-step batch over the lengths (``toolkit.jobs.paper_runs``' ``run_task_batch``, one method at a
  time), the searched ones at their chosen setting per length (``run_task``).

``compiled(loops, case)`` runs the matching loop (``limit_loops_linear``, ``_rtd``, ``_gru``) and
returns what is compared: the weights (and RTD's omega) after every episode, or the GRU's error curve.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from rvf_tabular.evaluate import GRU_EVAL_EPISODES, GRU_EVAL_SEED, _task_kwargs, run_task, run_task_batch
from rvf_tabular.learners import get_learner, gru, parse_method
from rvf_tabular.learners.driver import step_hyper
from rvf_tabular.processes.sampling import episodes_of
from rvf_tabular.processes.tasks import PTD_LENGTHS, make_task, sample_feature_streams
from rvf_tabular.toolkit.jobs import paper_alpha, parse_task

__all__ = ["Case", "suite_cases", "ptd_figure_cases", "run_rvf", "compiled", "rvf_arrays"]

PTD_TASKS = ("ychain", "elevator")


@dataclass
class Case:
    """One method on one or more (task, streams, hyper) items that rvf runs in one call (``batch``)."""

    work: str
    spec: str
    items: list
    batch: bool = False

    @property
    def learner(self) -> str:
        return parse_method(self.spec)[0]

    @property
    def rows(self) -> int:
        return sum(s.shape[0] for _, s, _ in self.items)

    @property
    def transitions(self) -> int:
        return sum(int(s.valid.sum()) for _, s, _ in self.items)


def suite_cases(settings: dict, seeds: int | None = None) -> list[Case]:
    """One case per (task, method) of the suite's defaults, at the searched setting."""
    cfg = settings["suite"]
    cases = []
    for task_text, by_method in cfg["settings"].items():
        task = make_task(*parse_task(task_text))
        streams = sample_feature_streams(task, seed=cfg["seed"], seeds=seeds or cfg["seeds"])
        for spec, hyper in by_method.items():
            if hyper is not None:
                cases.append(Case("suite", spec, [(task, streams, dict(hyper))]))
    return cases


def ptd_figure_cases(settings: dict, seeds: int | None = None) -> list[Case]:
    """One case per task and method of ptd_figure: the paper-rate methods over every length in one batch,
    each searched method per length at its chosen setting."""
    cfg = settings["ptd_figure"]
    cases = []
    for name in PTD_TASKS:
        tasks = {n: make_task(name, n) for n in PTD_LENGTHS}
        streams = {n: sample_feature_streams(tasks[n], seed=cfg["seed"], seeds=seeds or cfg["seeds"]) for n in tasks}
        searched = cfg["settings"][name][str(PTD_LENGTHS[0])]
        paper = [m for m in ("ptd", "td_lambda_sd", "etd:interest=variable", "etd:interest=fixed")
                 if paper_alpha(name, m, PTD_LENGTHS[0]) is not None]
        for m in paper:
            cases.append(Case("ptd_figure", m, [(tasks[n], streams[n], dict(alpha=paper_alpha(name, m, n)))
                                                for n in PTD_LENGTHS], batch=True))
        for m in searched:
            items = [(tasks[n], streams[n], dict(cfg["settings"][name][str(n)][m])) for n in PTD_LENGTHS
                     if cfg["settings"][name][str(n)].get(m) is not None]
            cases.extend(Case("ptd_figure", m, [it]) for it in items)
    return cases


def run_rvf(case: Case):
    """``(seconds, [(out, err) per item])``: rvf as the experiment calls it."""
    t0 = time.perf_counter()
    if case.batch:
        res = run_task_batch([(t, s, dict(parse_method(case.spec)[1], **h)) for t, s, h in case.items], case.spec)
    else:
        res = [run_task(t, case.spec, s, h, on_divergence="mark") for t, s, h in case.items]
    return time.perf_counter() - t0, res


def rvf_arrays(case: Case, out, err) -> tuple:
    """What rvf's run gives for the comparison: the GRU's error curve, RTD's weights and omega, else the weights."""
    if case.learner == "gru":
        return (err,)
    if case.learner == "rtd":
        return out.weights, out.extras["omega"]
    return (out.weights,)


def _settings(task, spec, streams, hyper):
    """The learner's step settings on ``task`` (per-row rates, per-state tables) and its keyword arguments."""
    name, fixed = parse_method(spec)
    lr = get_learner(name)
    kw = _task_kwargs(task, lr, fixed, hyper)
    return step_hyper(lr, kw, streams.shape[0], streams.n_states), kw


def _data(streams):
    x, R, D, _, S, lengths = episodes_of(streams)
    return x, R, D, S, lengths


def compiled(loops, case: Case, item) -> tuple[float, tuple]:
    """``(seconds, arrays)`` of the compiled loop of ``case``'s learner on one item (the data layout
    is made before the clock starts)."""
    task, streams, hyper = item
    h, kw = _settings(task, case.spec, streams, hyper)
    X, R, D, S, lengths = _data(streams)
    g, name = float(streams.gamma), case.learner
    call = _CALLS[name](loops, name, h, kw, task, streams, g, (X, R, D, S, lengths))
    t0 = time.perf_counter()
    arrays = call()
    return time.perf_counter() - t0, arrays if isinstance(arrays, tuple) else (arrays,)


def _td0(loops, name, h, kw, task, st, g, data):
    X, R, D, S, lengths = data
    return lambda: loops.linear.td0_loop(X, R, D, lengths, h["alpha"])


def _true_online(loops, name, h, kw, task, st, g, data):
    X, R, D, S, lengths = data
    return lambda: loops.linear.true_online_loop(X, R, D, lengths, h["alpha"], g * h["lam"])


def _trace(loops, name, h, kw, task, st, g, data):
    X, R, D, S, lengths = data
    rule = get_learner(name).trace(h, st.shape[0], g)
    etd = rule.ahead is not None
    ones = np.ones_like(rule.decay)
    emph = ones if rule.emphasis is None else rule.emphasis
    lam, interest = (h["lam"], h["interest"]) if etd else (ones, ones)
    return lambda: loops.linear.trace_loop(X, R, D, S, lengths, h["alpha"], rule.decay, emph, etd, g, lam, interest)


def _lstd(loops, name, h, kw, task, st, g, data):
    X, R, D, S, lengths = data
    return lambda: loops.linear.lstd_loop(X, R, D, S, lengths, g * h["lam"])


def _rtd(loops, name, h, kw, task, st, g, data):
    X, R, D, S, lengths = data
    B = st.shape[0]
    learn = h.get("beta") is None
    table = h.get("beta_features")
    XB = np.zeros((0, 0)) if table is None else np.asarray(table, dtype=np.float64)
    Fb = 0 if not learn else (X.shape[3] if table is None else XB.shape[1])
    beta = np.zeros((B, 1)) if learn else h["beta"]
    ab = h.get("alpha_beta") if learn else np.zeros(B)
    ab = np.broadcast_to(np.asarray(ab, dtype=np.float64), (B,)).copy()
    lam = np.broadcast_to(np.asarray(h["lam"], dtype=np.float64), (B,)).copy()
    v_boot = kw.get("bootstrap", "vbeta") == "v"
    if kw.get("view") == "offline":
        return lambda: loops.rtd.rtd_forward_loop(X, XB, S, R, D, lengths, h["alpha"], ab, lam, beta, learn, v_boot, Fb)
    return lambda: loops.rtd.rtd_online_loop(X, XB, S, R, D, lengths, h["alpha"], ab, lam, g, beta, learn, v_boot, Fb)


def _gru(loops, name, h, kw, task, st, g, data):
    B = st.shape[0]
    params = gru.gru_init(gru._init_streams(0, np.arange(B)), st.n_features, kw["hidden"])
    P0 = tuple(np.ascontiguousarray(params[k]) for k in gru.PARAM_NAMES)
    ev = sample_feature_streams(task, seed=GRU_EVAL_SEED, seeds=B, episodes=GRU_EVAL_EPISODES)
    X, C, R, D, _, lengths = _gru_inputs(st)
    Xe, Ce, _, _, Se, Le = _gru_inputs(ev)
    alpha = np.broadcast_to(np.asarray(kw["alpha"], dtype=np.float64), (B,)).copy()
    lam = np.broadcast_to(np.asarray(kw["lam"], dtype=np.float64), (B,)).copy()
    obs = np.array(task.observed, dtype=np.int64)             # writable: one compiled signature
    v_obs = task.true_values()[obs]
    return lambda: loops.gru.gru_loop(P0, X, C, R, D, lengths, alpha, lam, Xe, Ce, Se, Le, obs, v_obs)


def _gru_inputs(stream):
    """``(X, C, R, D, S, lengths)``: the episodes as rvf's GRU reads them (``gru._episodes``), for the loop.
    On one-hot features no features ``(B, E, T, 0)`` and each step's column ``C`` (``F`` on padding, the
    zero vector); else the features and ``C = -1``."""
    X, R, D, _, S, lengths = gru._episodes(stream, stream.n_features)
    if X.dtype.kind == "f":
        return X, np.full(S.shape, -1, dtype=np.int64), R, D, S, lengths
    return np.zeros(S.shape + (0,)), X, R, D, S, lengths


_CALLS = {"td0": _td0, "true_online_td_lambda": _true_online, "ptd": _trace, "etd": _trace, "td_lambda_sd": _trace,
          "lstd_lambda": _lstd, "rtd": _rtd, "ortd": _rtd, "gru": _gru}
