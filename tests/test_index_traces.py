"""The linear-trace learners' general path and their one-hot index kernels.

``traces.trace_td_step_into`` (the general path's step, in place) gives ``td.trace_td_step``'s floats; the
index kernels of PTD, ETD(lambda) and TD(lambda) with a state-dependent lambda give the general path's
(``run(..., kernels=False)``): weights, ``diverged_at`` and records, bit for bit, diverged rows included, on
per-visit one-hot features (the suite's tabular tasks) and on a one-hot feature table.
"""
from __future__ import annotations

import numpy as np
import pytest

from rvf_tabular.core.errors import DivergenceError, divergence_bound
from rvf_tabular.evaluate import _task_kwargs
from rvf_tabular.learners import run
from rvf_tabular.learners.driver import pick_kernel
from rvf_tabular.learners.inputs import visit_columns
from rvf_tabular.learners.inputs import LearnerInput
from rvf_tabular.learners.registry import get_learner
from rvf_tabular.learners.td import trace_td_step
from rvf_tabular.learners.traces import trace_td_step_into
from rvf_tabular.processes.envs import random_walk
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from rvf_tabular.processes.tasks import make_task, sample_feature_streams

SPECS = ("ptd", "td_lambda_sd", "etd:interest=variable", "etd:interest=fixed")


def bits(a):
    return np.ascontiguousarray(a).view(np.uint8)


def assert_same(a, b):
    """Two ``LearnerOutput`` equal bit for bit: weights, ``diverged_at`` and every extra."""
    np.testing.assert_array_equal(bits(a.weights), bits(b.weights))
    np.testing.assert_array_equal(a.diverged_at, b.diverged_at)
    assert a.extras.keys() == b.extras.keys()
    for k in a.extras:
        np.testing.assert_array_equal(bits(a.extras[k]), bits(b.extras[k]))


@pytest.mark.parametrize("B, F", [(1, 3), (7, 8), (50, 26)])
@pytest.mark.parametrize("emphasis", [False, True])
def test_the_in_place_step_gives_trace_td_steps_floats(B, F, emphasis):
    rng = np.random.default_rng(B * F)
    w, e, x, xn = (rng.normal(size=(B, F)) for _ in range(4))
    r, d, alpha, decay, m = rng.normal(size=B), rng.uniform(size=B), rng.uniform(size=B), rng.uniform(size=B), \
        rng.uniform(size=B)
    active = rng.uniform(size=B) < 0.7
    for act in (active, np.ones(B, bool)):
        w_ref, e_ref = trace_td_step(w, e, x, r, d, xn, alpha, decay, m if emphasis else None, act)
        w2, e2 = w.copy(), e.copy()
        trace_td_step_into(w2, e2, x, r, d, xn, alpha, decay, m if emphasis else None, act, np.empty((B, F)))
        np.testing.assert_array_equal(bits(w2), bits(w_ref))
        np.testing.assert_array_equal(bits(e2), bits(e_ref))


def _kernel(name, data, features, kw):
    learner = get_learner(name)
    return pick_kernel(learner, LearnerInput(name, data, features, 1.0, {**learner.defaults, **kw}))


def _task_runs(task_name, length, spec, seeds, alphas, **kw):
    task = make_task(task_name, length)
    st = sample_feature_streams(task, seed=5, seeds=seeds).select(np.tile(np.arange(seeds), len(alphas)))
    name, fixed = spec.partition(":")[0], dict([spec.partition(":")[2].split("=")]) if ":" in spec else {}
    args = _task_kwargs(task, get_learner(name), fixed, {"alpha": np.repeat(alphas, seeds)})
    kernel, why = _kernel(name, st, None, args)
    with divergence_bound(task.divergence_bound):
        return kernel, why, run(name, st, **args, **kw), run(name, st, kernels=False, **args, **kw)


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("task, length", [("random_walk", 19), ("rvf_ychain", None), ("two_corridors", None)])
def test_the_kernel_gives_the_general_paths_floats_on_tabular_tasks(spec, task, length):
    """Per-visit one-hot features; rows of several step sizes, the large ones diverging."""
    kernel, why, a, b = _task_runs(task, length, spec, 3, [0.01, 0.3, 3.0, 30.0], on_divergence="mark")
    assert kernel is not None and kernel.name == "one-hot index", why
    assert_same(a, b)
    if spec != "etd:interest=fixed":
        assert (a.diverged_at >= 0).any() and (a.diverged_at < 0).any()


