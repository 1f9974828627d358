"""TabularMDP validation and exact values, the example processes, the sampler and the gymnasium wrapper."""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular import TabularMDP
from rvf_tabular.processes.envs import TabularMDPEnv, random_episodic_chain, random_ergodic_chain, random_walk, y_chain
from rvf_tabular.processes.sampling import sample_episodes, seed_streams


@settings(max_examples=30)
@given(n=st.integers(1, 8), seed=st.integers(0, 2**31), gamma=st.floats(0.0, 1.0))
def test_true_values_satisfy_the_bellman_equation(n, seed, gamma):
    mdp = random_episodic_chain(n, np.random.default_rng(seed), gamma=gamma)
    v = mdp.true_values()
    rhs = (mdp.P * (mdp.R + mdp.gamma * v[None, :])).sum(1) + mdp.p_terminal * mdp.r_terminal
    np.testing.assert_allclose(v, rhs, atol=1e-10)


def test_known_values_of_the_classic_processes():
    np.testing.assert_allclose(random_walk(19).true_values(), np.arange(1, 20) / 10 - 1, atol=1e-12)
    np.testing.assert_allclose(random_walk(5, 0.0, 1.0).true_values(), np.arange(1, 6) / 6, atol=1e-12)
    v = y_chain().true_values()
    np.testing.assert_allclose(v, [0, 0, 0, 0.81, 0.9, 1.0, -0.81, -0.9, -1.0], atol=1e-12)
    assert y_chain().obs[4] == y_chain().obs[7]


def test_ergodic_chain_values_solve_bellman():
    mdp = random_ergodic_chain(5, np.random.default_rng(3), gamma=0.8)
    v = mdp.true_values()
    np.testing.assert_allclose(v, mdp.expected_reward + 0.8 * mdp.P @ v, atol=1e-12)


@pytest.mark.parametrize("kwargs, name", [
    (dict(P=[[0.5, 0.6], [0.0, 0.0]], gamma=0.9), "P rows"),
    (dict(P=[[-0.1, 0.5], [0.0, 0.0]], gamma=0.9), "P must hold probabilities"),
    (dict(P=[[0.5, 0.5, 0.0]], gamma=0.9), "P must be square"),
    (dict(P=[[0.5]], gamma=1.5), "gamma"),
    (dict(P=[[1.0]], gamma=1.0), "gamma = 1"),
    (dict(P=[[0.5]], gamma=0.9, obs=[3], n_obs=2), "obs ids"),
    (dict(P=[[0.5]], gamma=0.9, start=[0.5]), "start"),
    (dict(P=[[0.5]], gamma=0.9, R=[[1.0, 2.0]]), "R must have shape"),
])
def test_invalid_processes_are_rejected_naming_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TabularMDP(**kwargs)


def test_sampled_episodes_are_consistent_with_the_process():
    mdp = y_chain()
    ep = sample_episodes(mdp, seed_streams(0, 4), 50)
    assert ep.shape == (4, 50, 6)
    assert np.all(ep.lengths == 6)
    first_branch = ep.states[:, :, 3]
    assert set(np.unique(first_branch)) == {3, 6}
    np.testing.assert_array_equal(ep.rewards[:, :, -1], np.where(first_branch == 3, 1.0, -1.0))
    np.testing.assert_array_equal(ep.discounts[:, :, :5], 0.9)
    np.testing.assert_array_equal(ep.discounts[:, :, 5], 0.0)
    np.testing.assert_array_equal(ep.observations[ep.states == 7], 4)


def test_sampling_frequencies_match_transition_probabilities():
    mdp = random_walk(5, 0.0, 1.0)
    ep = sample_episodes(mdp, seed_streams(1, 1), 2000)
    s, nxt, m = ep.states[..., :-1], ep.states[..., 1:], ep.mask
    from_mid = m & (s == 2)
    frac_right = (nxt[from_mid] == 3).mean()
    assert abs(frac_right - 0.5) < 4 * np.sqrt(0.25 / from_mid.sum())
    # Monte Carlo return from the start matches the exact value 0.5 within 4 standard errors.
    ret = ep.rewards.sum(axis=-1).ravel()
    assert abs(ret.mean() - 0.5) < 4 * ret.std() / np.sqrt(ret.size)


def test_a_seed_gives_the_same_episodes_alone_and_in_a_batch():
    mdp = random_walk(19)
    batch = sample_episodes(mdp, seed_streams(7, 5), 6)
    for i in range(5):
        alone = sample_episodes(mdp, [seed_streams(7, 5)[i]], 6)
        T = alone.shape[2]
        np.testing.assert_array_equal(batch.states[i, :, : T + 1], alone.states[0])
        np.testing.assert_array_equal(batch.rewards[i, :, :T], alone.rewards[0])
        np.testing.assert_array_equal(batch.lengths[i], alone.lengths[0])
    assert seed_streams(7, 2)[1].random() == seed_streams(7, 9)[1].random()


