"""CartPole sampling and Monte Carlo ground truth against gymnasium's single CartPole env."""
import gymnasium as gym
import numpy as np
import pytest

from rvf_tabular.linear.cartpole import (GAMMA, NO_TIME_LIMIT, START_HALF_WIDTH, LinearPolicy, VectorCartPole,
                                         mc_horizon, monte_carlo_values, sample_on_policy_states, sample_streams)

X_LIMIT, THETA_LIMIT = 2.4, 12 * 2 * np.pi / 360


def single_env_step(state, action):
    env = gym.make("CartPole-v1", max_episode_steps=NO_TIME_LIMIT)
    env.reset(seed=0)
    env.unwrapped.state = np.asarray(state, dtype=np.float64).copy()
    _, r, terminated, truncated, _ = env.step(int(action))
    return np.asarray(env.unwrapped.state, dtype=np.float64), terminated, r


def discounted_return_single_env(state, policy, u: np.ndarray, gamma: float,
                                 horizon: int) -> float:
    """One rollout with ``gymnasium.make("CartPole-v1")``, one env stepped at a time (the reference of
    the vectorised Monte Carlo): start at ``state``, decision ``t`` uses uniform ``u[t]``."""
    env = gym.make("CartPole-v1", max_episode_steps=NO_TIME_LIMIT)
    env.reset(seed=0)
    env.unwrapped.state = np.asarray(state, dtype=np.float64).copy()
    G, disc = 0.0, 1.0
    s = np.asarray(state, dtype=np.float64)
    for t in range(horizon):
        a = int(policy.actions(s[None, :], np.asarray([u[t]]))[0])
        _, r, terminated, truncated, _ = env.step(a)
        G += disc * r
        disc *= gamma
        s = np.asarray(env.unwrapped.state, dtype=np.float64)
        if terminated:
            break
    env.close()
    return G


def random_states(rng, n):
    return rng.uniform([-2.3, -2.0, -0.19, -1.5], [2.3, 2.0, 0.19, 1.5], (n, 4))


def test_vector_step_matches_gymnasium_single_env_step_by_step():
    rng = np.random.default_rng(0)
    S = random_states(rng, 64)
    S[:4] = [[2.39, 2.0, 0.0, 0.0], [-2.39, -2.0, 0.0, 0.0], [0.0, 0.0, 0.2, 1.0], [0.0, 0.0, -0.2, -1.0]]
    env = VectorCartPole(64)
    for _ in range(3):
        a = rng.integers(0, 2, 64)
        nxt, term, ready = env.step(S, a)
        assert ready.all()
        for i in range(64):
            want, want_term, r = single_env_step(S[i], a[i])
            np.testing.assert_allclose(nxt[i], want, rtol=0, atol=1e-12)
            assert term[i] == want_term and r == 1.0
        S = random_states(rng, 64)   # fresh, non-terminal states: the env is not in autoreset for them
        env = VectorCartPole(64)


def test_vector_env_reports_next_step_autoreset_rows_as_not_ready():
    env = VectorCartPole(2)
    S = np.array([[2.39, 2.0, 0.0, 0.0], [0.0, 0.0, 0.01, 0.0]])  # row 0 leaves the track at once
    _, term, ready = env.step(S, np.array([1, 1]))
    assert term.tolist() == [True, False] and ready.all()
    fresh = np.array([[0.01, 0.0, 0.0, 0.0], [0.0, 0.0, 0.01, 0.0]])
    _, term, ready = env.step(fresh, np.array([1, 1]))
    assert ready.tolist() == [False, True] and not term.any()
    nxt, _, ready = env.step(fresh, np.array([1, 1]))
    assert ready.all()
    np.testing.assert_allclose(nxt[0], single_env_step(fresh[0], 1)[0], atol=1e-12)