@pytest.mark.parametrize("check_every", [1, 5, 16])
@pytest.mark.parametrize("name", ["ptd", "td_lambda_sd", "etd"])
def test_the_kernel_gives_the_general_paths_floats_with_a_feature_table(name, check_every):
    """Episodes of a tabular process, a one-hot table, gamma < 1, per-row per-state tables, w0 (F,);
    rows past a bound on the weights diverge."""
    mdp = random_walk(7)
    ep = sample_episodes(mdp, seed_streams(3, 6), 12)
    phi, n = mdp.one_hot_features(), mdp.n_states
    rng = np.random.default_rng(1)
    table = rng.uniform(size=(6, n))
    kw = {"ptd": dict(beta=table), "td_lambda_sd": dict(lam=table), "etd": dict(lam=table, interest=2 * table)}[name]
    kw.update(alpha=np.array([0.05, 0.1, 0.5, 2.0, 8.0, 30.0]), gamma=0.9, check_every=check_every,
              on_divergence="mark", w0=np.linspace(0.1, 0.7, phi.shape[1]))
    assert _kernel(name, ep, phi, {k: kw[k] for k in kw if k not in ("gamma", "check_every", "on_divergence",
                                                                     "w0")})[0] is not None
    with divergence_bound(20.0):
        a, b = run(name, ep, phi, **kw), run(name, ep, phi, kernels=False, **kw)
    assert_same(a, b)
    assert (a.diverged_at >= 0).any() and (a.diverged_at < 0).any()


def test_a_divergence_raises_the_same_error():
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(0, 3), 8)
    errors = []
    for kernels in (True, False):
        with pytest.raises(DivergenceError) as err, divergence_bound(5.0):
            run("ptd", ep, mdp.one_hot_features(), gamma=1.0, alpha=np.array([0.1, 50.0, 0.1]), beta=0.5,
                kernels=kernels)
        errors.append((err.value.method, err.value.seed, err.value.episode, str(err.value)))
    assert errors[0] == errors[1]


def test_the_kernel_refuses_what_it_cannot_run():
    task = make_task("ychain", 5)                      # noisy features
    st = sample_feature_streams(task, seed=0, seeds=2)
    assert visit_columns(st) is None
    kernel, why = _kernel("ptd", st, None, dict(beta=0.5))
    assert kernel is None and "not one-hot" in why[0]
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(0, 2), 3)
    phi = mdp.one_hot_features()
    assert _kernel("ptd", ep, 2.0 * phi, {})[0] is None
    learner = get_learner("ptd")
    inp = LearnerInput("ptd", ep, phi, 1.0, dict(learner.defaults), checkpoints=np.array([3]))
    assert "per episode" in pick_kernel(learner, inp)[1][0]
    inp = LearnerInput("ptd", ep, phi, 1.0, dict(learner.defaults), w0=-0.0)
    assert "-0.0" in pick_kernel(learner, inp)[1][0]


def test_visit_columns_reads_one_hot_visits_and_refuses_two_columns_for_a_state():
    task = make_task("random_walk", 7)
    st = sample_feature_streams(task, seed=0, seeds=2)
    cols, F = visit_columns(st), st.x.shape[2]
    one_hot = np.eye(F + 1)[:, :F]                     # row F: the zero vector
    np.testing.assert_array_equal(one_hot[cols[st.states]], st.x)
    np.testing.assert_array_equal(one_hot[cols[st.next_states]], st.x_next)
    x = st.x.copy()
    b, t = np.argwhere(st.valid)[-1]
    x[b, t] = np.roll(x[b, t], 1)                      # one visit of a state on another column
    bad = type(st)._derived(st.states, st.next_states, st.rewards, st.terminated, st.starts, st.valid,
                            st.discounts, x, st.x_next, st.n_states, st.gamma)
    assert visit_columns(bad) is None


def test_an_input_the_general_path_refuses_is_refused_the_same():
    """A table given with a stream of per-visit features, or of the wrong size: the general path's error."""
    task = make_task("random_walk", 7)
    st = sample_feature_streams(task, seed=0, seeds=2)
    n, F = st.n_states, st.x.shape[2]
    phi = np.zeros((n + 1, F))
    phi[np.arange(n), np.arange(n) % F] = 1.0          # one-hot, the right size
    with pytest.raises(ValueError, match="per-visit features"):
        run("ptd", st, phi)
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(0, 2), 3).as_streams()
    with pytest.raises(ValueError, match="shape"):
        run("ptd", ep, np.vstack([np.eye(mdp.n_states + 1), np.zeros(mdp.n_states + 1)]), gamma=1.0)
