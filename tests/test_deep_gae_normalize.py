"""GAE with termination vs truncation; observation / reward normalisation equal to gymnasium's wrappers."""
import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rvf_tabular.deep.normalize import ObservationNormalizer, RewardScaler, RunningMeanStd
from rvf_tabular.core.returns import gae


def test_gae_matches_hand_computed_vector_with_termination_and_truncation():
    # gamma = lambda = 0.5 (gamma*lambda = 0.25). Step 1 terminates, step 3 is truncated, step 4 is cut
    # by the end of the rollout. next_values[t] is V of the true next observation of step t: the
    # final observation for steps 1 and 3 (9.0 at the terminal state must be ignored).
    r = [1.0, 0.0, 2.0, 1.0, 3.0]
    v = [0.5, 1.0, 0.2, 0.4, 0.8]
    v_next = [1.0, 9.0, 0.4, 2.0, 0.6]
    term = [False, True, False, False, False]
    trunc = [False, False, False, True, False]
    # deltas: 1+0.5*1-0.5 = 1.0; 0-1 = -1.0; 2+0.5*0.4-0.2 = 2.0; 1+0.5*2-0.4 = 1.6; 3+0.5*0.6-0.8 = 2.5
    # A4 = 2.5; A3 = 1.6 (trace cut); A2 = 2.0+0.25*1.6 = 2.4; A1 = -1.0; A0 = 1.0+0.25*(-1.0) = 0.75
    adv = gae(r, v, v_next, term, trunc, 0.5, 0.5, truncation="bootstrap")
    np.testing.assert_allclose(adv, [0.75, -1.0, 2.4, 1.6, 2.5], rtol=1e-15)
    # CleanRL's treatment (truncation = termination): delta3 = 1-0.4 = 0.6, A2 = 2.0+0.25*0.6 = 2.15
    adv_c = gae(r, v, v_next, term, trunc, 0.5, 0.5, truncation="terminate")
    np.testing.assert_allclose(adv_c, [0.75, -1.0, 2.15, 0.6, 2.5], rtol=1e-15)
    # the authors' proper time limits ("cut", PPO's default): A3 = 0, so A2 = 2.0 + 0.25 * 0 = 2.0
    adv_p = gae(r, v, v_next, term, trunc, 0.5, 0.5, truncation="cut")
    np.testing.assert_allclose(adv_p, [0.75, -1.0, 2.0, 0.0, 2.5], rtol=1e-15)


def proper_time_limit_gae(rewards, values, done_after, truncated_after, last_value, gamma, lam):
    """GAE as pytorch-a2c-ppo-acktr writes it with proper time limits, restated.

    Values are indexed by observation (values[T] = the bootstrap). mask[t+1] = 0 when step t ended
    an episode; bad[t+1] = 0 when it ended by a time limit, which zeroes the running advantage.
    """
    T = len(rewards)
    vals = np.append(values, last_value)
    mask = np.append(1.0, 1.0 - np.asarray(done_after, float))
    bad = np.append(1.0, 1.0 - np.asarray(truncated_after, float))
    adv, g = np.zeros(T), 0.0
    for t in reversed(range(T)):
        delta = rewards[t] + gamma * vals[t + 1] * mask[t + 1] - vals[t]
        g = (delta + gamma * lam * mask[t + 1] * g) * bad[t + 1]
        adv[t] = g
    return adv


@settings(max_examples=30)
@given(st.integers(2, 40), st.integers(0, 2**31 - 1), st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_cut_truncation_equals_the_proper_time_limit_recursion(T, seed, gamma, lam):
    rng = np.random.default_rng(seed)
    r, v = rng.normal(size=T), rng.normal(size=T)
    u = rng.random(T)
    term, trunc = u < 0.15, (u >= 0.15) & (u < 0.3)
    v_next = np.append(v[1:], rng.normal())          # V(s_{t+1}) inside an episode; unused at its end
    v_next[term | trunc] = rng.normal(size=int((term | trunc).sum()))
    ours = gae(r, v, v_next, term, trunc, gamma, lam, truncation="cut")
    ref = proper_time_limit_gae(r, v, term | trunc, trunc, v_next[-1], gamma, lam)
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)


def cleanrl_gae(rewards, values, dones, next_value, next_done, gamma, lam):
    """CleanRL's loop verbatim (dones[t] = 'obs t starts a new episode', next_* for the bootstrap)."""
    T = len(rewards)
    adv = np.zeros(T)
    last = 0.0
    for t in reversed(range(T)):
        if t == T - 1:
            nonterminal, nextvalues = 1.0 - next_done, next_value
        else:
            nonterminal, nextvalues = 1.0 - dones[t + 1], values[t + 1]
        delta = rewards[t] + gamma * nextvalues * nonterminal - values[t]
        adv[t] = last = delta + gamma * lam * nonterminal * last
    return adv