def test_policy_probabilities_and_action_rule():
    pol = LinearPolicy(gains=(0, 0, 1, 0.5), epsilon=0.4)
    S = np.array([[0, 0, 0.1, 0.0], [0, 0, -0.1, 0.0]])
    u = np.array([0.1, 0.1])            # < eps/2: action 0 whatever the state
    assert pol.actions(S, u).tolist() == [0, 0]
    u = np.array([0.3, 0.3])            # in [eps/2, eps): action 1
    assert pol.actions(S, u).tolist() == [1, 1]
    u = np.array([0.9, 0.9])            # greedy
    assert pol.actions(S, u).tolist() == [1, 0]
    with pytest.raises(ValueError, match="epsilon"):
        LinearPolicy(epsilon=1.5)
    with pytest.raises(ValueError, match="gains"):
        LinearPolicy(gains=(1, 2))


@pytest.fixture(scope="module")
def streams():
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(7).spawn(3)]
    return sample_streams(LinearPolicy(), rngs, 1500)


def test_streams_are_consistent_episodes_of_cartpole(streams):
    st = streams
    assert st.states.shape == (3, 1500, 4) and st.starts[:, 0].all() and st.valid.all()
    cont = ~st.terminated[:, :-1]
    np.testing.assert_array_equal(st.next_states[:, :-1][cont], st.states[:, 1:][cont])
    # After every termination a new episode starts from gymnasium's start distribution.
    np.testing.assert_array_equal(st.starts[:, 1:], st.terminated[:, :-1])
    assert np.abs(st.states[st.starts]).max() <= START_HALF_WIDTH
    out = (np.abs(st.next_states[..., 0]) > X_LIMIT) | (np.abs(st.next_states[..., 2]) > THETA_LIMIT)
    np.testing.assert_array_equal(out, st.terminated)
    assert np.all(st.rewards == 1.0)
    assert st.terminated.sum() >= 10  # episodes of about 150 steps


def test_stream_transitions_are_gymnasium_steps_under_the_policy(streams):
    st, pol = streams, LinearPolicy()
    greedy = 0
    n = 300
    for t in range(n):
        s, s1 = st.states[0, t], st.next_states[0, t]
        matches = [a for a in (0, 1) if np.allclose(single_env_step(s, a)[0], s1, rtol=0, atol=1e-12)]
        assert len(matches) == 1
        greedy += matches[0] == pol.greedy(s[None])[0]
    # P(greedy action) = 1 - epsilon / 2 = 0.75; 5 binomial standard deviations.
    assert abs(greedy / n - 0.75) < 5 * np.sqrt(0.75 * 0.25 / n)


@pytest.mark.bitwise
def test_streams_are_reproducible_and_each_sample_depends_only_on_its_seed(streams):
    """Bit-identical on any machine: gymnasium's vector CartPole steps each row elementwise, each
    sample draws from its own generator, and the default gains (0, 0, 1, 0.5) make the policy's
    gains . s one rounded addition (the other products are exact), the same in any BLAS kernel."""
    seeds = np.random.SeedSequence(7).spawn(3)
    alone = sample_streams(LinearPolicy(), [np.random.default_rng(seeds[2])], 1500)
    np.testing.assert_array_equal(alone.states[0], streams.states[2])
    np.testing.assert_array_equal(alone.terminated[0], streams.terminated[2])


def test_on_policy_states_come_with_their_episode_window():
    ops = sample_on_policy_states(LinearPolicy(), np.random.default_rng(3), 50, burn_in=300, spread=200, window=8)
    np.testing.assert_array_equal(ops.history[:, -1], ops.states)
    n_valid = ops.history_valid.sum(axis=1)
    np.testing.assert_array_equal(n_valid, np.minimum(ops.ages + 1, 8))
    assert np.all(np.diff(ops.history_valid.astype(int), axis=1) >= 0)   # a block ending at the last slot
    for i in range(10):
        h = ops.history[i][ops.history_valid[i]]
        for s, s1 in zip(h[:-1], h[1:]):
            assert any(np.allclose(single_env_step(s, a)[0], s1, atol=1e-12) for a in (0, 1))
        if ops.ages[i] < 8:
            assert np.abs(h[0]).max() <= START_HALF_WIDTH


