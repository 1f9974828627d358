"""Shared rows read in place: ``learners.run(method, stream, rows=rows)`` gives, bit for bit, what
``run(method, stream.select(rows))`` gives (weights, ``diverged_at``, every extra; signed zeros and NaN
included) for the kernels that read the rows themselves (RTD's and O-RTD's whole-episode kernel, the
GRU, the linear-trace learners' one-hot index kernel), with rows that repeat and come out of order,
settings that differ per row and a row that diverges; and the searches, which now pass the seeds'
streams and the learner rows down (``evaluate.run_task`` / ``run_task_batch`` with ``rows``), give
the numbers of the searches over selected copies.

Bit-identity holds on any machine: both sides make the same floating-point operations on arrays of
the same shapes and layouts in one process."""
import numpy as np
import pytest

from rvf_tabular.evaluate import GRU_EVAL_EPISODES, GRU_EVAL_SEED, _task_kwargs, run_task, run_task_batch
from rvf_tabular.learners import get_learner, parse_method, run
from rvf_tabular.learners.driver import _input, pick_kernel
from rvf_tabular.processes.envs import random_episodic_chain
from rvf_tabular.processes.sampling import episodes_of, sample_episodes, seed_streams
from rvf_tabular.processes.tasks import make_task, sample_feature_streams
from rvf_tabular.toolkit import search

pytestmark = pytest.mark.bitwise

ROWS = np.array([2, 0, 2, 1, 0, 1, 2])          # repeated, out of order
ALPHA = np.array([0.1, 0.3, 1e3, 0.05, 0.2, 0.4, 0.02])   # row 2 (data row 2) diverges


def assert_same(a, b, what=""):
    """Equal arrays (shape, dtype, every byte) or equal nests of dicts / tuples of them."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), what
        for k in a:
            assert_same(a[k], b[k], f"{what}[{k}]")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, f"{what}: {a.shape} {a.dtype} vs {b.shape} {b.dtype}"
    assert a.tobytes() == b.tobytes(), f"{what}: differs"


def assert_outputs_same(a, b):
    assert_same(a.weights, b.weights, "weights")
    assert_same(a.diverged_at, b.diverged_at, "diverged_at")
    assert_same(a.extras, b.extras, "extras")


@pytest.fixture(scope="module")
def noisy():
    """A short noisy Y-chain (per-visit features, not one-hot) and three seeds' streams."""
    task = make_task("ychain", 3)
    return task, sample_feature_streams(task, seed=5, seeds=3, episodes=6)


@pytest.fixture(scope="module")
def one_hot():
    """The 5-state random walk (per-visit features one-hot of the state) and three seeds' streams."""
    task = make_task("random_walk", 5)
    return task, sample_feature_streams(task, seed=2, seeds=3, episodes=5)


def kernel_of(spec, task, stream):
    """The kernel ``run_task`` picks for ``spec`` on ``stream`` of ``task`` with ``ROWS`` (None: the step path)."""
    name, fixed = parse_method(spec)
    lr = get_learner(name)
    given = {k: v for k, v in _task_kwargs(task, lr, fixed, {}).items() if k in {**fixed, **lr.task_params}}
    inp = _input(lr, stream, None, 0.0, None, None, ROWS, "mark", 16, None, None, 0, None, None, given)
    return pick_kernel(lr, inp)[0]


RTD_SPECS = ["rtd:lam=0.9:view=offline", "ortd:lam=0.9:view=offline", "rtd:grad=exact:view=offline",
             "rtd:threshold=0.3:lam=0.5", "rtd:reward_adjust=true:view=offline",
             "rtd:beta_features=observation_type:lam=0.9:view=offline"]


@pytest.mark.parametrize("spec", RTD_SPECS + ["gru"])
def test_a_task_run_on_shared_rows_is_the_run_on_selected_rows(noisy, spec):
    """``run_task`` with ``rows`` (the kernel reads the rows in place; the GRU scored on one evaluation
    stream per learner row) equals ``run_task`` on ``streams.select(rows)``, a row diverging."""
    task, st = noisy
    h = dict(alpha=ALPHA, lam=np.linspace(0.0, 0.9, ROWS.size)) if spec == "gru" else \
        dict(alpha=ALPHA, **({} if spec.startswith("ortd") else {"alpha_beta": ALPHA[::-1].copy()}))
    a, err_a = run_task(task, spec, st, h, rows=ROWS)
    b, err_b = run_task(task, spec, st.select(ROWS), h)
    assert kernel_of(spec, task, st).rows
    assert_outputs_same(a, b)
    assert_same(err_a, err_b, "error")
    assert 0 < (a.diverged_at >= 0).sum() < ROWS.size


def test_the_gru_reads_one_evaluation_stream_per_learner_row(noisy):
    """With rows, learner row ``b`` is scored on evaluation stream ``b`` (seed ``b`` of the evaluation
    seed), as with selected copies, not on that of its data row."""
    task, st = noisy
    ev = dict(eval_streams=sample_feature_streams(task, seed=GRU_EVAL_SEED, seeds=ROWS.size, episodes=GRU_EVAL_EPISODES),
              observed=task.observed, v_true=task.true_values())
    kw = dict(alpha=ALPHA, lam=0.9, on_divergence="mark", evaluation=lambda: ev)
    a = run("gru", st, rows=ROWS, **kw)
    assert_outputs_same(a, run("gru", st.select(ROWS), **kw))
    short = dict(ev, eval_streams=ev["eval_streams"].select(np.arange(3)))
    with pytest.raises(ValueError, match="one per row"):
        run("gru", st, rows=ROWS, **dict(kw, evaluation=lambda: short))


