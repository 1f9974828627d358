"""The one-hot index kernels of the offline lambda-return and true online TD(lambda) give the general path's
floats (``run(..., kernels=False)``, the step factory), diverged rows included; those of TD(0), TD(lambda)
and true online TD(lambda) also on streams with per-visit one-hot features (the suite's tabular tasks).

Bit-identical on any machine: with one-hot features every dot product has one nonzero term (exact in any
summation order, with or without FMA), the kernels apply the general path's elementwise operations in
its order per entry, and the targets are ``core.returns.lambda_returns``' recursion with its operations in
its order per entry (every row's episode from its own end, all rows at once); elementwise arithmetic does
not depend on the batch's shape or layout.
"""
from __future__ import annotations

import numpy as np
import pytest

from rvf_tabular.core.errors import DivergenceError, divergence_bound
from rvf_tabular.learners import run
from rvf_tabular.learners.driver import _input, pick_kernel
from rvf_tabular.core.returns import lambda_returns
from rvf_tabular.learners.index_td import (LAMBDA_RETURN_INDEX_KERNEL, TRUE_ONLINE_INDEX_KERNEL, _targets, end_aligned,
                                          visit_order)
from rvf_tabular.learners.registry import get_learner
from rvf_tabular.learners.td import lambda_return_episodes
from rvf_tabular.processes.envs import random_walk
from rvf_tabular.processes.sampling import Episodes, TransitionStream, sample_episodes, seed_streams
from rvf_tabular.processes.tasks import make_task, sample_feature_streams

METHODS = ("lambda_return", "true_online_td_lambda")
KERNEL = {"lambda_return": LAMBDA_RETURN_INDEX_KERNEL, "true_online_td_lambda": TRUE_ONLINE_INDEX_KERNEL}


def bits(a):
    return np.ascontiguousarray(a).view(np.int64)


def both(method, data, phi, **kw):
    """The kernel's output and the general path's; checks that the kernel is the one the driver picks."""
    learner = get_learner(method)
    inp = _input(learner, data, phi, 0.0, kw.get("gamma"), None, kw.get("rows"), kw.get("on_divergence", "raise"),
                 16, None, None, 0, None, None, {k: v for k, v in kw.items() if k in ("alpha", "lam")})
    assert pick_kernel(learner, inp)[0] is KERNEL[method]
    return run(method, data, phi, **kw), run(method, data, phi, kernels=False, **kw)


def grid(runs, alphas, lams):
    """Every (lambda, alpha) on every run, as experiments.random_walk lays it out."""
    a, l = np.meshgrid(alphas, lams)
    return dict(alpha=np.repeat(a.ravel(), runs), lam=np.repeat(l.ravel(), runs),
                rows=np.tile(np.arange(runs), a.size))


@pytest.mark.bitwise
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n_states, gamma, bound", [(5, 1.0, 10.0), (7, 0.9, None), (19, 1.0, 10.0)])
def test_kernel_gives_the_general_path_floats_on_a_grid_with_diverging_rows(method, n_states, gamma, bound):
    mdp = random_walk(n_states)
    ep = sample_episodes(mdp, seed_streams(n_states, 12), 6)     # 12 runs: the targets in groups by length
    hyper = dict(grid(12, [0.0, 0.1, 0.5, 1.0, 2.5, 1e150], [0.0, 0.5, 0.9, 1.0]), gamma=gamma, on_divergence="mark")
    with divergence_bound(bound if bound is not None else np.inf):
        fast, slow = both(method, ep, mdp.one_hot_features(), **hyper)
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
    assert (fast.diverged_at >= 0).any() and (fast.diverged_at < 0).sum() >= 144
    np.testing.assert_array_equal(bits(fast.weights), bits(slow.weights))


def cut(ep, caps, gamma):
    """``ep`` with the episodes of seed ``b`` cut after ``caps[b]`` steps: a cut episode ends on a
    non-terminal state, its last discount ``gamma`` (it bootstraps on that state's value)."""
    states, rewards, discounts, mask = ep.states.copy(), ep.rewards.copy(), ep.discounts.copy(), ep.mask.copy()
    lengths = np.minimum(ep.lengths, caps[:, None])
    past = np.arange(ep.shape[2]) >= lengths[..., None]
    rewards[past], discounts[past], mask[past] = 0.0, 0.0, False
    states[..., 1:][past] = ep.n_states
    b, e = np.nonzero(ep.lengths > caps[:, None])
    discounts[b, e, caps[b] - 1] = gamma
    states[b, e, caps[b]] = ep.states[b, e, caps[b]]
    return Episodes(states, states.copy(), rewards, discounts, mask, lengths, ep.n_states, ep.n_obs)


