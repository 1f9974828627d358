"""Stream learners: reduction to the tabular drivers, RTD(0)'s step and traces, convergence, errors.

They run through the one driver ``learners.run``; RTD on streams takes its target's ``lam`` (RTD(0): ``lam=0``) like every other caller, and divergence
reports name the method by its registry name."""
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import expit

from rvf_tabular.processes.envs import random_episodic_chain
from rvf_tabular.core.errors import DivergenceError, divergence_bound
from rvf_tabular.processes.mdp import TabularMDP
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from tests.learner_calls import td0, td_lambda, true_online_td_lambda
from rvf_tabular.learners import run as run_stream_learner
from rvf_tabular.learners import LearnerOutput
from rvf_tabular.learners.rtd import window_values
from rvf_tabular.linear.metrics import mean_and_stderr, rmsve, rmsve_along_paths
from tests.learner_calls import rtd0_linear_step
from rvf_tabular.core.rvf import rvf_window_recursion as rvf_recursion
from rvf_tabular.processes.sampling import TransitionStream


@dataclass(frozen=True, eq=False)
class OneHotFeatures:
    """Rows of a feature table indexed by an integer state stored as a float (``(..., 1)`` states):
    the tabular case as a feature function of continuous states, e.g. ``TabularMDP.one_hot_features()``
    whose last row (terminal) is zero."""

    table: np.ndarray

    @property
    def n_features(self) -> int:
        return self.table.shape[1]

    def __call__(self, states):
        return np.asarray(self.table, dtype=np.float64)[np.asarray(states)[..., 0].astype(np.int64)]


def stream_from_episodes(ep):
    """Tabular episodes as a stream of continuous-style states ``(B, T, 1)`` (the index as a float),
    so the callable-features path (``OneHotFeatures``) is what runs."""
    s = ep.as_streams()
    return TransitionStream(states=s.states[..., None].astype(np.float64),
                            next_states=s.next_states[..., None].astype(np.float64), rewards=s.rewards,
                            terminated=s.terminated, starts=s.starts & s.valid, valid=s.valid)


def episode_ends(stream):
    """For each row, the number of transitions processed when each terminated episode ends."""
    return [np.flatnonzero(stream.terminated[b] & stream.valid[b]) + 1 for b in range(stream.shape[0])]


def tabular_problem(seed, n=5, seeds=3, episodes=6):
    rng = np.random.default_rng(seed)
    mdp = random_episodic_chain(n, rng, p_terminate=0.25, gamma=float(rng.uniform(0.6, 0.99)))
    ep = sample_episodes(mdp, seed_streams(seed, seeds), episodes)
    return mdp, ep, stream_from_episodes(ep)


def weights_after_each_episode(out, stream):
    return [out.weights[b, ends] for b, ends in enumerate(episode_ends(stream))]


def run_all_checkpoints(method, stream, phi, gamma, **kw):
    T = stream.shape[1]
    return run_stream_learner(method, stream, OneHotFeatures(phi), gamma=gamma,
                              checkpoints=np.arange(T + 1), **kw)


@settings(max_examples=12)
@given(seed=st.integers(0, 2**31 - 1), alpha=st.floats(0.01, 0.5), lam=st.floats(0.0, 1.0))
def test_stream_learners_reduce_to_the_tabular_drivers_under_one_hot_features(seed, alpha, lam):
    mdp, ep, stream = tabular_problem(seed)
    phi = mdp.one_hot_features()
    cases = [("td0", td0(ep, phi, alpha=alpha), {}),
             ("td_lambda", td_lambda(ep, phi, alpha=alpha, lam=lam, gamma=mdp.gamma), {"lam": lam}),
             ("true_online_td_lambda", true_online_td_lambda(ep, phi, alpha=alpha, lam=lam, gamma=mdp.gamma),
              {"lam": lam})]
    for method, ref, kw in cases:
        out = run_all_checkpoints(method, stream, phi, mdp.gamma, alpha=alpha, **kw)
        for b, W in enumerate(weights_after_each_episode(out, stream)):
            np.testing.assert_allclose(W, ref.weights[b, 1:], rtol=1e-12, atol=1e-12, err_msg=method)


