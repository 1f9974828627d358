"""The RVF's peers run through the one learner interface: evaluate(mdp, "ptd" | "etd" | ...).

The GRU on streams of per-visit features is the registry's ``gru`` through the one step driver's
entry ``learners.run_stream`` (formerly ``peers.gru_value``; now ``gru.gru_stream``)."""
import numpy as np
import pytest

from rvf_tabular import LEARNERS, evaluate
from rvf_tabular.processes.envs import random_walk


def test_the_peers_are_registered_learners():
    for name in ("ptd", "etd", "td_lambda_sd", "lstd_lambda"):
        assert LEARNERS[name].predicts == "values" and LEARNERS[name].label


def test_ptd_with_preference_one_everywhere_is_td0_through_evaluate():
    mdp = random_walk(5)
    a = evaluate(mdp, "ptd", episodes=30, seeds=3, seed=1, alpha=0.1, beta=1.0)
    b = evaluate(mdp, "td0", episodes=30, seeds=3, seed=1, alpha=0.1)
    np.testing.assert_allclose(a.predictions, b.predictions, rtol=0, atol=1e-12)


def test_state_dependent_lambda_constant_equals_td_lambda_through_evaluate():
    mdp = random_walk(5)
    a = evaluate(mdp, "td_lambda_sd", episodes=30, seeds=3, seed=2, alpha=0.1, lam=np.full(5, 0.7))
    b = evaluate(mdp, "td_lambda", episodes=30, seeds=3, seed=2, alpha=0.1, lam=0.7)
    np.testing.assert_allclose(a.predictions, b.predictions, rtol=0, atol=1e-12)


def test_a_per_state_parameter_of_the_wrong_shape_is_one_line_naming_it():
    with pytest.raises(ValueError, match="beta must be a scalar, shape \\(5,\\)"):
        evaluate(random_walk(5), "ptd", episodes=2, seeds=1, beta=np.ones(3))


def test_the_gru_on_one_hot_feature_streams_learns_exactly_as_the_tabular_gru():
    from rvf_tabular.learners.gru import PARAM_NAMES, gru
    from rvf_tabular.learners import run
    from rvf_tabular.processes.envs import y_chain
    from rvf_tabular.processes.sampling import sample_episodes, seed_streams

    mdp = y_chain(0.9)
    ep = sample_episodes(mdp, seed_streams(3, 4), 8)
    phi_obs = np.vstack([np.eye(mdp.n_obs), np.zeros(mdp.n_obs)])           # one-hot of the observation
    phi = phi_obs[np.append(mdp.obs, mdp.n_obs)]                             # per state, zero terminal row
    a = gru(ep, alpha=0.5, lam=0.9, hidden=5)
    b = run("gru", ep.as_streams(), phi, gamma=mdp.gamma, alpha=0.5, lam=0.9, hidden=5)
    for name in PARAM_NAMES:
        np.testing.assert_allclose(b.extras["params"][name], a.extras["params"][name], rtol=0, atol=1e-12)


def test_the_gru_s_error_on_observed_states_is_measured_along_evaluation_episodes():
    from rvf_tabular.learners.gru import gru_stream as gru_value
    from rvf_tabular.processes.tasks import make_task, sample_feature_streams

    task = make_task("ychain", 5)
    s = sample_feature_streams(task, seed=0, seeds=2, episodes=5)
    ev = sample_feature_streams(task, seed=1, seeds=2, episodes=10)
    out = gru_value(s, alpha=0.1, lam=0.9, eval_streams=ev, observed=task.observed, v_true=task.true_values())
    err = out.extras["observed_error"]
    assert err.shape == (2, 6) and np.all(np.isfinite(err)) and out.extras["unvisited"].tolist() == [0, 0]
    assert np.isnan(out.weights).all()                                   # a GRU has no weight vector
    with pytest.raises(ValueError, match="eval_streams must have 2 rows"):
        gru_value(s, alpha=0.1, lam=0.9, eval_streams=ev.select([0]), observed=task.observed,
                  v_true=task.true_values())