@pytest.mark.bitwise
@pytest.mark.parametrize("n_runs, caps", [(2, [12, 30]), (9, [6, 4, 9]), (30, [9, 3, 15, 30])])
def test_lambda_return_kernel_on_episodes_cut_before_their_end_as_the_episode_kernel(n_runs, caps):
    """Episodes that end without a terminal transition: every row's recursion runs to the longest episode
    of the batch, as the episode kernel's (``td.lambda_return_episodes``) window, with its floats. (The
    step factory's window is the longest of the rows ending at the same step of their streams, so a cut
    row's last target there depends on which rows end with it; no test compares the two here.)"""
    mdp = random_walk(9)
    caps = np.resize(caps, n_runs)
    ep = cut(sample_episodes(mdp, seed_streams(n_runs + 100, n_runs), 5), caps, 0.9)
    cut_short = (ep.lengths == caps[:, None]) & (ep.lengths < ep.lengths.max(axis=0))   # shorter than the longest
    assert cut_short.any()
    hyper = grid(n_runs, [0.0, 0.2, 0.7, 3.0], [0.0, 0.6, 1.0])
    phi = mdp.one_hot_features()
    with divergence_bound(10.0):
        fast, _ = both("lambda_return", ep, phi, gamma=0.9, on_divergence="mark", **hyper)
        episodes = lambda_return_episodes(ep.select(hyper["rows"]), phi, 0.0, hyper["alpha"], hyper["lam"], "mark")
    np.testing.assert_array_equal(fast.diverged_at, episodes.diverged_at)
    assert (fast.diverged_at >= 0).any() and (fast.diverged_at < 0).any()
    np.testing.assert_array_equal(bits(fast.weights), bits(episodes.weights))


def test_end_aligned_counts_each_rows_steps_from_its_end_longest_first():
    lengths = np.array([2, 0, 4, 2, 1])
    u, t, off = end_aligned(lengths)
    assert off.tolist() == [0, 4, 7, 8, 9]
    assert u.tolist() == [2, 0, 3, 4, 2, 0, 3, 2, 2]
    assert t.tolist() == [3, 1, 1, 0, 2, 0, 0, 1, 0]
    assert end_aligned(np.zeros(3, dtype=np.int64))[2].tolist() == [0]


@pytest.mark.bitwise
def test_targets_are_lambda_returns_of_each_rows_own_episode():
    """Rows of different lengths, non-finite values included: each row's targets are ``lambda_returns`` of
    its own steps, bit for bit."""
    rng = np.random.default_rng(3)
    lengths, A = np.array([5, 1, 7, 3, 7, 2]), 4
    T = int(lengths.max())
    R, D, V = rng.normal(size=(6, T)), rng.choice([0.0, 0.9, 1.0], size=(6, T)), rng.normal(size=(6, T, A)) * 1e3
    V[2, 3, 1], V[4, 6, 0], V[0, 0, 2] = np.inf, np.nan, -np.inf
    lam = rng.choice([0.0, 0.3, 0.95, 1.0], size=(6, A))
    u, t, off = end_aligned(lengths)
    order = u[:off[1]]
    G = np.empty((u.size, A))
    with np.errstate(invalid="ignore", over="ignore"):
        _targets(V[u, t], R[u, t][:, None], D[u, t][:, None], lam[order], off, G, np.empty((6, A)))
        for row, n in enumerate(lengths):
            want = lambda_returns(R[row, :n], D[row, :n], V[row, :n].T, lam[row][:, None])   # (A, n)
            np.testing.assert_array_equal(bits(G[u == row][np.argsort(t[u == row])]), bits(want.T))


@pytest.mark.bitwise
@pytest.mark.parametrize("method", METHODS)
def test_kernel_on_an_irregular_grid_and_without_rows(method):
    """Runs with different numbers of learner rows (padding cells in the grid), and one row per data row."""
    mdp = random_walk(7)
    ep = sample_episodes(mdp, seed_streams(11, 5), 5)
    phi = mdp.one_hot_features()
    rows = np.array([4, 0, 0, 2, 2, 2, 2, 0, 4, 1])
    hyper = dict(alpha=np.array([0.1, 0.2, 0.3, 0.05, 0.4, 0.4, 1e150, 0.1, 0.7, 0.3]),
                 lam=np.array([0.9, 0.0, 0.9, 0.5, 0.5, 0.8, 0.5, 0.9, 1.0, 0.3]), gamma=0.95, on_divergence="mark")
    fast, slow = both(method, ep, phi, rows=rows, **hyper)
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
    assert fast.diverged_at[6] >= 0 and (fast.diverged_at < 0).sum() == 9
    np.testing.assert_array_equal(bits(fast.weights), bits(slow.weights))
    fast, slow = both(method, ep, phi, alpha=0.3, lam=0.7, gamma=1.0)
    np.testing.assert_array_equal(bits(fast.weights), bits(slow.weights))


