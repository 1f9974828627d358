"""evaluate reports each method's own prediction; probe paths; a learner of one's own through the registry."""
import json

import numpy as np
import pytest

from rvf_tabular import evaluate
from rvf_tabular.processes.envs import two_corridors
from rvf_tabular.processes.envs import y_chain
from rvf_tabular.learners import LEARNERS, Learner, episode_kernel, get_learner, register_learner, run
from rvf_tabular.processes.sampling import as_paths, check_paths, path_from_start
from tests.learner_calls import td0
from rvf_tabular.learners import LearnerOutput


def test_two_corridors_td_lambda_is_off_by_1_5_and_rtd_predicts_the_aliased_states():
    mdp = two_corridors()
    np.testing.assert_allclose(mdp.true_values()[[3, 6]], [1.0, -2.0])
    td = evaluate(mdp, "td_lambda", episodes=200, seeds=5, alpha=0.1, lam=0.9)
    rtd = evaluate(mdp, "rtd", episodes=200, seeds=5)          # registry defaults: alpha 0.5, lam 0.9
    td_err, rtd_err = td.rms_error(states=[3, 6])[:, -1], rtd.rms_error(states=[3, 6])[:, -1]
    # One value v for both states: sqrt(((v - 1)^2 + (v + 2)^2) / 2) >= 1.5, with equality at v = -0.5;
    # TD's value of the shared observation fluctuates around -0.5 (constant step size).
    assert np.all(td_err >= 1.5 - 1e-12) and abs(td_err.mean() - 1.5) < 0.1, td_err
    assert np.all(rtd_err < 0.2), rtd_err
    # RTD's plain V of the shared observation is as aliased as TD's: the gain is V^beta.
    assert np.all(rtd.rms_error(states=[3, 6], on="values")[:, -1] > 1.3)
    np.testing.assert_array_equal(td.predictions, td.values)
    assert rtd.unvisited == [] and rtd.paths.states.shape[0] == 50


def test_gru_predictions_are_finite_and_its_missing_value_table_is_an_error():
    res = evaluate(two_corridors(), "gru", episodes=3, seeds=2)
    assert res.predictions.shape == (2, 4, 7) and np.all(np.isfinite(res.predictions))
    assert np.isnan(res.values).all()
    with pytest.raises(ValueError, match="gru has no value table"):
        res.rms_error(on="values")


def test_unvisited_states_are_nan_listed_and_never_averaged():
    mdp = two_corridors()
    res = evaluate(mdp, "rtd", episodes=2, probe=[[0, 1, 2, 3]])       # only corridor A
    assert res.unvisited == [4, 5, 6]
    assert np.isnan(res.predictions[..., 4:]).all() and np.isfinite(res.predictions[..., :4]).all()
    with pytest.raises(ValueError, match=r"no predictions for states \[4, 5, 6\]"):
        res.rms_error()
    assert np.isfinite(res.rms_error(states=[0, 3])).all()


@pytest.mark.bitwise
def test_predictions_average_the_visits_of_each_state_along_the_paths():
    """Bit-identical on any machine: predictions_from_paths sums visits by a product with a 0/1 matrix;
    one visit is a copy and two visits one addition (the other terms are exact zeros), exact in
    any summation order."""
    mdp = y_chain()
    probe = [path_from_start(mdp, 4), path_from_start(mdp, 7)]
    res = evaluate(mdp, "rtd", episodes=3, seeds=2, probe=probe)
    pp = res.extras["probe_predictions"]                                  # (2, 4, 2, 5)
    np.testing.assert_array_equal(res.predictions[..., 4], pp[:, :, 0, -1])
    np.testing.assert_array_equal(res.predictions[..., 0], (pp[:, :, 0, 0] + pp[:, :, 1, 0]) / 2)


@pytest.mark.bitwise
def test_a_seed_gets_the_same_predictions_alone_and_in_a_batch():
    """Bit-identical on any machine: with one-hot features every dot product has one nonzero term (exact
    in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS. predictions_from_paths multiplies each seed's (K, P L) block by the same
    0/1 matrix: the same shapes alone and in the batch."""
    mdp = two_corridors()
    both = evaluate(mdp, "rtd", episodes=5, seeds=3, seed=4)
    alone = evaluate(mdp, "rtd", episodes=5, seeds=1, seed=4)
    np.testing.assert_array_equal(both.predictions[:1], alone.predictions)


