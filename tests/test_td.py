"""The classic TD learners: forward/backward-view equivalences, batching, input errors, divergence."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular import evaluate
from rvf_tabular.processes.envs import random_episodic_chain, random_walk, y_chain
from rvf_tabular.core.errors import DivergenceError, divergence_bound
from rvf_tabular.core.returns import lambda_returns
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from tests.learner_calls import lambda_return, td0, td_lambda, true_online_td_lambda
from rvf_tabular.learners import run
from rvf_tabular.learners.td import lambda_return_targets, td_lambda_step


def _random_problem(seed, n=5, F=4, episodes=3):
    rng = np.random.default_rng(seed)
    mdp = random_episodic_chain(n, rng, p_terminate=0.3, gamma=float(rng.uniform(0.5, 1.0)))
    phi = np.vstack([rng.standard_normal((n, F)), np.zeros((1, F))])
    ep = sample_episodes(mdp, seed_streams(seed, 1), episodes)
    return mdp, phi, ep


def _online_lambda_return_forward_view(ep, phi, w0, alpha, lam, gamma):
    """The online lambda-return algorithm (Sutton & Barto, section 12.4), by brute force.

    For each horizon h the episode's updates are redone from its start with the truncated
    lambda-returns G^lambda_{t:h}; an n-step return bootstraps on x_{t+n} . w_{t+n-1}, where w_k is
    the final weight vector of horizon k.
    """
    w_start = w0.copy()
    for e in range(ep.shape[1]):
        L = int(ep.lengths[0, e])
        X = phi[ep.states[0, e, : L + 1]]
        r = ep.rewards[0, e, :L]
        d = ep.discounts[0, e, :L]
        w_final = [w_start.copy()]  # w_final[k] = w^k_k
        for h in range(1, L + 1):
            def n_step(t, n):
                acc, disc = 0.0, 1.0
                for k in range(t, t + n):
                    acc += disc * r[k]
                    disc *= d[k]
                return acc + disc * X[t + n] @ w_final[t + n - 1]
            w = w_start.copy()
            for t in range(h):
                m = h - t
                G = sum((1 - lam) * lam ** (n - 1) * n_step(t, n) for n in range(1, m)) + lam ** (m - 1) * n_step(t, m)
                w = w + alpha * (G - X[t] @ w) * X[t]
            w_final.append(w)
        w_start = w_final[-1]
    return w_start


@settings(max_examples=25)
@given(seed=st.integers(0, 2**31), lam=st.floats(0.0, 1.0), alpha=st.floats(0.01, 0.3))
def test_true_online_td_lambda_equals_the_online_lambda_return_forward_view(seed, lam, alpha):
    mdp, phi, ep = _random_problem(seed)
    w0 = np.random.default_rng(seed + 1).standard_normal(phi.shape[1])
    got = true_online_td_lambda(ep, phi, w0, alpha=alpha, lam=lam, gamma=mdp.gamma).weights[0, -1]
    want = _online_lambda_return_forward_view(ep, phi, w0, alpha, lam, mdp.gamma)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


@settings(max_examples=40)
@given(seed=st.integers(0, 2**31), lam=st.floats(0.0, 1.0))
def test_summed_accumulating_td_lambda_updates_equal_offline_lambda_return_updates(seed, lam):
    mdp, phi, ep = _random_problem(seed, episodes=1)
    w = np.random.default_rng(seed + 2).standard_normal((1, phi.shape[1]))
    X, R, D, M = phi[ep.states[:, 0]], ep.rewards[:, 0], ep.discounts[:, 0], ep.mask[:, 0]
    alpha, decay = np.ones(1), np.full(1, mdp.gamma * lam)
    backward, z = np.zeros_like(w), np.zeros_like(w)
    for t in range(ep.shape[2]):
        w_new, z = td_lambda_step(w, z, X[:, t], R[:, t], D[:, t], X[:, t + 1], alpha, decay, M[:, t])
        backward += w_new - w  # weights held fixed: only the increments are summed
    G = lambda_return_targets(w, X, R, D, np.full(1, lam))
    v = np.einsum("btf,bf->bt", X[:, :-1], w)
    forward = np.einsum("bt,btf->bf", np.where(M, G - v, 0.0), X[:, :-1])
    np.testing.assert_allclose(backward, forward, rtol=1e-9, atol=1e-9)


def test_td0_is_td_lambda_with_lambda_zero_and_hand_computed_first_episode():
    mdp = y_chain()
    ep = sample_episodes(mdp, seed_streams(0, 3), 4)
    phi = mdp.one_hot_features()
    a = td0(ep, phi, 0.0, alpha=0.5).weights
    b = td_lambda(ep, phi, 0.0, alpha=0.5, lam=0.0, gamma=mdp.gamma).weights
    np.testing.assert_allclose(a, b, atol=1e-15)
    # Episode 1 from zero values: only the last state's observation moves, by alpha * reward.
    last = ep.states[:, 0, 5]
    w1 = a[:, 1]
    for b_ in range(3):
        expect = np.zeros(phi.shape[1])
        expect[mdp.obs[last[b_]]] = 0.5 * (1.0 if last[b_] == 5 else -1.0)
        np.testing.assert_array_equal(w1[b_], expect)


def test_tabular_lambda_return_with_lambda_one_moves_each_visit_towards_the_return():
    mdp = y_chain()
    ep = sample_episodes(mdp, seed_streams(1, 1), 1)
    w = lambda_return(ep, mdp.one_hot_features(), 0.0, alpha=0.5, lam=1.0).weights[0, 1]
    G = lambda_returns(ep.rewards[0, 0], ep.discounts[0, 0], np.zeros(6), 1.0)
    states = ep.states[0, 0, :6]
    np.testing.assert_allclose(w[mdp.obs[states]], 0.5 * G, atol=1e-15)


@pytest.mark.parametrize("method, hyper", [("td0", {}), ("td_lambda", dict(lam=0.8)),
                                           ("td_lambda", dict(lam=0.8, trace="replacing")),
                                           ("true_online_td_lambda", dict(lam=0.8)),
                                           ("lambda_return", dict(lam=0.8))])
@pytest.mark.bitwise
def test_running_seeds_in_a_batch_gives_exactly_what_each_seed_gives_alone(method, hyper):
    """Bit-identical on any machine: with one-hot features every dot product has one nonzero term (exact
    in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS."""
    mdp = random_walk(19)
    ep = sample_episodes(mdp, seed_streams(11, 4), 5)
    phi = mdp.one_hot_features()
    fn = dict(td0=td0, td_lambda=td_lambda, true_online_td_lambda=true_online_td_lambda,
              lambda_return=lambda_return)[method]
    kw = dict(hyper, alpha=0.3)
    if method in ("td_lambda", "true_online_td_lambda"):
        kw["gamma"] = mdp.gamma
    batch = fn(ep, phi, 0.0, **kw).weights
    for i in range(4):
        alone = sample_episodes(mdp, [seed_streams(11, 4)[i]], 5)
        np.testing.assert_array_equal(fn(alone, phi, 0.0, **kw).weights[0], batch[i])
    r1 = evaluate(mdp, method, episodes=5, seeds=4, seed=11, alpha=0.3, **hyper)
    r2 = evaluate(mdp, method, episodes=5, seeds=2, seed=11, alpha=0.3, **hyper)
    np.testing.assert_array_equal(r1.values[:2], r2.values)


def test_replacing_and_accumulating_traces_differ_only_on_revisits():
    mdp = y_chain()  # no state is revisited within an episode
    ep = sample_episodes(mdp, seed_streams(0, 2), 10)
    phi = mdp.one_hot_features()
    acc = td_lambda(ep, phi, alpha=0.3, lam=0.9, gamma=0.9).weights
    rep = td_lambda(ep, phi, alpha=0.3, lam=0.9, gamma=0.9, trace="replacing").weights
    np.testing.assert_allclose(acc, rep, atol=1e-15)
    walk = random_walk(5, 0.0, 1.0)
    ep = sample_episodes(walk, seed_streams(0, 2), 10)
    acc = td_lambda(ep, walk.one_hot_features(), alpha=0.3, lam=0.9, gamma=1.0).weights
    rep = td_lambda(ep, walk.one_hot_features(), alpha=0.3, lam=0.9, gamma=1.0, trace="replacing").weights
    assert np.abs(acc - rep).max() > 1e-3


@pytest.mark.parametrize("method", ["td0", "td_lambda", "true_online_td_lambda", "lambda_return"])
def test_learners_converge_towards_true_values_on_the_random_walk(method):
    hyper = {} if method == "td0" else dict(lam=0.5)
    res = evaluate(random_walk(5, 0.0, 1.0), method, episodes=500, seeds=8, seed=0, alpha=0.03, **hyper)
    err = res.rms_error()
    # With a constant step size the error settles at a noise floor, here about a tenth of the start.
    assert err[:, -100:].mean() < 0.15 * err[:, 0].mean()


@pytest.mark.parametrize("kwargs, match", [
    (dict(alpha=-0.1), "alpha"), (dict(alpha=0.1, lam=1.5), "lam"), (dict(alpha=0.1, lam=-0.2), "lam"),
])
def test_bad_hyper_parameters_name_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        evaluate(random_walk(5), "td_lambda", episodes=2, **kwargs)


def test_unknown_method_and_unknown_option_are_rejected():
    with pytest.raises(ValueError, match="method must be one of"):
        evaluate(random_walk(5), "sarsa", episodes=2)
    with pytest.raises(ValueError, match="does not take"):
        evaluate(random_walk(5), "td0", episodes=2, trace="replacing")
    with pytest.raises(ValueError, match="trace"):
        evaluate(random_walk(5), "td_lambda", episodes=2, trace="dutch")


def test_divergence_raises_naming_method_seed_and_episode():
    phi_rng = np.random.default_rng(0)
    walk = random_walk(19)
    feats = np.vstack([phi_rng.uniform(1, 2, (19, 3)), np.zeros((1, 3))])
    with pytest.raises(DivergenceError, match=r"td_lambda diverged .* seed \d+ in episode \d+"):
        evaluate(walk, "td_lambda", episodes=50, seeds=3, alpha=50.0, lam=0.9, features=feats)
    res = evaluate(walk, "td_lambda", episodes=50, seeds=3, alpha=50.0, lam=0.9, features=feats,
                   on_divergence="mark")
    assert np.all(res.diverged_at >= 0)
    assert np.all(np.isfinite(res.values))


@pytest.mark.parametrize("method, kw", [("td0", {}), ("td_lambda", {"trace": "accumulating"}),
                                        ("td_lambda", {"trace": "replacing"})])
@pytest.mark.bitwise
def test_one_hot_index_path_gives_the_same_floats_as_the_feature_vector_path(method, kw):
    """Bit-identical on any machine: with one-hot features every dot product has one nonzero term (exact
    in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS. The index path reads w[s]: the one nonzero term."""
    mdp = random_walk(7)
    ep = sample_episodes(mdp, seed_streams(5, 4), 6)
    phi = mdp.one_hot_features()
    rows = np.tile(np.arange(4), 6)                       # 6 (alpha, lambda) settings on shared episodes
    hyper = dict(alpha=np.repeat([0.0, 0.1, 0.5, 1.0, 3.0, 1e150], 4), on_divergence="mark", rows=rows, gamma=1.0, **kw)
    if method == "td_lambda":
        hyper.update(lam=np.tile([0.0, 0.5, 0.9, 1.0], 6))
    fast = run(method, ep, phi, **hyper)                  # the one-hot index kernel
    slow = run(method, ep, phi, kernels=False, **hyper)   # the general path: the step factory
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
    assert (fast.diverged_at >= 0).any() and (fast.diverged_at < 0).any()
    np.testing.assert_array_equal(fast.weights, slow.weights)
    alone = run(method, ep.select([2]), phi, **{**hyper, "rows": None, "alpha": hyper["alpha"][6],
                                                **({"lam": hyper["lam"][6]} if "lam" in hyper else {})})
    np.testing.assert_array_equal(alone.weights[0], slow.weights[6])


def test_trace_groups_lay_rows_sharing_an_episode_and_a_lambda_on_one_trace():
    from rvf_tabular.learners.index import trace_groups
    run = np.array([3, 0, 3, 0, 3, 1])
    decay = np.array([0.5, 0.5, 0.5, 0.9, 0.9, 0.5])
    runs, slot, L, A = trace_groups(run, decay)
    assert runs.tolist() == [0, 1, 3] and (L, A) == (2, 2)
    # run 0: lambda 0.5 -> group 0, 0.9 -> group 1; run 1: one group; run 3: 0.5 twice, 0.9 once
    assert slot.tolist() == [(2 * L + 0) * A + 0, (0 * L + 0) * A, (2 * L + 0) * A + 1, (0 * L + 1) * A,
                             (2 * L + 1) * A, (1 * L + 0) * A]
    assert np.unique(slot).size == run.size
    runs, slot, L, A = trace_groups(run, None)              # TD(0): one group per run
    assert (L, A) == (1, 3) and np.unique(slot).size == run.size


@pytest.mark.bitwise
@pytest.mark.parametrize("method", ["td0", "td_lambda"])
def test_index_path_on_an_irregular_grid_gives_the_feature_vector_floats(method):
    """Runs with different numbers of learner rows and lambdas (padding in the trace grid).

    Bit-identical on any machine: with one-hot features every dot product has one nonzero term
    (exact in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS.
    """
    mdp = random_walk(7)
    ep = sample_episodes(mdp, seed_streams(11, 5), 5)
    phi = mdp.one_hot_features()
    rows = np.array([4, 0, 0, 2, 2, 2, 2, 0, 4, 1])
    hyper = dict(alpha=np.array([0.1, 0.2, 0.3, 0.05, 0.4, 0.4, 1e150, 0.1, 0.7, 0.3]), on_divergence="mark", rows=rows,
                 gamma=0.95)
    if method == "td_lambda":
        hyper.update(lam=np.array([0.9, 0.0, 0.9, 0.5, 0.5, 0.8, 0.5, 0.9, 1.0, 0.3]))
    fast = run(method, ep, phi, **hyper)
    slow = run(method, ep, phi, kernels=False, **hyper)
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
    np.testing.assert_array_equal(fast.weights, slow.weights)
    if method == "td_lambda":
        assert (fast.diverged_at >= 0).any()                # the step size 1e150 row overflows, the rest learn
        assert (fast.diverged_at < 0).sum() >= 8


def test_index_path_names_the_learner_row_that_diverged():
    mdp = random_walk(7)
    ep = sample_episodes(mdp, seed_streams(2, 3), 20)
    rows = np.array([2, 0, 1, 2, 0])
    hyper = dict(alpha=np.array([0.1, 0.1, 0.1, 30.0, 0.1]), lam=np.full(5, 0.9), gamma=1.0, rows=rows)
    with pytest.raises(DivergenceError) as fast:
        run("td_lambda", ep, mdp.one_hot_features(), **hyper)
    with pytest.raises(DivergenceError) as slow:
        run("td_lambda", ep, mdp.one_hot_features(), kernels=False, **hyper)
    assert fast.value.seed == slow.value.seed == 3
    assert fast.value.episode == slow.value.episode


@pytest.mark.bitwise
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_rows=st.integers(1, 12), trace=st.sampled_from(["accumulating", "replacing"]))
def test_index_path_equals_the_feature_path_on_any_row_layout(seed, n_rows, trace):
    """Any assignment of learner rows to episode rows, lambdas (with repeats) and step sizes.

    Bit-identical on any machine: with one-hot features every dot product has one nonzero term
    (exact in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS.
    """
    rng = np.random.default_rng(seed)
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(seed, 3), 3)
    rows = rng.integers(0, 3, n_rows)
    lam = rng.choice([0.0, 0.5, 0.9, 1.0], n_rows)
    alpha = rng.choice([0.0, 0.05, 0.3, 1.0], n_rows)
    kw = dict(alpha=alpha, lam=lam, gamma=0.9, trace=trace, rows=rows, on_divergence="mark")
    fast = run("td_lambda", ep, mdp.one_hot_features(), **kw)
    slow = run("td_lambda", ep, mdp.one_hot_features(), kernels=False, **kw)
    np.testing.assert_array_equal(fast.weights, slow.weights)
    np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)


@pytest.mark.bitwise
def test_index_path_on_a_table_checks_divergence_every_check_every_transitions():
    """TD(lambda)'s one-hot kernel on a feature table applies the divergence rule at the general path's
    checks: on a grid where a finite bound is crossed, every ``check_every`` gives the general path's
    floats and ``diverged_at``, and the cadence matters there (16 and 32 mark some row differently)."""
    mdp = random_walk(19)
    ep = sample_episodes(mdp, seed_streams(3, 10), 10)
    phi = mdp.one_hot_features()
    alphas, lams = np.linspace(0.0, 2.0, 11), [0.0, 0.8, 0.95, 1.0]
    hyper = dict(alpha=np.tile(np.repeat(alphas, 10), len(lams)), lam=np.repeat(lams, alphas.size * 10),
                 rows=np.tile(np.arange(10), alphas.size * len(lams)), on_divergence="mark", gamma=1.0)
    marked = {}
    with divergence_bound(1.2):
        for every in (1, 16, 32):
            fast = run("td_lambda", ep, phi, check_every=every, **hyper)
            slow = run("td_lambda", ep, phi, check_every=every, kernels=False, **hyper)
            np.testing.assert_array_equal(fast.diverged_at, slow.diverged_at)
            np.testing.assert_array_equal(fast.weights.view(np.int64), slow.weights.view(np.int64))
            marked[every] = fast.diverged_at
    assert (marked[32] >= 0).any() and (marked[32] < 0).any()
    assert not np.array_equal(marked[16], marked[32])