@pytest.mark.parametrize("spec", ["ptd", "etd:interest=variable", "td_lambda_sd"])
def test_the_one_hot_index_kernel_reads_shared_rows(one_hot, spec):
    """The linear-trace learners' index kernel on per-visit one-hot features, with rows: the numbers
    of the selected rows (ETD's emphasis record included), one row diverging."""
    task, st = one_hot
    a, err_a = run_task(task, spec, st, dict(alpha=ALPHA), rows=ROWS)
    b, err_b = run_task(task, spec, st.select(ROWS), dict(alpha=ALPHA))
    assert kernel_of(spec, task, st).rows
    assert_outputs_same(a, b)
    assert_same(err_a, err_b, "error")
    assert 0 < (a.diverged_at >= 0).sum() < ROWS.size


@pytest.mark.parametrize("spec", ["rtd:lam=0.9:view=offline", "ortd:lam=0.9:view=offline", "gru"])
def test_episodes_and_feature_tables_on_shared_rows(spec):
    """The kernels on an ``Episodes`` batch (selected inside; the GRU initialised as the seed of each
    row's data row, ``row_seeds``' default) and on a stream of state indices with a feature table
    (per-visit features made from the table) with rows: the numbers of the selected rows."""
    mdp = random_episodic_chain(6, np.random.default_rng(4), gamma=0.9)
    ep = sample_episodes(mdp, seed_streams(3, 3), 5)
    rng = np.random.default_rng(1)
    phi = np.vstack([rng.standard_normal((mdp.n_states, 3)), np.zeros((1, 3))])
    h = dict(alpha=ALPHA, lam=0.9) if spec == "gru" else {}
    if spec.startswith("ortd"):
        h["beta"] = np.linspace(0.2, 1.0, mdp.n_states)
    elif spec != "gru":
        h["alpha_beta"] = ALPHA[::-1].copy()
    kw = dict(gamma=mdp.gamma, on_divergence="mark", **({"alpha": ALPHA} if spec != "gru" else {}), **h)
    for data, sel in ((ep, ep.select(ROWS)), (ep.as_streams(), ep.as_streams().select(ROWS))):
        assert_outputs_same(run(spec, data, phi, rows=ROWS, **kw), run(spec, sel, phi, row_seeds=ROWS, **kw))


def test_episodes_of_with_rows_is_episodes_of_the_selected_rows(noisy):
    _, st = noisy
    for a, b in zip(episodes_of(st, ROWS), episodes_of(st.select(ROWS))):
        assert_same(a, b)
    light = st.select(ROWS, features=False)
    assert light.x is None and light.x_next is None and np.array_equal(light.states, st.states[ROWS])


def _old_batch(items, spec, rows=None, **kw):
    """``run_task_batch`` as the searches called it before: on copies of the selected rows."""
    if rows is not None:
        items = [(t, s.select(rows), h) for t, s, h in items]
    return run_task_batch(items, spec, **kw)


@pytest.mark.parametrize("spec", ["ptd", "etd:interest=variable", "td0", "rtd", "rtd:lam=0.9:view=offline",
                                  "ortd", "gru"])
def test_a_batch_of_tasks_on_shared_rows_is_the_batch_on_selected_rows(spec):
    """``run_task_batch`` over two chain lengths (stacked where the learner has a step path) with rows:
    each task's streams once, the numbers of the batch over selected copies."""
    tasks = [make_task("ychain", n) for n in (3, 4)]
    sts = [sample_feature_streams(t, seed=9, seeds=3, episodes=5) for t in tasks]
    h = dict(alpha=ALPHA)
    if spec == "gru":
        h["lam"] = 0.9
    items = [(t, s, h) for t, s in zip(tasks, sts)]
    for (a, ea), (b, eb) in zip(run_task_batch(items, spec, rows=ROWS, records=True),
                                _old_batch(items, spec, rows=ROWS, records=True)):
        assert_outputs_same(a, b)
        assert_same(ea, eb, "error")


def test_bad_rows_are_refused(noisy):
    task, st = noisy
    for bad in (np.array([0, 3]), np.array([-1]), np.array([0.5]), np.zeros((2, 2), dtype=int)):
        with pytest.raises(ValueError, match="rows must be"):
            run_task(task, "rtd:view=offline", st, dict(alpha=0.1), rows=bad)
        with pytest.raises(ValueError, match="rows must be"):
            run_task_batch([(task, st, dict(alpha=0.1))], "td0", rows=bad)


@pytest.mark.parametrize("spec, tasks", [("rtd:lam=0.9:view=offline", ("ychain",)), ("ptd", ("random_walk",)),
                                         ("etd:interest=fixed", ("ychain",)), ("gru", ("ychain",))])
def test_a_search_on_shared_rows_is_the_search_on_selected_rows(monkeypatch, spec, tasks):
    """``search_tasks`` passing rows (the default) gives the scores of the search over selected copies
    of the seeds' streams (every score, the best point; two lengths of a chain in one batch)."""
    ts = {n: make_task(name, n) for name in tasks for n in (3, 4)}
    grid = dict(alpha=(0.05, 0.5, 5e3)) if spec != "gru" else dict(alpha=(0.05, 0.5, 5e3), lam=(0.0, 0.9))
    new = search.search_tasks(spec, ts, seed=1, seeds=2, episodes=4, grid=grid)
    monkeypatch.setattr(search, "run_task_batch", _old_batch)
    old = search.search_tasks(spec, ts, seed=1, seeds=2, episodes=4, grid=grid)
    assert new == old
    assert any(s["diverged"] for r in new.values() for s in r["settings"])