def test_mc_value_is_exactly_one_for_states_that_terminate_at_once():
    # x + tau x_dot leaves the track (or the pole passes 12 degrees) whatever the action.
    S = np.array([[2.39, 2.0, 0.0, 0.0], [-2.39, -2.0, 0.0, 0.0], [0.0, 0.0, 0.2, 1.0], [0.0, 0.0, -0.2, -1.0]])
    mc = monte_carlo_values(LinearPolicy(), S, 50, GAMMA, np.random.default_rng(0))
    np.testing.assert_array_equal(mc.values, 1.0)
    np.testing.assert_array_equal(mc.stderr, 0.0)


def test_mc_value_is_one_plus_gamma_for_a_state_that_terminates_after_exactly_two_steps():
    s = np.array([2.38, 0.9, 0.0, 0.0])
    for a0 in (0, 1):
        s1, t1, _ = single_env_step(s, a0)
        assert not t1
        for a1 in (0, 1):
            assert single_env_step(s1, a1)[1]
    mc = monte_carlo_values(LinearPolicy(), s[None], 100, GAMMA, np.random.default_rng(1))
    np.testing.assert_allclose(mc.values, 1.0 + GAMMA, rtol=0, atol=1e-15)
    np.testing.assert_allclose(mc.stderr, 0.0, rtol=0, atol=1e-15)  # std of equal numbers, up to rounding


def test_mc_with_a_deterministic_policy_equals_the_single_env_rollout():
    pol = LinearPolicy(epsilon=0.0)
    ops = sample_on_policy_states(LinearPolicy(), np.random.default_rng(4), 12, burn_in=200, spread=100, window=1)
    H = mc_horizon(GAMMA, 1e-4)
    mc = monte_carlo_values(pol, ops.states, 2, GAMMA, np.random.default_rng(0), chunk=7)
    for i, s in enumerate(ops.states):
        want = discounted_return_single_env(s, pol, np.ones(H), GAMMA, H)
        np.testing.assert_allclose(mc.values[i], want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(mc.stderr, 0.0, rtol=0, atol=1e-13)


def test_mc_with_the_stochastic_policy_agrees_with_single_env_rollouts():
    pol = LinearPolicy()
    s = np.array([0.5, 0.3, 0.02, -0.1])
    H = mc_horizon(GAMMA, 1e-4)
    rng = np.random.default_rng(11)
    ref = np.array([discounted_return_single_env(s, pol, rng.random(H), GAMMA, H) for _ in range(150)])
    mc = monte_carlo_values(pol, s[None], 2000, GAMMA, np.random.default_rng(12))
    se = np.sqrt(mc.stderr[0] ** 2 + ref.var(ddof=1) / ref.size)
    assert abs(mc.values[0] - ref.mean()) < 5 * se


def test_mc_horizon_bounds_the_neglected_tail():
    for g, tol in [(0.95, 1e-4), (0.99, 1e-3), (0.5, 1e-6)]:
        H = mc_horizon(g, tol)
        assert g**H / (1 - g) <= tol < g ** (H - 1) / (1 - g)
    with pytest.raises(ValueError, match="gamma"):
        mc_horizon(1.0, 1e-4)


def test_bad_inputs_raise_value_errors_naming_the_argument():
    pol = LinearPolicy()
    with pytest.raises(ValueError, match="rollouts"):
        monte_carlo_values(pol, np.zeros((2, 4)), 0, GAMMA, np.random.default_rng(0))
    with pytest.raises(ValueError, match="states"):
        monte_carlo_values(pol, np.zeros((2, 3)), 5, GAMMA, np.random.default_rng(0))
    with pytest.raises(ValueError, match="transitions"):
        sample_streams(pol, [np.random.default_rng(0)], 0)
    with pytest.raises(ValueError, match="n must be a positive integer"):
        sample_on_policy_states(pol, np.random.default_rng(0), 0)