@settings(max_examples=30)
@given(st.integers(2, 40), st.integers(0, 2**31 - 1), st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_gae_equals_cleanrl_when_episodes_only_terminate(T, seed, gamma, lam):
    rng = np.random.default_rng(seed)
    r, v = rng.normal(size=T), rng.normal(size=T)
    term = rng.random(T) < 0.2
    v_next = np.append(v[1:], rng.normal())          # V(s_{t+1}); garbage where term (ignored)
    ours = gae(r, v, v_next, term, np.zeros(T, bool), gamma, lam, truncation="terminate")
    dones = np.concatenate([[False], term[:-1]])     # CleanRL: done flag of the *observation*
    ref = cleanrl_gae(r, v, dones.astype(float), v_next[-1], float(term[-1]), gamma, lam)
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.bitwise
def test_running_mean_std_single_sample_update_is_bitwise_the_batch_update():
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows. The mean and variance of a batch of one sample
    are that sample and 0, exactly."""
    rng = np.random.default_rng(0)
    a, b = RunningMeanStd((4,)), RunningMeanStd((4,))
    for _ in range(200):
        x = rng.normal(3.0, 2.0, size=4)
        a.update(x[None])
        b.update1(x)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.var, b.var)
    assert a.count == b.count == pytest.approx(200.0001)


def test_running_mean_std_converges_to_the_sample_moments():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, size=(5000, 2))
    rms = RunningMeanStd((2,))
    for chunk in np.array_split(x, 7):
        rms.update(chunk)
    np.testing.assert_allclose(rms.mean, x.mean(0), rtol=1e-6)
    np.testing.assert_allclose(rms.var, x.var(0), rtol=1e-3)


@pytest.mark.bitwise
def test_normalisers_reproduce_gymnasium_wrappers_along_a_hopper_trajectory():
    """Same env, seed and actions: our numbers vs NormalizeObservation / NormalizeReward.

    Rewards agree bit for bit. Observations agree to 1 float32 ulp: gymnasium >= 1.0 starts its
    observation statistics in float32 (CleanRL's gymnasium 0.29 in float64, as we do), which moves
    the first update by a rounding error.

    Reward scaling is elementwise arithmetic in the wrappers' order (no BLAS), bit-identical on any
    machine.
    """
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("mujoco")
    from gymnasium.wrappers import NormalizeObservation, NormalizeReward

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = NormalizeReward(NormalizeObservation(gym.make("Hopper-v4")), gamma=0.99)
        raw_env = gym.make("Hopper-v4")
    on, rs = ObservationNormalizer((11,), clip=np.inf), RewardScaler(0.99, clip=np.inf)
    o_ref, _ = ref.reset(seed=3)
    o_raw, _ = raw_env.reset(seed=3)
    obs_ref, obs_ours, rew_ref, rew_ours = [o_ref], [on(o_raw).astype(np.float32)], [], []
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(1500):
        a = rng.uniform(-1, 1, 3).astype(np.float32)
        o_ref, r_ref, te, tr, _ = ref.step(a)
        o_raw, r_raw, te2, tr2, _ = raw_env.step(a)
        assert (te, tr) == (te2, tr2)
        rew_ref.append(r_ref)
        rew_ours.append(rs(r_raw, te2))
        obs_ref.append(o_ref)
        obs_ours.append(on(o_raw).astype(np.float32))
        if te or tr:
            episodes += 1
            o_ref, _ = ref.reset()
            o_raw, _ = raw_env.reset()
            obs_ref.append(o_ref)
            obs_ours.append(on(o_raw).astype(np.float32))
    assert episodes > 10                               # resets and terminations were exercised
    np.testing.assert_array_equal(np.array(rew_ours), np.array(rew_ref, dtype=np.float64).ravel())
    np.testing.assert_array_max_ulp(np.array(obs_ours), np.array(obs_ref), maxulp=1)


def test_normaliser_clips_at_ten_and_reward_return_resets_only_on_termination():
    on = ObservationNormalizer((1,), clip=10.0)
    for x in np.random.default_rng(0).normal(size=1000):
        assert abs(on(np.array([x]))[0]) < 10.0
    # the outlier enters the statistics first (std becomes ~32), then (1e3 - mean) / std ~ 31 -> 10
    assert on(np.array([1e3]))[0] == 10.0
    assert on(np.array([-1e3]))[0] == -10.0
    rs = RewardScaler(0.5, clip=10.0)
    rs(1.0, False)
    rs(1.0, False)
    assert rs.ret == 1.5
    rs(1.0, False)                                     # truncation does not reset: only `terminated`
    assert rs.ret == 1.75
    rs(2.0, True)
    assert rs.ret == 2.0
    rs2 = RewardScaler(0.99, clip=10.0)
    assert rs2(1e9, False) == 10.0
