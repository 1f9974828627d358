"""The peers' learners against their equations: hand-computed steps and the special cases.

Every learner runs through the one registry and driver (``learners.run``) on the one stream type; the names are the registry's: ``true_online`` is ``true_online_td_lambda``, ``lstd`` is
``lstd_lambda``, and the former stream-only RTD(0) / O-RTD(0) are ``rtd`` / ``ortd`` with ``lam=0``
(RTD(0)'s former default target ``bootstrap="v"`` is passed explicitly).
"""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.learner_calls import td_lambda, true_online_td_lambda
from rvf_tabular.core.errors import divergence_bound
from rvf_tabular.evaluate import run_task
from rvf_tabular.learners import learner_names
from rvf_tabular.learners import run as run_learner
from rvf_tabular.processes.tasks import _noise_streams, ptd_y_chain, random_walk_task, sample_feature_streams
from rvf_tabular.processes.sampling import TransitionStream, sample_episodes


def run(name, s, on_divergence="mark", **kw):
    """A learner of the registry on a stream of per-visit features, weights after each episode."""
    if name in ("rtd", "ortd"):
        kw = {"lam": 0.0, "bootstrap": "v", **kw}
    return run_learner(name, s, on_divergence=on_divergence, **kw)


def tiny_stream(gamma=0.9):
    """One seed, one episode s0 -> s1 -> s2 -> terminal with 2-d features and rewards 1, 0, 2."""
    x = np.array([[[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]])
    x_next = np.array([[[0.5, 0.5], [0.0, 1.0], [0.0, 0.0]]])
    return TransitionStream(states=np.array([[0, 1, 2]]), next_states=np.array([[1, 2, 3]]),
                            rewards=np.array([[1.0, 0.0, 2.0]]), terminated=np.array([[False, False, True]]),
                            starts=np.array([[True, False, False]]), valid=np.ones((1, 3), bool),
                            discounts=np.array([[gamma, gamma, 0.0]]), x=x, x_next=x_next, n_states=3, gamma=gamma)


def test_ptd_matches_hand_computed_trace_and_update():
    s, g, a = tiny_stream(), 0.9, 0.5
    beta = np.array([1.0, 0.25, 0.5])
    w, e = np.array([0.2, -0.1]), np.zeros(2)
    for t in range(3):
        x, xn = s.x[0, t], s.x_next[0, t]
        e = beta[t] * x + g * (1 - beta[t]) * e
        delta = s.rewards[0, t] + s.discounts[0, t] * w @ xn - w @ x
        w = w + a * delta * e
    out = run("ptd", s, alpha=a, beta=beta, w0=np.array([0.2, -0.1]))
    np.testing.assert_allclose(out.weights[0, -1], w, rtol=0, atol=1e-14)


def test_etd_matches_hand_computed_follow_on_emphasis_and_trace():
    s, g, a = tiny_stream(), 0.9, 0.3
    lam, interest = np.array([0.0, 1.0, 0.5]), np.array([0.5, 0.0, 2.0])
    w, e, F, Ms = np.zeros(2), np.zeros(2), 0.0, []
    for t in range(3):
        x, xn = s.x[0, t], s.x_next[0, t]
        F = g * F + interest[t]
        M = lam[t] * interest[t] + (1 - lam[t]) * F
        e = g * lam[t] * e + M * x
        w = w + a * (s.rewards[0, t] + s.discounts[0, t] * w @ xn - w @ x) * e
        Ms.append(M)
    out = run("etd", s, alpha=a, lam=lam, interest=interest)
    np.testing.assert_allclose(out.weights[0, -1], w, atol=1e-14)
    np.testing.assert_allclose(out.extras["emphasis"][0], Ms, atol=1e-15)
    np.testing.assert_allclose(Ms, [0.5, 0.0, 0.5 * 2.0 + 0.5 * (0.9 * 0.45 + 2.0)], atol=1e-15)


@pytest.mark.parametrize("gamma", [0.9, 0.5])
def test_td_lambda_sd_matches_a_hand_computed_discounted_trace(gamma):
    """Below gamma = 1 the trace decays by gamma lambda(s_t), not lambda(s_t) alone: e_t = gamma
    lambda_t e_{t-1} + x_t (every other test of td_lambda_sd runs at gamma = 1, where the two agree)."""
    s, a = tiny_stream(gamma), 0.4
    lam = np.array([0.3, 1.0, 0.6])
    w, e = np.array([0.5, -0.2]), np.zeros(2)
    for t in range(3):
        x, xn = s.x[0, t], s.x_next[0, t]
        e = gamma * lam[t] * e + x
        delta = s.rewards[0, t] + s.discounts[0, t] * w @ xn - w @ x
        w = w + a * delta * e
    out = run("td_lambda_sd", s, alpha=a, lam=lam, w0=np.array([0.5, -0.2]))
    np.testing.assert_allclose(out.weights[0, -1], w, rtol=0, atol=1e-14)
    # the trace after the second step, written out: e_1 = gamma * 1.0 * x_0 + x_1
    np.testing.assert_allclose(gamma * lam[1] * s.x[0, 0] + s.x[0, 1], [gamma + 0.5, 0.5], atol=1e-15)


@pytest.fixture(scope="module")
def walk():
    task = random_walk_task(9)
    return task, sample_feature_streams(task, seed=3, seeds=4, episodes=30)


@pytest.mark.bitwise
def test_ptd_with_beta_one_is_td0(walk):
    """Bit-identical on any machine: beta = 1 makes PTD's extra terms exact zeros, and both learners
    take the same row-wise np.einsum products (no BLAS)."""
    _, s = walk
    a = np.array([0.05, 0.1, 0.2, 0.4])
    np.testing.assert_array_equal(run("ptd", s, alpha=a, beta=1.0).weights, run("td0", s, alpha=a).weights)


def test_ortd_with_beta_one_is_td0(walk):
    _, s = walk
    for boot in ("v", "vbeta"):
        np.testing.assert_allclose(run("ortd", s, alpha=0.1, beta=1.0, bootstrap=boot).weights,
                                   run("td0", s, alpha=0.1).weights, atol=1e-14)


def test_rtd_with_beta_saturated_at_one_and_frozen_is_td0(walk):
    _, s = walk  # one-hot features: omega . x = 40 on every state, sigmoid(40) == 1.0 exactly
    out = run("rtd", s, alpha=0.1, alpha_beta=0.0, omega0=40.0)
    np.testing.assert_allclose(out.weights, run("td0", s, alpha=0.1).weights, atol=1e-14)


def test_etd_with_interest_one_and_lambda_one_is_td_one(walk):
    # lambda = 1: M_t = i(S_t) = 1, so e_t = gamma e_{t-1} + x_t, TD(1)'s trace.
    _, s = walk
    np.testing.assert_allclose(run("etd", s, alpha=0.05, lam=1.0, interest=1.0).weights,
                               run("td_lambda_sd", s, alpha=0.05, lam=1.0).weights, atol=1e-14)


def test_etd_follow_on_with_unit_interest_counts_steps_when_gamma_is_one(walk):
    # gamma = 1, i = 1: F_t = t + 1 and M_t = lambda + (1 - lambda)(t + 1) at step t of an episode.
    _, s = walk
    out = run("etd", s, alpha=0.0, lam=0.25, interest=1.0)
    t = np.where(s.valid, np.cumsum(s.valid, axis=1) - 1, 0)
    starts = np.maximum.accumulate(np.where(s.starts, np.arange(s.shape[1]), 0), axis=1)
    step_in_episode = np.arange(s.shape[1]) - starts
    expected = np.where(s.valid, 0.25 + 0.75 * (step_in_episode + 1), 0.0)
    np.testing.assert_allclose(out.extras["emphasis"], expected, atol=1e-12)
    assert t.shape == expected.shape


def test_state_dependent_lambda_constant_equals_td_lambda_of_td_module(walk):
    task, s = walk
    trans, _ = _noise_streams(3, 4)
    episodes = sample_episodes(task.mdp, trans, 30)
    ref = td_lambda(episodes, task.phi, alpha=0.1, lam=0.7, gamma=1.0)
    got = run("td_lambda_sd", s, alpha=0.1, lam=np.full(task.n_states, 0.7))
    np.testing.assert_allclose(got.weights, ref.weights, atol=1e-13)
    ref_to = true_online_td_lambda(episodes, task.phi, alpha=0.1, lam=0.7, gamma=1.0)
    np.testing.assert_allclose(run("true_online_td_lambda", s, alpha=0.1, lam=0.7).weights, ref_to.weights, atol=1e-13)


def _returns_regression(s, b, upto):
    """Least squares of the Monte Carlo returns on the features, over the first ``upto`` episodes."""
    X, G = [], []
    m = s.valid[b] & (s.episode[b] < upto)
    xs, rs, first = s.x[b][m], s.rewards[b][m], s.starts[b][m]
    starts = list(np.flatnonzero(first)) + [len(rs)]
    for i, j in zip(starts[:-1], starts[1:]):
        g = np.cumsum(rs[i:j][::-1])[::-1]
        X.append(xs[i:j])
        G.append(g)
    X, G = np.concatenate(X), np.concatenate(G)
    return np.linalg.lstsq(X, G, rcond=None)[0]


def test_lstd_one_is_the_monte_carlo_least_squares_solution(walk):
    # gamma = 1, lambda = 1: A = sum x_t x_t^T (the trace telescopes), b = sum x_t G_t.
    _, s = walk
    out = run("lstd_lambda", s, lam=1.0)
    for b in range(2):
        np.testing.assert_allclose(out.weights[b, -1], _returns_regression(s, b, s.n_episodes), atol=1e-9)


def test_lstd_zero_is_the_td_fixed_point_of_the_sample(walk):
    _, s = walk
    out = run("lstd_lambda", s, lam=0.0)
    b = 1
    m = s.valid[b]
    X, Xn, R, D = s.x[b][m], s.x_next[b][m], s.rewards[b][m], s.discounts[b][m]
    A = X.T @ (X - D[:, None] * Xn)
    w = out.weights[b, -1]
    np.testing.assert_allclose(A @ w, X.T @ R, atol=1e-9)  # the TD(0) fixed point of the data


@pytest.mark.bitwise
def test_a_seed_in_a_batch_equals_the_seed_alone():
    """Bit-identical on any machine: np.einsum (optimize=False, the default: no BLAS) reduces each row
    over its own feature axis with one loop for one length, so a row does not depend on the rows
    batched with it."""
    task = ptd_y_chain(5)
    big = sample_feature_streams(task, seed=11, seeds=5, episodes=20)
    alone = sample_feature_streams(task, seed=11, seeds=1, episodes=20)
    K = alone.shape[1]
    np.testing.assert_array_equal(big.x[0, :K], alone.x[0])
    for name, kw in [("ptd", dict(alpha=0.1, beta=task.params["beta"])),
                     ("etd", dict(alpha=0.3, lam=task.params["lam_etd"], interest=task.params["interest_variable"])),
                     ("rtd", dict(alpha=0.1, alpha_beta=0.5))]:
        np.testing.assert_array_equal(run(name, big, **kw).weights[0], run(name, alone, **kw).weights[0])


@pytest.mark.bitwise
def test_per_row_step_sizes_equal_separate_runs():
    """Bit-identical on any machine: np.einsum (optimize=False, the default: no BLAS) reduces each row
    over its own feature axis with one loop for one length, so a row does not depend on the rows
    batched with it."""
    task = ptd_y_chain(5)
    s = sample_feature_streams(task, seed=2, seeds=2, episodes=10)
    rows = s.select([0, 1, 0, 1])
    a = np.array([0.1, 0.1, 0.3, 0.3])
    both = run("ptd", rows, alpha=a, beta=task.params["beta"]).weights
    np.testing.assert_array_equal(both[2:], run("ptd", s, alpha=0.3, beta=task.params["beta"]).weights)


def test_divergence_is_marked_and_the_row_frozen_at_finite_weights():
    task = ptd_y_chain(5)
    s = sample_feature_streams(task, seed=0, seeds=2, episodes=100)
    with divergence_bound(1e6):
        out = run("etd", s, alpha=np.array([0.01, 50.0]), lam=task.params["lam_etd"], interest=1.0)
    assert out.diverged_at[0] == -1 and out.diverged_at[1] >= 0
    assert np.all(np.abs(out.weights) <= 1e6)
    with pytest.raises(Exception, match="etd diverged"):
        run("etd", s, alpha=50.0, lam=task.params["lam_etd"], interest=1.0, on_divergence="raise")


def test_bad_per_state_parameter_is_a_one_line_value_error():
    s = tiny_stream()
    with pytest.raises(ValueError, match=r"beta must be a number or per-state array in \[0, 1\]"):
        run("ptd", s, alpha=0.1, beta=[0.5, 2.0, 0.1])
    with pytest.raises(ValueError, match="lam must be a scalar, shape"):
        run("td_lambda_sd", s, alpha=0.1, lam=[0.5, 0.5])
    with pytest.raises(TypeError, match="data must be an Episodes batch or a TransitionStream"):
        run("td0", "nope", alpha=0.1)


def test_every_registered_learner_returns_weights_for_every_episode():
    task = ptd_y_chain(5)
    s = sample_feature_streams(task, seed=0, seeds=2, episodes=7)
    for name in learner_names("task"):
        out, _ = run_task(task, name, s, {})
        assert out.weights.shape == (2, 8, 3), name
        if name == "gru":                      # no weight vector: NaN weights, predictions along paths
            assert np.all(np.isnan(out.weights)) and out.diverged_at.tolist() == [-1, -1]
        else:
            assert np.all(np.isfinite(out.weights)), name


def test_rtd_step_with_beta_on_the_value_features_is_the_linear_rtd0_step():
    from rvf_tabular.learners.rtd import rtd_steps as _rtd_stream
    from tests.learner_calls import rtd0_linear_step
    task = ptd_y_chain(5)
    s = sample_feature_streams(task, seed=4, seeds=3, episodes=8)
    B, F = 3, 3
    a, ab = np.full(B, 0.1), np.full(B, 0.5)
    init, step = _rtd_stream(dict(alpha=a, alpha_beta=ab, lam=np.zeros(B), bootstrap="vbeta", omega0=0.3), B, 1.0)
    c = init(np.zeros((B, F)), None)
    w, om = np.zeros((B, F)), np.full((B, F), 0.3)
    ref = (w.copy(), om.copy(), np.zeros((B, F)), np.zeros((B, F)), np.zeros(B))
    for k in range(s.shape[1]):
        args = (s.rewards[:, k], s.discounts[:, k])
        first, act = s.starts[:, k], s.valid[:, k]
        c = step(c, s.x[:, k], *args, s.x_next[:, k], first, act, s.states[:, k], s.next_states[:, k])
        r = list(ref)
        r[2], r[3] = np.where(first[:, None], 0, r[2]), np.where(first[:, None], 0, r[3])
        out = rtd0_linear_step(r[0], r[1], r[2], r[3], r[4], s.x[:, k], *args, s.x_next[:, k], a, ab, first, act,
                               "vbeta")
        ref = out[:5]
    np.testing.assert_allclose(c.theta, ref[0], atol=1e-12)
    np.testing.assert_allclose(c.omega, ref[1], atol=1e-12)


def test_rtd_with_observation_type_features_learns_one_omega_per_kind():
    task = ptd_y_chain(5)
    s = sample_feature_streams(task, seed=0, seeds=2, episodes=5)
    out = run("rtd", s, alpha=0.1, alpha_beta=1.0, beta_features=task.observation_type_features())
    assert out.extras["omega"].shape == (2, 6, 2)
    noisy = np.append(task.noisy, False)[s.states] & s.valid & ~s.starts
    om = out.extras["omega"]
    assert np.all((out.extras["beta"][noisy] > 0) & (out.extras["beta"][noisy] < 1))
    assert np.all(np.isfinite(om))


@pytest.mark.bitwise
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), B=st.integers(1, 6), T=st.integers(1, 40), gamma=st.sampled_from([1.0, 0.9, 0.37]))
def test_etd_emphasis_ahead_is_the_step_by_step_recursion_bit_for_bit(seed, B, T, gamma):
    """Episodes of any lengths laid end to end, then padding: computing ETD's emphasis by position
    within the episode gives the floats of ``etd_emphasis`` applied step by step. Bit-identical on any
    machine: both sides are the same elementwise IEEE operations on the same operands (no sum over
    an axis, so no kernel decides an order)."""
    from rvf_tabular.learners.traces import etd_emphasis_ahead

    def etd_emphasis(F, lam, interest, gamma):
        """One step of ETD(lambda)'s follow-on trace and emphasis (Sutton, Mahmood & White 2016, rho = 1):
        ``F_t = gamma F_{t-1} + i(S_t)``, ``M_t = lambda_t i(S_t) + (1 - lambda_t) F_t``; ``(F, M)``."""
        F = gamma * F + interest
        return F, lam * interest + (1.0 - lam) * F
    rng = np.random.default_rng(seed)
    lam, interest = rng.random((T, B)), rng.random((T, B)) * 2
    restart = rng.random((T, B)) < 0.2
    restart[0] = True
    g = np.full(B, gamma)
    F, want = np.zeros(B), np.empty((T, B))
    for t in range(T):
        F, want[t] = etd_emphasis(np.where(restart[t], 0.0, F), lam[t], interest[t], g)
    got = etd_emphasis_ahead(lam, interest, restart, g)
    assert got.tobytes() == want.tobytes()