@pytest.mark.bitwise
@pytest.mark.parametrize("method", METHODS)
def test_kernel_with_aliased_states_on_one_column(method):
    """Two states share a column (a one-hot table of observations): the column's updates stay in time order."""
    mdp = random_walk(7)
    ep = sample_episodes(mdp, seed_streams(3, 3), 6)
    phi = np.zeros((8, 6))
    phi[np.arange(7), [0, 1, 2, 3, 2, 4, 5]] = 1.0          # states 2 and 4 look the same
    hyper = dict(grid(3, [0.05, 0.3, 0.9], [0.0, 0.8, 1.0]), gamma=1.0, on_divergence="mark")
    fast, slow = both(method, ep, phi, **hyper)
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
    np.testing.assert_array_equal(bits(fast.weights), bits(slow.weights))


@pytest.mark.bitwise
def test_true_online_kernel_on_a_stream():
    mdp = random_walk(9)
    stream = sample_episodes(mdp, seed_streams(4, 3), 5).as_streams()
    hyper = dict(grid(3, [0.1, 0.6, 40.0], [0.3, 0.95]), gamma=1.0, on_divergence="mark")
    with divergence_bound(10.0):
        fast, slow = both("true_online_td_lambda", stream, mdp.one_hot_features(), **hyper)
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
    assert (fast.diverged_at >= 0).any()
    np.testing.assert_array_equal(bits(fast.weights), bits(slow.weights))


@pytest.mark.parametrize("method", METHODS)
def test_kernel_names_the_learner_row_and_episode_that_diverged(method):
    mdp = random_walk(7)
    ep = sample_episodes(mdp, seed_streams(2, 3), 8)
    hyper = dict(alpha=np.array([0.1, 0.1, 0.1, 1e150, 0.1]), lam=np.full(5, 0.9), gamma=1.0,
                 rows=np.array([2, 0, 1, 2, 0]))
    with pytest.raises(DivergenceError) as fast:
        run(method, ep, mdp.one_hot_features(), **hyper)
    with pytest.raises(DivergenceError) as slow:
        run(method, ep, mdp.one_hot_features(), kernels=False, **hyper)
    assert fast.value.seed == slow.value.seed == 3
    assert fast.value.episode == slow.value.episode


def test_kernels_decline_features_that_are_not_one_hot():
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(0, 2), 2)
    phi = mdp.one_hot_features() * 0.5
    for method in METHODS:
        learner = get_learner(method)
        inp = _input(learner, ep, phi, 0.0, 1.0, None, None, "raise", 16, None, None, 0, None, None, {})
        assert pick_kernel(learner, inp)[0] is not KERNEL[method]


def test_visit_order_numbers_each_rows_visits_of_a_column_in_time_order():
    cols = np.array([[0, 1, 0, 0, 2],
                     [3, 3, 1, 9, 9]])
    u, c, t, bounds = visit_order(cols, np.array([5, 3]))
    ranks = np.repeat(np.arange(bounds.size - 1), np.diff(bounds))
    got = sorted(zip(u.tolist(), t.tolist(), c.tolist(), ranks.tolist()))
    assert got == [(0, 0, 0, 0), (0, 1, 1, 0), (0, 2, 0, 1), (0, 3, 0, 2), (0, 4, 2, 0),
                   (1, 0, 3, 0), (1, 1, 3, 1), (1, 2, 1, 0)]
    for k in range(bounds.size - 1):                         # one visit of a (row, column) per number
        pairs = list(zip(u[bounds[k]:bounds[k + 1]].tolist(), c[bounds[k]:bounds[k + 1]].tolist()))
        assert len(pairs) == len(set(pairs))


# ---- streams with per-visit one-hot features ---------------------------------------------------------------------
VISIT_METHODS = (("td0", {}), ("td_lambda", {}), ("td_lambda", {"trace": "replacing"}), ("true_online_td_lambda", {}))