def test_wrapper_passes_the_gymnasium_env_checker():
    check_env(TabularMDPEnv(y_chain()), skip_render_check=True)
    env = gym.make("rvf/RandomWalk19-v0")
    obs, info = env.reset(seed=0)
    assert obs == 9 and info["state"] == 9


@pytest.mark.parametrize("make", [y_chain, lambda: random_walk(19),
                                  lambda: random_episodic_chain(6, np.random.default_rng(5), n_obs=4)])
def test_wrapper_and_sampler_draw_the_same_trajectory_from_the_same_generator(make):
    mdp = make()
    ep = sample_episodes(mdp, [np.random.default_rng(123)], 5)
    env = TabularMDPEnv(mdp)
    env.reset(seed=0)
    env.unwrapped.np_random = np.random.default_rng(123)
    for e in range(5):
        obs, info = env.reset()
        states, obs_seq, rewards = [info["state"]], [obs], []
        terminated = False
        while not terminated:
            obs, r, terminated, truncated, info = env.step(0)
            states.append(info["state"]), obs_seq.append(obs), rewards.append(r)
        L = ep.lengths[0, e]
        assert len(rewards) == L
        np.testing.assert_array_equal(states, ep.states[0, e, : L + 1])
        np.testing.assert_array_equal(obs_seq, ep.observations[0, e, : L + 1])
        np.testing.assert_array_equal(rewards, ep.rewards[0, e, :L])


def test_sampler_rejects_bad_arguments():
    with pytest.raises(ValueError, match="episodes"):
        sample_episodes(y_chain(), seed_streams(0, 1), 0)
    with pytest.raises(ValueError, match="seed"):
        seed_streams(-1, 2)
    with pytest.raises(ValueError, match="seeds"):
        seed_streams(0, 0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 9), density=st.floats(0.1, 1.0))
def test_the_knots_of_a_cdf_draw_what_the_full_cdf_draws(seed, n, density):
    """``cdf_knots`` reads only where a row rises; for every u in [0, 1) -- random ones and the CDF's
    own values, where ``<=`` decides -- it picks the entry ``inverse_cdf`` picks."""
    from rvf_tabular.processes.sampling import _draw_next, cdf_knots, inverse_cdf
    rng = np.random.default_rng(seed)
    full = rng.random((n, n + 1)) * (rng.random((n, n + 1)) < density)
    full[:, -1] += 1e-3                                  # every row can end
    cdf = np.cumsum(full / full.sum(axis=1, keepdims=True), axis=1)
    cdf[:, -1] = 1.0
    knots = cdf_knots(cdf)
    s = rng.integers(0, n, 400)
    u = np.concatenate([rng.random(200), np.clip(cdf[s[200:], rng.integers(0, n + 1, 200)], 0, np.nextafter(1, 0))])
    np.testing.assert_array_equal(_draw_next(knots, s, u), inverse_cdf(cdf[s], u))


@pytest.mark.parametrize("make", [y_chain, lambda: random_walk(5), lambda: random_walk(19)])
def test_all_episodes_at_once_equal_the_episode_by_episode_protocol(make, monkeypatch):
    """When every episode fits in its first block of uniforms the sampler draws all of them at once;
    the episodes and the generators' final states are those of the episode-by-episode loop (the
    19-state walk has longer episodes and takes the loop itself)."""
    import rvf_tabular.processes.sampling as sampling
    mdp = make()
    fast_rngs = seed_streams(3, 4)
    fast = sample_episodes(mdp, fast_rngs, 30)
    monkeypatch.setattr(sampling, "_sample_in_one_block", lambda *a, **k: None)
    slow_rngs = seed_streams(3, 4)
    slow = sample_episodes(mdp, slow_rngs, 30)
    for name in ("states", "observations", "rewards", "discounts", "mask", "lengths"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
    assert [r.random() for r in fast_rngs] == [r.random() for r in slow_rngs]


def test_an_episode_longer_than_max_steps_raises_on_either_path():
    """Short episodes (sampled all at once) and the 19-state walk's (one by one) alike."""
    for mdp in (y_chain(), random_walk(19)):
        with pytest.raises(RuntimeError, match="exceeded max_steps=2"):
            sample_episodes(mdp, seed_streams(0, 2), 3, max_steps=2)