@settings(max_examples=8)
@given(seed=st.integers(0, 2**31 - 1), bootstrap=st.sampled_from(["v", "vbeta"]))
def test_linear_rtd0_matches_the_tabular_rtd_of_rvf_tabular_rtd(seed, bootstrap):
    rtd_mod = pytest.importorskip("rvf_tabular.learners.rtd")
    mdp, ep, stream = tabular_problem(seed)
    phi = mdp.one_hot_features()
    ref = rtd_mod.rtd(ep, phi, alpha=0.2, alpha_beta=0.7, lam=0.0, gamma=mdp.gamma, bootstrap=bootstrap)
    out = run_all_checkpoints("rtd", stream, phi, mdp.gamma, alpha=0.2, alpha_beta=0.7, lam=0.0, bootstrap=bootstrap)
    for b, ends in enumerate(episode_ends(stream)):
        np.testing.assert_allclose(out.weights[b, ends], ref.weights[b, 1:], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(out.omegas[b, ends], ref.extras["omega"][b, 1:], rtol=1e-10, atol=1e-12)


def test_rtd0_step_on_hand_computed_vectors():
    theta, omega = np.array([[1.0, 2.0]]), np.array([[0.0, np.log(3.0)]])  # beta(x=(0,1)) = 0.75
    x0, x1, x2 = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([[1.0, 1.0]])
    one, a, ab = np.ones(1), np.full(1, 0.1), np.full(1, 0.2)
    z = np.zeros((1, 2))
    # Step 0, episode start: beta := 1, V^beta = V(x0) = 1, e = x0, eps = 0;
    # delta = 0.5 + 0.9 * V(x1) - 1 = 1.3; theta += 0.1 * 1.3 * x0.
    th, om, e, eps, vb, beta = rtd0_linear_step(theta, omega, z, z, np.zeros(1), x0, np.full(1, 0.5),
                                                np.full(1, 0.9), x1, a, ab, np.ones(1, bool), np.ones(1, bool),
                                                bootstrap="v")
    np.testing.assert_allclose([vb[0], beta[0]], [1.0, 1.0])
    np.testing.assert_allclose(e, x0)
    np.testing.assert_allclose(eps, 0.0)
    np.testing.assert_allclose(th, [[1.13, 2.0]])
    np.testing.assert_allclose(om, omega)
    # Step 1: V = 2, beta = 0.75, V^beta = 0.75 * 2 + 0.25 * 1 = 1.75; e = (0.25, 0.75);
    # eps = 0.75 * 0.25 * (2 - 1) * x1 = (0, 0.1875); terminal next: delta = 1 - 1.75 = -0.75.
    th, om, e, eps, vb, beta = rtd0_linear_step(th, om, e, eps, vb, x1, one, np.zeros(1), x2, a, ab,
                                                np.zeros(1, bool), np.ones(1, bool), bootstrap="v")
    np.testing.assert_allclose([vb[0], beta[0]], [1.75, 0.75])
    np.testing.assert_allclose(e, [[0.25, 0.75]])
    np.testing.assert_allclose(eps, [[0.0, 0.1875]])
    np.testing.assert_allclose(th, [[1.13 - 0.1 * 0.75 * 0.25, 2.0 - 0.1 * 0.75 * 0.75]])
    np.testing.assert_allclose(om, [[0.0, np.log(3.0) - 0.2 * 0.75 * 0.1875]])


@settings(max_examples=10)
@given(seed=st.integers(0, 2**31 - 1))
def test_rtd_traces_are_the_exact_gradients_of_vbeta_when_the_parameters_are_held(seed):
    rng = np.random.default_rng(seed)
    T, F = 7, 3
    X = rng.standard_normal((T, F))
    theta, omega = rng.standard_normal(F), rng.standard_normal(F)

    def vbeta_path(th, om):
        v, b = X @ th, expit(X @ om)
        b[0] = 1.0
        return np.array([rvf_recursion(v[: t + 1], b[: t + 1], np.ones(t + 1, bool))[0] for t in range(T)])

    e = eps = np.zeros((1, F))
    vb = np.zeros(1)
    traces_th, traces_om, vbs = [], [], []
    zero = np.zeros(1)
    for t in range(T):
        _, _, e, eps, vb, _ = rtd0_linear_step(theta[None], omega[None], e, eps, vb, X[t][None], zero, zero,
                                               X[t][None], zero, zero, np.array([t == 0]), np.ones(1, bool))
        traces_th.append(e[0])
        traces_om.append(eps[0])
        vbs.append(vb[0])
    np.testing.assert_allclose(vbs, vbeta_path(theta, omega), rtol=1e-12, atol=1e-12)
    h = 1e-6
    for i in range(F):
        d = np.zeros(F)
        d[i] = h
        g_th = (vbeta_path(theta + d, omega) - vbeta_path(theta - d, omega)) / (2 * h)
        g_om = (vbeta_path(theta, omega + d) - vbeta_path(theta, omega - d)) / (2 * h)
        np.testing.assert_allclose(np.array(traces_th)[:, i], g_th, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(np.array(traces_om)[:, i], g_om, rtol=1e-6, atol=1e-8)


def test_rtd_with_beta_pinned_at_one_is_td0():
    mdp, ep, stream = tabular_problem(5)
    phi = mdp.one_hot_features()
    a = run_all_checkpoints("td0", stream, phi, mdp.gamma, alpha=0.3)
    b = run_all_checkpoints("rtd", stream, phi, mdp.gamma, alpha=0.3, alpha_beta=0.0, omega0=40.0, lam=0.0)
    assert expit(40.0) == 1.0
    np.testing.assert_allclose(b.weights, a.weights, rtol=1e-12, atol=1e-12)


def deterministic_chain(rewards, gamma):
    """s0 -> s1 -> ... -> s_{n-1} -> terminal, reward r_i on leaving s_i; episodes start anywhere."""
    n = len(rewards)
    P = np.diag(np.ones(n - 1), 1)
    R = np.zeros((n, n))
    R[np.arange(n - 1), np.arange(1, n)] = rewards[:-1]
    r_term = np.zeros(n)
    r_term[-1] = rewards[-1]
    return TabularMDP(P, gamma, R=R, start=np.full(n, 1.0 / n), r_terminal=r_term)


def test_td_learners_converge_to_an_exactly_representable_value_function():
    mdp = deterministic_chain(np.array([0.5, -1.0, 2.0, 0.0, 1.0]), 0.9)
    ep = sample_episodes(mdp, seed_streams(0, 2), 1000)
    stream = stream_from_episodes(ep)
    phi, v_true = mdp.one_hot_features(), mdp.true_values()
    for method, kw in [("td0", {}), ("td_lambda", {"lam": 0.8}), ("true_online_td_lambda", {"lam": 0.8}),
                       ("rtd", {"alpha_beta": 0.0, "omega0": 40.0, "lam": 0.0})]:
        out = run_stream_learner(method, stream, OneHotFeatures(phi), gamma=mdp.gamma, alpha=0.2,
                                 checkpoints=[stream.shape[1]], **kw)
        np.testing.assert_allclose(out.weights[:, -1], np.broadcast_to(v_true, (2, 5)), atol=1e-8, err_msg=method)


def test_rtd_with_learned_beta_converges_when_every_state_has_the_same_value():
    # V = c everywhere: r_i = c (1 - gamma) before the last state, r_{n-1} = c. Then V^beta = c for any
    # beta and every TD error is 0 at the solution, so RTD(0) has it as a fixed point.
    c, gamma = 3.0, 0.8
    mdp = deterministic_chain(np.r_[np.full(5, c * (1 - gamma)), c], gamma)
    np.testing.assert_allclose(mdp.true_values(), c)
    stream = stream_from_episodes(sample_episodes(mdp, seed_streams(1, 2), 600))
    phi = mdp.one_hot_features()
    out = run_stream_learner("rtd", stream, OneHotFeatures(phi), gamma=gamma, alpha=0.3, alpha_beta=0.5, lam=0.0,
                             checkpoints=[stream.shape[1]])
    np.testing.assert_allclose(out.weights[:, -1], c, atol=1e-6)
    beta = expit(out.omegas[:, -1])
    assert np.all((beta > 0.0) & (beta < 1.0))


def test_rmsve_and_vbeta_metrics_on_hand_made_cases():
    X = np.array([[1.0, 0.0], [0.0, 1.0]])
    W = np.array([[[1.0, 1.0], [2.0, 0.0]]])                      # (B=1, K=2, F=2)
    np.testing.assert_allclose(rmsve(W, X, np.array([1.0, 3.0])), [[np.sqrt(2.0), np.sqrt(5.0)]])
    # V^beta along a 3-state window of one-hot states with omega = 0 (beta = 0.5): episode starts at
    # the window's second slot: V^beta = 0.5 V(s2) + 0.5 V(s1) = 0.5 * 3 + 0.5 * 2.
    feats = OneHotFeatures(np.eye(3))
    hist = np.array([[[0.0], [1.0], [2.0]]])
    theta = np.array([[[1.0, 2.0, 3.0]]])
    out = LearnerOutput(theta, np.array([-1]), {"omega": np.zeros_like(theta)})
    e, tw = rmsve_along_paths(window_values, out, feats, hist, np.array([[False, True, True]]),
                              np.array([1]), np.array([2.0]))
    np.testing.assert_allclose(e, [[0.5]])
    np.testing.assert_allclose(tw, [[0.0]])
    # A full window of an older episode: the first value keeps weight 0.5 * 0.5.
    e, tw = rmsve_along_paths(window_values, out, feats, hist, np.ones((1, 3), bool), np.array([9]),
                              np.array([0.0]))
    np.testing.assert_allclose(e, [[0.25 * 1 + 0.25 * 2 + 0.5 * 3]])
    np.testing.assert_allclose(tw, [[0.25]])
    m, s = mean_and_stderr(np.array([[1.0], [3.0]]))
    np.testing.assert_allclose([m[0], s[0]], [2.0, 1.0])


def test_divergence_is_reported_with_method_sample_and_episode():
    mdp, ep, stream = tabular_problem(2)
    phi = 30.0 * mdp.one_hot_features()   # alpha |x|^2 = 90: TD(0) blows up
    with pytest.raises(DivergenceError, match=r"td0 diverged .* for seed \d+ in episode \d+"), divergence_bound(1e6):
        run_stream_learner("td0", stream, OneHotFeatures(phi), gamma=mdp.gamma, alpha=0.1,
                           checkpoints=np.arange(0, stream.shape[1] + 1))
    with divergence_bound(1e6):
        out = run_stream_learner("td0", stream, OneHotFeatures(phi), gamma=mdp.gamma, alpha=0.1,
                                 checkpoints=np.arange(0, stream.shape[1] + 1), on_divergence="mark")
    assert np.all(out.diverged_at > 0)
    assert np.all(np.abs(out.weights) <= 1e6)


def test_bad_learner_inputs_raise_value_errors():
    mdp, ep, stream = tabular_problem(3)
    f = OneHotFeatures(mdp.one_hot_features())
    with pytest.raises(ValueError, match="method must be one of"):
        run_stream_learner("sarsa", stream, f, gamma=0.9, alpha=0.1, checkpoints=[1])
    with pytest.raises(ValueError, match=r"method 'td_lambda' does not take \['beta'\]"):
        run_stream_learner("td_lambda", stream, f, gamma=0.9, alpha=0.1, beta=0.5, checkpoints=[1])
    with pytest.raises(ValueError, match="checkpoints must be increasing"):
        run_stream_learner("td0", stream, f, gamma=0.9, alpha=0.1, checkpoints=[5, 3])
    with pytest.raises(ValueError, match="alpha must be"):
        run_stream_learner("td0", stream, f, gamma=0.9, alpha=-0.1, checkpoints=[1])
    with pytest.raises(ValueError, match="bootstrap must be one of"):
        run_stream_learner("rtd", stream, f, gamma=0.9, alpha=0.1, alpha_beta=0.1, lam=0.0, checkpoints=[1],
                           bootstrap="q")
    with pytest.raises(ValueError, match="checkpoints count transitions of a TransitionStream"):
        run_stream_learner("td0", ep, mdp.one_hot_features(), gamma=0.9, alpha=0.1, checkpoints=[1])
    with pytest.raises(TypeError, match="data must be an Episodes batch or a TransitionStream"):
        run_stream_learner("td0", ep.states, f, gamma=0.9, alpha=0.1)


@pytest.mark.bitwise
def test_rows_share_streams_for_a_hyper_parameter_grid():
    """Bit-identical on any machine: with one-hot features every dot product has one nonzero term (exact
    in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS."""
    mdp, ep, stream = tabular_problem(4, seeds=2)
    f = OneHotFeatures(mdp.one_hot_features())
    T = stream.shape[1]
    grid = run_stream_learner("td0", stream, f, gamma=mdp.gamma, alpha=np.repeat([0.1, 0.3], 2),
                              rows=np.tile([0, 1], 2), checkpoints=[T])
    for k, a in enumerate([0.1, 0.3]):
        one = run_stream_learner("td0", stream, f, gamma=mdp.gamma, alpha=a, checkpoints=[T])
        np.testing.assert_array_equal(grid.weights[2 * k: 2 * k + 2], one.weights)
    assert isinstance(stream, TransitionStream)
