"""One entry point over every learner: ``evaluate(mdp, method, episodes=, seeds=, seed=, **hyper)``.

``evaluate`` samples ``episodes`` episodes for each of ``seeds`` independent streams spawned from
``seed``, runs the learner (``rvf_tabular.learners``) on all seeds in lock-step and returns an
``EvaluationResult`` whose ``predictions`` are what each method itself estimates for every state:

* ``predicts="values"`` methods (TD(0), TD(lambda), true online TD(lambda), lambda-return):
  ``V(obs(s)) = w . phi[s]``, the value of the state's observation;
* ``predicts="paths"`` methods (RTD and O-RTD: ``V^beta``; the GRU: its output): the estimate
  depends on the path that led to ``s``. It is measured along a fixed set of evaluation episodes
  (``eval_episodes`` of them, drawn once from ``sampling.evaluation_stream(seed)``: the same for
  every method and batch size, never learned from) and averaged over the visits of ``s``; or along
  the paths given as ``probe``. A state that no path visits is NaN and listed in ``unvisited``.

``rms_error()`` measures ``predictions`` by default (``on="values"`` gives the plain V).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .core.errors import DIVERGENCE_FACTOR, current_bound, divergence_bound, value_bound
from .core.checks import PER_STATE_UPPER, check_features, state_table
from .learners import LearnerOutput, get_learner, parse_method, run, run_stacked
from .learners.driver import check_rows, takes_steps
from .processes.mdp import TabularMDP
from .processes.tasks import NoisyTask, sample_feature_streams
from .processes.sampling import (Episodes, Paths, TransitionStream, as_paths, check_paths, evaluation_stream,
                                 paths_from_episodes, sample_episodes, seed_streams)

__all__ = ["evaluate", "EvaluationResult", "initial_weights", "evaluation_paths", "predictions_from_paths",
           "run_task", "run_task_batch", "mdp_bound", "GRU_EVAL_SEED", "GRU_EVAL_EPISODES"]

DEFAULT_EVAL_EPISODES = 50
#: on a task, a streams learner's evaluation episodes (the GRU): drawn once per row from this seed, never learned from
GRU_EVAL_SEED, GRU_EVAL_EPISODES = 7_777_777, 10


def _count(name: str, value, lo: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r:.60}")
    return int(value)


def mdp_bound(mdp: TabularMDP, episodes: Episodes, v0=0.0) -> float:
    """The divergence bound of ``evaluate``: ``errors.value_bound`` of the largest absolute reward
    (the longest sampled episode as the horizon when gamma is 1), and at least ``DIVERGENCE_FACTOR``
    times the largest initial value."""
    r_max = float(max(np.abs(mdp.R).max(initial=0.0), np.abs(mdp.r_terminal).max(initial=0.0)))
    horizon = int(episodes.lengths.max()) if mdp.gamma == 1.0 else None
    b = value_bound(r_max, mdp.gamma, horizon=horizon) if r_max > 0 else 0.0
    return max(b, DIVERGENCE_FACTOR * float(np.abs(np.asarray(v0, dtype=np.float64)).max(initial=0.0)), 1e-12)


@dataclass
class EvaluationResult:
    """The outcome of ``evaluate``.

    * ``predictions[b, k, s]``: seed ``b``'s own estimate of ``v_pi(s)`` before the first episode
      (``k = 0``) and after episode ``k`` (module docstring); NaN for the states in ``unvisited``.
    * ``values[b, k, s]``: the plain ``V(obs(s)) = w . phi[s]`` (NaN for a learner without weights,
      such as the GRU); aliased states get the estimate of their shared observation.
    * ``weights``: the learner's parameter history ``(seeds, episodes + 1, F)``.
    * ``paths``: the ``Paths`` along which a path-dependent method was measured (None otherwise).
    * ``unvisited``: states that no evaluation path visits (their predictions are NaN).
    * ``diverged_at``: per seed, the episode during which it diverged (-1 if never).
    """

    method: str
    predictions: np.ndarray
    values: np.ndarray
    weights: np.ndarray
    true_values: np.ndarray
    episodes: Episodes
    config: dict
    diverged_at: np.ndarray
    extras: dict = field(default_factory=dict)
    paths: Paths | None = None
    unvisited: list = field(default_factory=list)

    def rms_error(self, state_weights=None, *, states=None, on: str = "predictions") -> np.ndarray:
        """``(seeds, episodes + 1)`` RMS error ``sqrt(sum_s mu(s) (estimate(s) - v_pi(s))^2)``.

        ``on``: ``"predictions"`` (default, each method's own estimate) or ``"values"`` (plain V).
        ``state_weights`` ``mu`` defaults to uniform over ``states`` (default: all states), e.g.
        ``states=[3, 6]`` for the error on two aliased states. A state with positive weight and no
        prediction (``unvisited``) raises ``ValueError``: it is never averaged silently.
        """
        if on not in ("predictions", "values"):
            raise ValueError(f"on must be 'predictions' or 'values', got {on!r}")
        n = self.true_values.shape[0]
        if state_weights is None:
            sel = np.arange(n) if states is None else np.asarray(states)
            if sel.ndim != 1 or sel.size == 0 or not np.issubdtype(sel.dtype, np.integer) or sel.min() < 0 \
                    or sel.max() >= n:
                raise ValueError(f"states must be a non-empty list of states in [0, {n}), got {states!r}")
            if np.unique(sel).size != sel.size:
                raise ValueError(f"states must list each state once, got {np.asarray(states).tolist()!r:.80}")
            mu = np.zeros(n)
            mu[sel] = 1.0 / sel.size
        else:
            if states is not None:
                raise ValueError("give state_weights or states, not both")
            mu = np.asarray(state_weights, dtype=np.float64)
            if mu.shape != (n,) or not np.all(np.isfinite(mu)) or np.any(mu < 0) or not np.isclose(mu.sum(), 1.0):
                raise ValueError(f"state_weights must be a probability vector of length {n}, got {state_weights!r:.80}")
        est = self.predictions if on == "predictions" else self.values
        missing = [s for s in range(n) if mu[s] > 0 and np.isnan(est[..., s]).all()]
        if missing:
            why = ("no evaluation path visits them; pass more eval_episodes, probe paths, or weights that "
                   "give them 0") if on == "predictions" else f"{self.method} has no value table"
            raise ValueError(f"no {on} for states {missing}: {why}")
        used = mu > 0
        return np.sqrt(((est[..., used] - self.true_values[used]) ** 2) @ mu[used])


def initial_weights(mdp: TabularMDP, phi: np.ndarray, v0) -> np.ndarray:
    """Initial weights: for one-hot features ``v0`` is a scalar or one value per observation; for
    other features a scalar (every weight) or an ``(F,)`` weight vector."""
    v0 = np.asarray(v0, dtype=np.float64)
    F = phi.shape[1]
    if v0.ndim == 0:
        if not np.isfinite(v0):
            raise ValueError(f"v0 must be finite, got {float(v0)}")
        return np.full(F, float(v0))
    if v0.shape != (F,):
        raise ValueError(f"v0 must be a scalar or have shape ({F},), got {v0.shape}")
    if not np.all(np.isfinite(v0)):
        raise ValueError("v0 must be finite")
    return v0


def evaluation_paths(mdp: TabularMDP, seed: int, n: int = DEFAULT_EVAL_EPISODES) -> Paths:
    """``n`` evaluation episodes of ``mdp`` as ``Paths``, drawn once from ``evaluation_stream(seed)``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"eval_episodes must be a positive integer, got {n!r}")
    return paths_from_episodes(sample_episodes(mdp, [evaluation_stream(seed)], int(n)))