@pytest.mark.parametrize("probe, message", [
    ([[1, 2, 3]], r"probe\[0\] must start in a start state \[0\], got 1"),
    ([[0, 1, 5]], r"probe\[0\] takes an impossible step 1 -> 5"),
    ([[0, 1], "a"], r"probe must be a non-empty list of state paths"),
    ([[0, 1], [0, 9]], r"probe\[1\] holds states outside \[0, 7\)"),
    ([[0.0, 1.0]], r"probe\[0\] must be a non-empty 1-d sequence of integer states"),
    ([], r"probe must be a non-empty list"),
])
def test_bad_probe_paths_give_one_error_naming_probe(probe, message):
    with pytest.raises(ValueError, match=message):
        evaluate(two_corridors(), "rtd", episodes=1, probe=probe)


def test_ragged_probe_lists_are_padded_with_the_terminal_index():
    paths = check_paths(as_paths([[0, 1, 2, 3], [0, 4]], 7), two_corridors())
    np.testing.assert_array_equal(paths.states, [[0, 1, 2, 3], [0, 4, 7, 7]])
    np.testing.assert_array_equal(paths.lengths, [4, 2])


def _my_td0(episodes, phi, w0=0.0, *, alpha=0.2, on_divergence="raise"):
    """A user's learner: TD(0) by the library's driver, with extras of its own."""
    out = td0(episodes, phi, w0, alpha=alpha, on_divergence=on_divergence)
    return LearnerOutput(out.weights, out.diverged_at, {"mine": True})


@pytest.fixture
def my_learner():
    register_learner(Learner("my_td0", "my TD(0)", kernels=(episode_kernel(_my_td0),), defaults={"alpha": 0.2}))
    yield get_learner("my_td0")
    del LEARNERS["my_td0"]


def test_a_registered_learner_runs_through_evaluate(my_learner):
    mdp = two_corridors()
    mine = evaluate(mdp, "my_td0", episodes=4, seeds=2, alpha=0.3)
    ref = evaluate(mdp, "td0", episodes=4, seeds=2, alpha=0.3)
    np.testing.assert_array_equal(mine.predictions, ref.predictions)
    assert mine.extras == {"mine": True} and mine.config["alpha"] == 0.3
    with pytest.raises(ValueError, match=r"method 'my_td0' does not take \['lam'\]"):
        evaluate(mdp, "my_td0", episodes=1, lam=0.5)


def test_a_registered_learner_runs_through_the_experiments(my_learner, tmp_path):
    from experiments import random_walk, ychain
    assert ychain.main(["--seeds", "2", "--episodes", "5", "--methods", "td0,my_td0", "--no-plot",
                        "--out", str(tmp_path / "y")]) == 0
    res = json.loads((tmp_path / "y" / "results.json").read_text())["methods"]
    assert res["my_td0"]["label"] == "my TD(0)" and len(res["my_td0"]["mean"]) == 6
    with pytest.raises(SystemExit):
        random_walk.main(["--methods", "my_td0", "--out", str(tmp_path / "r")])  # takes no lam


def test_registry_rejects_duplicates_and_bad_records():
    with pytest.raises(ValueError, match="already registered"):
        register_learner(Learner("td0", "x", kernels=(episode_kernel(td0),)))
    with pytest.raises(ValueError, match="predicts must be one of"):
        Learner("x", "x", kernels=(episode_kernel(td0),), predicts="maybe")
    with pytest.raises(ValueError, match=r"method must be one of .*got 'sarsa'"):
        run("sarsa", None, None)


def test_one_name_per_method_in_the_registry():
    assert list(LEARNERS)[:4] == ["td0", "td_lambda", "true_online_td_lambda", "lambda_return"]
    assert [LEARNERS[k].order for k in LEARNERS] == list(range(len(LEARNERS)))   # their order in tables
    assert {k for k, v in LEARNERS.items() if v.predicts == "paths"} >= {"rtd", "ortd", "gru"}
