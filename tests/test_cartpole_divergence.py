"""Divergence by magnitude: the bound from the rewards, the monitor, after-the-fact checks of a
history, the CartPole evaluation and the tabular random-walk sweep."""
import math

import numpy as np
import pytest

from rvf_tabular.core.errors import (DivergenceError, DivergenceMonitor, beyond_bound, current_bound,
                                     divergence_bound, value_bound)


def test_value_bound_is_ten_times_the_largest_value_the_rewards_allow():
    assert value_bound(1.0, 0.95) == pytest.approx(200.0)
    assert value_bound(2.0, 0.9, factor=1.0) == pytest.approx(20.0)
    assert value_bound(1.0, 1.0, horizon=1) == 10.0
    assert value_bound(1.0, 0.5, horizon=2, factor=1.0) == pytest.approx(1.5)
    with pytest.raises(ValueError, match="needs a horizon"):
        value_bound(1.0, 1.0)
    with pytest.raises(ValueError, match="factor must be a finite number >= 1"):
        value_bound(1.0, 0.9, factor=0.5)
    with pytest.raises(ValueError, match="r_max"):
        value_bound(float("inf"), 0.9)


def test_monitor_marks_finite_values_beyond_the_bound_and_restores_them():
    state = np.array([[1.0, 2.0], [1e3, 0.0], [np.nan, 0.0]])
    last = np.zeros((3, 2))
    m = DivergenceMonitor("td0", 3, "mark")
    assert m.bound == math.inf
    m.check(4, state.copy(), last)
    np.testing.assert_array_equal(m.diverged_at, [-1, -1, 4])       # no bound: only NaN counts
    with divergence_bound(100.0):
        assert current_bound() == 100.0
        m = DivergenceMonitor("td0", 3, "mark")
        s = state.copy()
        m.check(4, s, last)
        np.testing.assert_array_equal(m.diverged_at, [-1, 4, 4])
        np.testing.assert_array_equal(s[1:], 0.0)                   # restored to the last good state
        with pytest.raises(DivergenceError, match="td0 diverged .* seed 1 in episode 2: values non-finite or "
                                                  "above the bound 100"):
            DivergenceMonitor("td0", 3, "raise").check(2, state[:2].copy(), last[:2])
    assert current_bound() == math.inf
    m = DivergenceMonitor("rtd", 3, "mark", bound=5.0)
    m.check_rows(np.array([0, 1]), np.array([3, 7]), state.copy(), last[:2])
    np.testing.assert_array_equal(m.diverged_at, [-1, 7, -1])
    with pytest.raises(ValueError, match="bound must be a number > 0"):
        DivergenceMonitor("x", 1, bound=0.0)


def test_beyond_bound_dates_a_blow_up_to_the_episode_that_produced_it():
    W = np.zeros((3, 5, 2))
    W[1, 3:] = 50.0            # snapshot 3 = after episode 2
    W[2, 2, 0] = np.inf        # the learner marked row 2 in episode 1 already
    got = beyond_bound(W, np.array([-1, -1, 1]), 10.0)
    np.testing.assert_array_equal(got, [-1, 2, 1])
    np.testing.assert_array_equal(beyond_bound(W, np.array([-1, -1, 1]), 100.0), [-1, -1, 1])


def test_random_walk_sweep_reports_finite_blow_ups_as_diverged():
    from experiments.random_walk import sweep
    (res,) = sweep("td_lambda", [1.0], np.array([0.05, 1.0]), runs=5, episodes=10, seed=0)
    np.testing.assert_array_equal(res["diverged_runs"], [0, 5])
    assert np.isfinite(res["mean"][0]) and np.isnan(res["mean"][1])


def _cartpole_case(n=2, T=500):
    from rvf_tabular.linear.cartpole import LinearPolicy, sample_on_policy_states, sample_streams
    from rvf_tabular.linear.features import FourierBasis
    from rvf_tabular.linear.policy_eval import GroundTruth
    pol = LinearPolicy()
    stream = sample_streams(pol, [np.random.default_rng(i) for i in range(n)], T)
    ops = sample_on_policy_states(pol, np.random.default_rng(5), 30, window=4)
    truth = GroundTruth(np.full(30, 10.0), ops.states, ops.history, ops.history_valid, ops.ages)
    return stream, FourierBasis(3), truth


def test_cartpole_evaluation_marks_values_beyond_the_bound_the_learner_does_not_see():
    from rvf_tabular.linear.policy_eval import best_config, score_configs
    stream, f, truth = _cartpole_case()
    cfg = [{"alpha": 0.005, "alpha_beta": 1e300}, {"alpha": 0.005, "alpha_beta": 0.001}]
    kw = dict(gamma=0.95, checkpoints=np.arange(0, 501, 50), vbeta_checkpoints=[0, 500])
    loose = score_configs("rtd", stream, f, cfg, truth, bound=math.inf, **kw)
    tight = score_configs("rtd", stream, f, cfg, truth, bound=200.0, **kw)
    # sample 1's weights stay below the learner's 1e6 and finite, but its values reach 1e5
    assert loose.diverged_at[0, 1] == -1 and tight.diverged_at[0, 1] > 0
    assert tight.diverged_at[0, 0] <= loose.diverged_at[0, 0]
    np.testing.assert_array_equal(tight.diverged_at[1], [-1, -1])
    assert best_config(tight)[0] == 1 and best_config(tight)[1][0] is None


def test_a_grid_point_scores_the_same_in_a_batch_as_alone():
    from rvf_tabular.linear.policy_eval import score_configs
    stream, f, truth = _cartpole_case(T=200)
    kw = dict(gamma=0.95, checkpoints=[0, 100, 200], bound=200.0, step_scale=0.1)
    both = score_configs("td_lambda", stream, f, [{"alpha": 0.01, "lam": 0.4}, {"alpha": 0.05, "lam": 0.9}], truth, **kw)
    alone = score_configs("td_lambda", stream, f, [{"alpha": 0.05, "lam": 0.9}], truth, **kw)
    np.testing.assert_allclose(both.rmsve[1], alone.rmsve[0], rtol=1e-12)
    assert not np.allclose(both.rmsve[0], both.rmsve[1])