def ubits(a):
    return np.ascontiguousarray(a).view(np.uint64)


def visit_runs(method, stream, bound, rows, **kw):
    """The kernel's output and the general path's on ``stream`` (features None); checks that the
    learner's one-hot index kernel is the one the driver picks."""
    learner = get_learner(method)
    given = {k: v for k, v in kw.items() if k in learner.defaults}
    inp = _input(learner, stream, None, kw.get("w0", 0.0), kw.get("gamma"), None, rows, "mark", 16, None, None, 0,
                 None, None, given)
    kernel, why = pick_kernel(learner, inp)
    assert kernel is learner.kernels[0] and kernel.name == "one-hot index", why
    with divergence_bound(bound):
        return (run(method, stream, rows=rows, on_divergence="mark", **kw),
                run(method, stream, rows=rows, on_divergence="mark", kernels=False, **kw))


def shuffled_grid(seeds, alphas, lams, seed):
    """Every (lambda, alpha) on every seed, the learner rows in a random order (rows repeated, out of order)."""
    g = grid(seeds, alphas, lams)
    order = np.random.default_rng(seed).permutation(g["rows"].size)
    return {k: v[order] for k, v in g.items()}


def assert_same(fast, slow):
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
    np.testing.assert_array_equal(ubits(fast.weights), ubits(slow.weights))


@pytest.mark.bitwise
@pytest.mark.parametrize("method, fixed", VISIT_METHODS)
@pytest.mark.parametrize("task, length, episodes", [("random_walk", 19, 25), ("rvf_ychain", None, None),
                                                    ("two_corridors", None, None)])
def test_index_kernels_on_per_visit_one_hot_features_of_the_suites_tasks(method, fixed, task, length, episodes):
    """The suite's tabular tasks (per-visit features one-hot of the state, two states on one column in
    rvf_ychain and two_corridors; the task's divergence bound): several step sizes and lambdas on
    shared seeds, rows repeated and out of order, the large step sizes diverging."""
    t = make_task(task, length) if length else make_task(task)
    stream = sample_feature_streams(t, seed=4, seeds=3, episodes=episodes)
    hyper = shuffled_grid(3, [0.01, 0.2, 0.8, 5.0, 40.0], [0.0, 0.6, 1.0] if method != "td0" else [0.9], 1)
    if method == "td0":
        del hyper["lam"]
    fast, slow = visit_runs(method, stream, t.divergence_bound, hyper.pop("rows"), **fixed, **hyper)
    assert_same(fast, slow)
    assert (fast.diverged_at >= 0).any() and (fast.diverged_at < 0).any()


def walk_stream(seeds=3, episodes=8, n=9):
    """A random walk's streams with per-visit features one-hot of the state (as the suite's tasks)."""
    stream = sample_episodes(random_walk(n), seed_streams(n, seeds), episodes).as_streams()
    eye = np.eye(n + 1)[:, :n]                                 # row n: the terminal state, zero features
    x, x_next = eye[stream.states], eye[stream.next_states]
    return TransitionStream(stream.states, stream.next_states, stream.rewards, stream.terminated, stream.starts,
                            stream.valid, stream.discounts, x=x, x_next=x_next, n_states=n, gamma=1.0)


def with_fields(stream, **fields):
    """``stream`` with some of its arrays replaced (checked again)."""
    names = ("states", "next_states", "rewards", "terminated", "starts", "valid", "discounts", "x", "x_next",
             "n_states", "gamma")
    return TransitionStream(**{k: fields.get(k, getattr(stream, k)) for k in names})


@pytest.mark.bitwise
@pytest.mark.parametrize("method, fixed", VISIT_METHODS)
@pytest.mark.parametrize("check_every, gamma, stored", [(1, 0.9, False), (5, 1.0, True), (16, 0.8, False),
                                                       (10**6, 1.0, True)])
def test_index_kernels_on_per_visit_features_with_gamma_and_without_stored_discounts(method, fixed, check_every,
                                                                                     gamma, stored):
    """gamma < 1, discounts not stored (the general path's ``gamma * ~terminated``), rows sharing a seed, w0
    (F,), checks every ``check_every`` transitions (or only after the last), a bound on the weights that
    some rows pass."""
    stream = walk_stream()
    stream = stream if stored else with_fields(stream, discounts=None)
    hyper = shuffled_grid(3, [0.05, 0.5, 3.0, 1e150], [0.3, 0.9], 2)
    if method == "td0":
        del hyper["lam"]
    w0 = np.linspace(0.1, 0.5, stream.n_features)
    fast, slow = visit_runs(method, stream, 4.0, hyper.pop("rows"), gamma=gamma, check_every=check_every, w0=w0,
                            **fixed, **hyper)
    assert_same(fast, slow)
    assert (fast.diverged_at >= 0).any() and (fast.diverged_at < 0).any()