def predictions_from_paths(probe_predictions: np.ndarray, paths: Paths) -> np.ndarray:
    """``(B, K, n_states)`` mean of ``probe_predictions (B, K, P, L)`` over the visits of each state
    along ``paths`` (NaN for states never visited)."""
    n = paths.n_states
    st = np.where(paths.valid, paths.states, n).ravel()
    counts = np.bincount(st, minlength=n + 1)[:n]
    A = np.zeros((st.size, n + 1))
    A[np.arange(st.size), st] = 1.0
    A = A[:, :n]
    pp = np.nan_to_num(probe_predictions.reshape(probe_predictions.shape[:2] + (-1,)), nan=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (pp @ A) / counts
    out[..., counts == 0] = np.nan
    return out


def evaluate(mdp, method: str, *, episodes: int | None = None, seeds: int = 1, seed: int = 0,
             v0=0.0, features=None, probe=None, eval_episodes: int = DEFAULT_EVAL_EPISODES,
             on_divergence: str = "raise", **hyper) -> EvaluationResult:
    """Run ``method`` on ``mdp`` for ``episodes`` episodes and ``seeds`` seeds in lock-step.

    Args:
        mdp: the process to evaluate: a ``TabularMDP``, or a task with noisy observations
            (``processes.tasks.NoisyTask``: its streams of per-visit features, its per-state parameters,
            its divergence bound; ``rms_error(states=task.observed)`` is then the task's error).
        method: a registered learner name (``rvf_tabular.learners``), or a spec ``name:key=value``.
        episodes, seeds, seed: episodes per seed (default 100, or the task's); number of seeds; the
            one integer seed from which every seed's stream is spawned (``seed_streams``). Seed ``i``
            gives the same result whatever ``seeds`` is.
        v0: initial value (scalar or per observation for one-hot features; see ``initial_weights``; on
            a task, the initial weights on its features, a scalar or ``(F,)``).
        features: ``(n_states + 1, F)`` feature table with a zero last row; default one-hot of the
            observation.
        probe: state paths along which a path-dependent method is measured instead of the
            evaluation episodes: a list of state lists from a start state (ragged is fine), an
            ``(P, L)`` array padded with ``n_states``, or ``Paths``. Checked against ``mdp``.
        eval_episodes: number of evaluation episodes when ``probe`` is None (default 50).
        on_divergence: ``"raise"`` (``DivergenceError`` naming method, seed and episode) or
            ``"mark"`` (record ``diverged_at`` per seed and go on). The bound of the rule is the
            caller's (``errors.divergence_bound``) or, outside such a block, ``mdp_bound``.
        **hyper: the method's hyper-parameters (``get_learner(method).defaults`` lists them with
            their defaults), e.g. ``alpha=0.1, lam=0.9, trace="replacing"``.
    """

    if not isinstance(method, str):
        raise TypeError(f"method must be a string (a learner name), got {type(method).__name__}")
    name, fixed = parse_method(method)
    if "w0" in hyper and "w0" not in get_learner(name).defaults:
        raise ValueError("evaluate takes the initial value as v0= (a scalar, or one value per observation for "
                         "one-hot features), not w0=")
    hyper = {**fixed, **hyper}
    seeds, seed = _count("seeds", seeds), _count("seed", seed, 0)
    if isinstance(mdp, NoisyTask):
        return _evaluate_task(mdp, name, episodes, seeds, seed, on_divergence, hyper, features, probe, v0)
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP or a NoisyTask, got {type(mdp).__name__}")
    episodes = 100 if episodes is None else _count("episodes", episodes)
    _count("eval_episodes", eval_episodes)
    learner = get_learner(name)
    phi = mdp.one_hot_features() if features is None else check_features("features", features, mdp.n_states)
    w0 = initial_weights(mdp, phi, v0)
    paths = None
    if learner.predicts == "paths":
        paths = evaluation_paths(mdp, seed, eval_episodes) if probe is None else \
            check_paths(as_paths(probe, mdp.n_states), mdp)
    batch = sample_episodes(mdp, seed_streams(seed, seeds), episodes)
    bound = current_bound()
    with divergence_bound(mdp_bound(mdp, batch, v0) if np.isinf(bound) else bound):
        out = run(name, batch, phi, w0, mdp=mdp, probe=paths, on_divergence=on_divergence, **hyper)
    values = out.weights @ phi[: mdp.n_states].T
    unvisited = []
    if paths is None or "probe_predictions" not in out.extras:
        predictions = values
    else:
        predictions = predictions_from_paths(out.extras["probe_predictions"], paths)
        unvisited = [s for s in range(mdp.n_states) if np.isnan(predictions[..., s]).all()]
    config = dict(method=method, episodes=episodes, seeds=seeds, seed=seed, v0=np.asarray(v0).tolist(),
                  **{**learner.defaults, **hyper})
    return EvaluationResult(name, predictions, values, out.weights, mdp.true_values(), batch, config,
                            out.diverged_at, out.extras, paths, unvisited)


def run_task(task, method: str, streams: TransitionStream, hyper: dict, *, rows=None, on_divergence: str = "mark"):
    """Run ``method`` on streams of ``task`` (a ``NoisyTask``) with ``hyper`` (scalars or ``(B,)``
    arrays; per-state parameters ``(B, 1)`` for one constant per row), the task's per-state parameters
    (``Learner.task_params``; a string value names one, ``NoisyTask.parameter``) and the task's
    divergence bound. ``rows``: the stream row of each of the ``B`` learner rows (None: one per
    stream row), read in place (``learners.run``): the numbers of ``streams.select(rows)``, learner
    row ``b`` scored on evaluation stream ``b`` (the GRU's). Returns ``(LearnerOutput, error (B, E +
    1))``: the task's error before and after each episode (the GRU's: of its mean prediction along
    evaluation episodes, ``gru.gru_stream``)."""
    if not isinstance(streams, TransitionStream):
        raise TypeError(f"streams must be a TransitionStream, got {type(streams).__name__}")
    rows = check_rows(rows, streams.shape[0])
    B = streams.shape[0] if rows is None else rows.size
    name, fixed = parse_method(method)
    learner = get_learner(name)
    kw = _task_kwargs(task, learner, fixed, hyper)

    def evaluation():   # for a learner scored on evaluation episodes of its own (the GRU): one per learner row
        return dict(eval_streams=sample_feature_streams(task, seed=GRU_EVAL_SEED, seeds=B, episodes=GRU_EVAL_EPISODES),
                    observed=task.observed, v_true=task.true_values())
    with divergence_bound(task.divergence_bound):
        out = run(name, streams, rows=rows, on_divergence=on_divergence, evaluation=evaluation, **kw)
    err = out.extras["observed_error"] if "observed_error" in out.extras else task.error(out.weights)
    return out, err


def _task_kwargs(task, learner, fixed: dict, hyper: dict) -> dict:
    """A learner's keyword arguments on ``task``: its defaults, the spec's settings, ``hyper``, the
    task's per-state parameters unless given, and string values resolved by the task."""
    kw = {**learner.defaults, **fixed, **hyper}
    for h, key in learner.task_params.items():
        if h not in fixed and h not in hyper:
            kw[h] = task.params[key]
    for h, v in list(kw.items()):
        if isinstance(v, str) and (h in learner.per_state or h == "beta_features"):
            kw[h] = task.parameter(h, v)
    return kw


def run_task_batch(items, method, *, rows=None, on_divergence: str = "mark", records: bool = False):
    """``run_task`` for several ``(task, streams, hyper)`` items in one lock-step batch.

    ``method``: one method spec for every item, or a list of one spec per item. ``rows``: the stream
    row of each learner row, the same for every item (``run_task``'s; a grid of settings on shared
    streams), or None. Items of one method
    on tasks of different sizes (a chain at several lengths) with the same feature count, number of
    episodes and divergence bound are stacked (states renumbered so that every item's terminal state
    is the largest one's, per-state parameters padded with zeros, streams padded at the end; each
    item's streams once, however many learner rows read them); items
    of different linear-trace methods (PTD, ETD(lambda), TD(lambda) with a state-dependent lambda:
    ``Learner.trace``) share that batch too (``learners.run_stacked``). Rows are independent, so every
    item's numbers are those of ``run_task`` on it alone. Returns the list of ``(LearnerOutput,
    error)``; ``records``: keep the linear-trace learners' per-step records in ``extras`` (ETD's
    emphasis; off by default, as keeping them costs a tenth of a stacked run; other extras are kept). Learners without a step driver
    (the GRU, RTD's forward view) run item by item.
    """
    items = list(items)
    methods = [method] * len(items) if isinstance(method, str) else list(method)
    if len(methods) != len(items):
        raise ValueError(f"method must be one spec or one per item ({len(items)}), got {len(methods)}")
    parsed = [parse_method(m) for m in methods]
    learners = [get_learner(n) for n, _ in parsed]
    kws = [_task_kwargs(t, lr, fixed, h) for (t, _, h), lr, (_, fixed) in zip(items, learners, parsed)]
    tasks = [t for t, _, _ in items]
    streams = [s for _, s, _ in items]
    item_rows = [check_rows(rows, s.shape[0]) for s in streams]
    sizes = [s.shape[0] if r is None else r.size for s, r in zip(streams, item_rows)]   # learner rows per item
    groups: dict = {}   # method spec -> item indices, in order of first appearance
    for i, m in enumerate(methods):
        groups.setdefault(m, []).append(i)
    stackable = (len({t.n_features for t in tasks}) == 1 and len({s.n_episodes for s in streams}) == 1
                 and len({t.divergence_bound for t in tasks}) == 1
                 and all(_stackable(learners[idx[0]], [kws[i] for i in idx], [streams[i] for i in idx])
                     for idx in groups.values()))
    if len(groups) > 1 and not (stackable and all(lr.trace is not None for lr in learners)):
        res = [None] * len(items)
        for m, idx in groups.items():
            for i, r in zip(idx, run_task_batch([items[i] for i in idx], m, rows=rows, on_divergence=on_divergence,
                                                records=records)):
                res[i] = r
        return res
    if len(items) == 1 or not stackable:
        res = [run_task(t, m, s, h, rows=r, on_divergence=on_divergence)
               for (t, s, h), m, r in zip(items, methods, item_rows)]
        return res if records else [_without_records(r, lr) for r, lr in zip(res, learners)]
    # one part per learner where its specs' per-batch settings agree (ETD's two interests), else per spec
    by_name: dict = {}
    for m, idx in groups.items():
        by_name.setdefault(parsed[idx[0]][0], []).append(idx)
    part_idx = []
    for name, idxs in by_name.items():
        union = [i for idx in idxs for i in idx]
        part_idx += [union] if _stackable(learners[union[0]], [kws[i] for i in union], [streams[i] for i in union]) \
            else idxs
    order = [i for idx in part_idx for i in idx]
    N = max(t.n_states for t in tasks)
    merged, merged_rows = _merged_data(streams, item_rows, order, N, max(s.shape[1] for s in streams))
    parts = [(parsed[idx[0]][0], _merged_kw(learners[idx[0]], [kws[i] for i in idx], [tasks[i] for i in idx],
                                            [sizes[i] for i in idx], N),
              sum(sizes[i] for i in idx)) for idx in part_idx]
    with divergence_bound(tasks[0].divergence_bound):
        if len(parts) == 1:
            out = run(parts[0][0], merged, rows=merged_rows, on_divergence=on_divergence, **parts[0][1])
        else:
            out = run_stacked(parts, merged, rows=merged_rows, records=records, on_divergence=on_divergence)
    res, lo = [None] * len(items), 0
    for i in order:
        t, s, lr = tasks[i], streams[i], learners[i]
        sl = slice(lo, lo + sizes[i])
        lo += sizes[i]
        keep = out.extras if len(parts) == 1 else \
            {k: v for k, v in out.extras.items() if k in getattr(lr.trace, "records", ())}
        extras = {k: (v[sl, : s.shape[1]] if v.ndim == 2 else v[sl]) for k, v in keep.items()}
        o = LearnerOutput(out.weights[sl], out.diverged_at[sl], extras)
        res[i] = (o, t.error(o.weights))
    return res if records else [_without_records(r, lr) for r, lr in zip(res, learners)]


def _merged_data(streams, item_rows, order, N: int, K: int):
    """``(merged, rows)``: the streams of the items in ``order`` as one batch (``_stack_streams``), each
    streams object once (items sharing streams share its rows), and the merged row of each learner
    row, item after item: its ``item_rows`` (None: each row of its streams once) offset by where its
    streams lie in ``merged``."""
    unique = list({id(streams[i]): streams[i] for i in order}.values())
    first = np.cumsum([0] + [u.shape[0] for u in unique])
    at = {id(u): int(f) for u, f in zip(unique, first)}
    rows = np.concatenate([at[id(streams[i])] + (np.arange(streams[i].shape[0]) if item_rows[i] is None
                                                 else item_rows[i]) for i in order])
    return _stack_streams(unique, N, K), rows


def _without_records(result, learner):
    """``(LearnerOutput, error)`` without the per-step records of a linear-trace learner's rule."""
    out, err = result
    drop = getattr(learner.trace, "records", ()) if learner.trace is not None else ()
    if not any(k in out.extras for k in drop):
        return result
    return LearnerOutput(out.weights, out.diverged_at, {k: v for k, v in out.extras.items() if k not in drop},
                         out.checkpoints, out.unit), err


def _stackable(learner, kws, streams) -> bool:
    """Whether items of ``learner`` with keyword arguments ``kws`` can share one batch: a step
    driver, no option that needs whole episodes, and the same value of every per-batch setting."""
    if not all(takes_steps(learner, st, k) for k, st in zip(kws, streams)):
        return False
    scalar_keys = [k for k in kws[0] if k not in learner.per_state and k not in learner.stream_hyper]
    return all(_same_value(kws[0][k], kk[k]) for kk in kws[1:] for k in scalar_keys)


def _merged_kw(learner, kws, tasks, Bs, N) -> dict:
    """One learner's keyword arguments for its items stacked: per-batch settings once, step sizes
    concatenated per row, per-state tables padded to ``N`` states and concatenated."""
    kw = {k: kws[0][k] for k in kws[0] if k not in learner.per_state and k not in learner.stream_hyper}
    for k in learner.stream_hyper:
        if k not in learner.per_state:
            kw[k] = np.concatenate([np.broadcast_to(np.asarray(kk[k], dtype=np.float64), (b,)) for kk, b in zip(kws, Bs)])
    for k in learner.per_state:
        if kws[0].get(k) is None:
            continue
        parts = []
        for kk, t, b in zip(kws, tasks, Bs):
            tab = state_table(k, kk[k], b, t.n_states, upper=PER_STATE_UPPER.get(k, 1.0))[:, :t.n_states]
            parts.append(np.pad(tab, ((0, 0), (0, N - t.n_states))))
        kw[k] = np.concatenate(parts)
    return kw


def _same_value(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape and np.array_equal(a, b)
    return a == b


def _stack_streams(streams, N: int, K: int) -> TransitionStream:
    """Streams of tasks of different sizes as one batch: terminal / padding state ``N``, padded to ``K``."""
    B = sum(s.shape[0] for s in streams)

    def cat(get, fill, dtype, renumber=False):
        first = get(streams[0])
        if first.ndim == 3:   # features: stored time first (a (B, K, F) view), as the drivers read them
            out = np.empty((K, B) + first.shape[2:], dtype=dtype).transpose(1, 0, 2)
        else:
            out = np.empty((B, K), dtype=dtype)
        lo = 0
        for s in streams:
            a = get(s)
            out[lo: lo + a.shape[0], : a.shape[1]] = np.where(a >= s.n_states, N, a) if renumber else a
            out[lo: lo + a.shape[0], a.shape[1]:] = fill
            lo += a.shape[0]
        return out
    return TransitionStream(cat(lambda s: s.states, N, np.int64, True), cat(lambda s: s.next_states, N, np.int64, True),
                            cat(lambda s: s.rewards, 0.0, np.float64), cat(lambda s: s.terminated, False, bool),
                            cat(lambda s: s.starts, False, bool), cat(lambda s: s.valid, False, bool),
                            cat(lambda s: s.discounts, 0.0, np.float64), cat(lambda s: s.x, 0.0, np.float64),
                            cat(lambda s: s.x_next, 0.0, np.float64), N, streams[0].gamma)


def _evaluate_task(task, name, episodes, seeds, seed, on_divergence, hyper, features, probe, v0):
    if features is not None or probe is not None:
        raise ValueError("features and probe do not apply to a task (its streams carry their features)")
    episodes = task.episodes if episodes is None else _count("episodes", episodes)
    streams = sample_feature_streams(task, seed=seed, seeds=seeds, episodes=episodes)
    # v0: the initial weights on the task's features (a scalar or (F,)), as the driver's w0
    out, err = run_task(task, name, streams, {**hyper, "w0": v0}, on_divergence=on_divergence)
    n = task.n_states
    B, K = err.shape
    v = task.true_values()
    if "state_predictions" in out.extras:
        pred = np.full((B, K, n), np.nan)
        pred[..., task.observed] = out.extras["state_predictions"]
        values = np.full((B, K, n), np.nan)
    else:
        values = np.full((B, K, n), np.nan)
        values[..., task.observed] = out.weights @ task.phi[task.observed].T
        pred = values
    unvisited = [s for s in range(n) if np.isnan(pred[..., s]).all()]
    learner = get_learner(name)
    config = dict(method=name, task=task.name, episodes=episodes, seeds=seeds, seed=seed,
                  **{**learner.defaults, **{k: v for k, v in hyper.items()}})
    res = EvaluationResult(name, pred, values, out.weights, v, None, config, out.diverged_at, out.extras, None,
                           unvisited)
    res.extras["task_error"] = err
    return res