@pytest.mark.bitwise
@pytest.mark.parametrize("method, fixed", VISIT_METHODS)
def test_index_kernels_count_episodes_as_the_general_path(method, fixed):
    """An episode that starts without the previous one terminating (a start mid-stream): the snapshots
    are taken after each terminated transition, numbered as the general path numbers them (the slots
    it never writes, past each row's last terminated episode, are not compared)."""
    stream = walk_stream(seeds=3, episodes=6)
    starts = stream.starts.copy()
    starts[[0, 2], [3, 5]] = True                            # inside an episode of rows 0 and 2
    assert not stream.terminated[[0, 2], [2, 4]].any()
    stream = with_fields(stream, starts=starts)
    hyper = shuffled_grid(3, [0.1, 0.7, 30.0], [0.5, 1.0], 3)
    if method == "td0":
        del hyper["lam"]
    rows = hyper.pop("rows")
    fast, slow = visit_runs(method, stream, 5.0, rows, **fixed, **hyper)
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
    assert (fast.diverged_at >= 0).any() and (fast.diverged_at < 0).any()
    ended = stream.last.sum(axis=1)[rows]
    for b, n in enumerate(ended):
        np.testing.assert_array_equal(ubits(fast.weights[b, :n + 1]), ubits(slow.weights[b, :n + 1]))


@pytest.mark.parametrize("method, fixed", VISIT_METHODS)
@pytest.mark.parametrize("same_seeds", [False, True])
def test_index_kernels_on_per_visit_features_raise_the_general_paths_error(method, fixed, same_seeds):
    """The first learner row to diverge, in its episode; of two that diverge at the same step (the same
    episodes: learner rows 2 and 4 read seeds 1 and 0), the lower."""
    stream = walk_stream(seeds=3, episodes=10)
    stream = stream.select([0, 0, 0]) if same_seeds else stream
    kw = dict(alpha=np.array([0.1, 0.1, 40.0, 0.1, 40.0 if same_seeds else 30.0]), rows=np.array([2, 0, 1, 1, 0]),
              **fixed)
    if method != "td0":
        kw["lam"] = np.full(5, 0.9)
    errors = []
    for kernels in (True, False):
        with pytest.raises(DivergenceError) as err, divergence_bound(5.0):
            run(method, stream, kernels=kernels, **kw)
        errors.append((err.value.method, err.value.seed, err.value.episode, str(err.value)))
    assert errors[0] == errors[1]
    assert not same_seeds or errors[0][1] == 2


@pytest.mark.parametrize("method, fixed", VISIT_METHODS)
def test_index_kernels_decline_streams_whose_features_are_not_one_hot_of_the_state(method, fixed):
    """Noisy features, one visit of a state on another column, a zero feature vector at a visited state,
    w0 with -0.0: the general path runs (the kernel declines, saying why)."""
    learner = get_learner(method)

    def kernel(stream, w0=0.0):
        return pick_kernel(learner, _input(learner, stream, None, w0, 1.0, None, None, "mark", 16, None, None, 0,
                                           None, None, fixed))
    noisy = sample_feature_streams(make_task("ychain", 5), seed=0, seeds=2)
    stream = walk_stream()
    x = stream.x.copy()
    x[1, 4] = np.roll(x[1, 4], 1)                            # one visit of a state on another column
    zero = stream.x.copy()
    zero[stream.states == 3] = 0.0                           # state 3 has no features
    zero_next = np.where((stream.next_states == 3)[..., None], 0.0, stream.x_next)
    for st, w0, why in [(noisy, 0.0, "not one-hot"), (with_fields(stream, x=x), 0.0, "not one-hot"),
                        (with_fields(stream, x=zero, x_next=zero_next), 0.0, "zero feature vector"),
                        (stream, np.where(np.arange(9) == 2, -0.0, 0.5), "-0.0")]:
        k, reasons = kernel(st, w0)
        assert k is None and why in reasons[0], reasons
        kw = dict(w0=w0, gamma=1.0, alpha=np.array([0.1, 0.5]), rows=np.array([1, 0]), **fixed)
        assert_same(run(method, st, **kw), run(method, st, kernels=False, **kw))
    assert kernel(stream)[0] is learner.kernels[0]
