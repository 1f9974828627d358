"""Bad inputs of the learners and evaluate give one-line errors naming the argument."""
import numpy as np
import pytest

from rvf_tabular import evaluate
from rvf_tabular.envs import y_chain
from rvf_tabular.rtd import RTDConfig, rtd
from rvf_tabular.sampling import sample_episodes, seed_streams
from rvf_tabular.td import td_lambda


def _batch():
    mdp = y_chain()
    return mdp, sample_episodes(mdp, seed_streams(0, 2), 2)


def _nan_at(table, row, col=0):
    t = np.array(table, dtype=float)
    t[row, col] = np.nan
    return t


@pytest.mark.parametrize("call, message", [
    (lambda m, ep: rtd(ep, _nan_at(m.one_hot_features(), 2), alpha=0.5, lam=0.9, gamma=1.0),
     r"phi must be finite, got NaN or inf in rows \[2\]"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0,
                       beta_features=_nan_at(m.one_hot_features(), 1)), r"beta_features must be finite"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), w0=np.full(8, np.inf), alpha=0.5, lam=0.9, gamma=1.0),
     "w0 must be finite"),
    (lambda m, ep: td_lambda(ep, np.ones(10), alpha=0.1, lam=0.5, gamma=1.0),
     r"phi must have shape \(n_states \+ 1, F\) = \(10, F\) with F >= 1, got shape \(10,\)"),
    (lambda m, ep: td_lambda(ep, np.zeros((10, 0)), alpha=0.1, lam=0.5, gamma=1.0), r"F >= 1, got shape \(10, 0\)"),
    (lambda m, ep: td_lambda(ep, m.one_hot_features(), w0=np.zeros(3), alpha=0.1, lam=0.5, gamma=1.0),
     r"w0 must be a scalar or have shape \(8,\), got shape \(3,\)"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=np.zeros(3), lam=0.9, gamma=1.0),
     r"alpha must be a scalar or have shape \(2,\)"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, omega0=np.zeros(2)),
     r"omega0 must be a finite scalar or have shape \(8,\)"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, stepsize=1),
     r"rtd got unknown options \['stepsize'\]"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, threshold="high"),
     r"threshold must be a number, got 'high'"),
    (lambda m, ep: evaluate(m, "td0", episodes=1, features=np.ones(10)), r"features must have shape"),
    (lambda m, ep: evaluate(m, "td0", episodes=1, features=_nan_at(m.one_hot_features(), 0)),
     r"features must be finite"),
])
def test_bad_learner_input_is_one_line_naming_the_argument(call, message):
    mdp, ep = _batch()
    with pytest.raises((ValueError, TypeError), match=message) as info:
        call(mdp, ep)
    assert "\n" not in str(info.value)


def test_rtd_config_validates_once_and_is_reusable():
    mdp, ep = _batch()
    cfg = RTDConfig(alpha=0.5, lam=0.9, gamma=1.0)
    a = rtd(ep, mdp.one_hot_features(), config=cfg)
    b = rtd(ep, mdp.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0)
    np.testing.assert_array_equal(a.weights, b.weights)
    with pytest.raises(ValueError, match="bootstrap must be one of"):
        RTDConfig(bootstrap="q")
    with pytest.raises(TypeError, match="config must be an RTDConfig"):
        rtd(ep, mdp.one_hot_features(), config={"alpha": 0.5})


def test_learners_given_an_mdp_check_their_probe_paths():
    from rvf_tabular.gru import gru
    mdp, ep = _batch()
    with pytest.raises(ValueError, match=r"probe\[0\] takes an impossible step 1 -> 6"):
        rtd(ep, mdp.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, probe=[[0, 1, 6]], mdp=mdp)
    with pytest.raises(ValueError, match=r"probe\[0\] must start in a start state"):
        gru(ep, alpha=0.5, lam=0.9, probe=[[2, 3]], mdp=mdp)


# ---- the experiments' sizes, the registry's records, evaluate's numbers --------------------------------
@pytest.mark.parametrize("module,args,message", [
    ("ptd_figure", ["--lengths", "1000000000"], "--lengths must be integers in [2, 1000]"),
    ("suite", ["--tasks", "ychain:1000000000"], "task length must be an integer in [2, 1000]"),
    ("ptd_figure", ["--lengths", "5", "--curve-length", "7"], "--curve-length must be one of --lengths (5)"),
    ("suite", ["--tasks", "rvf_ychain:5"], "task rvf_ychain has no length"),
    ("suite", ["--methods", "etd:interest"], "each setting must be key=value"),
    ("suite", ["--methods", "etd:nope=1"], "etd has no hyper-parameter 'nope'"),
    ("suite", ["--methods", "lambda_return"], "has no step or streams driver"),
])
def test_experiment_sizes_and_specs_are_one_line_errors(module, args, message, tmp_path, capsys):
    import importlib
    mod = importlib.import_module(f"experiments.{module}")
    with pytest.raises(SystemExit) as exc:
        mod.main(args + ["--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_task_lengths_are_bounded():
    from rvf_tabular.ptd_tasks import make_task, ptd_y_chain
    with pytest.raises(ValueError, match="n .the chain length. must be an integer >= 2 and <= 1000"):
        ptd_y_chain(10**9)
    with pytest.raises(ValueError, match="task rvf_ychain has no length"):
        make_task("rvf_ychain", 5)


@pytest.mark.parametrize("hyper, message", [
    (dict(alpha="0.1"), r"alpha must be a number or an array of numbers, got '0.1'"),
    (dict(alpha=None), r"alpha must be a number or an array of numbers, got None"),
    (dict(alpha=True), r"alpha must be a number or an array of numbers, got True"),
    (dict(lam="x"), r"lam must be a number or an array of numbers, got 'x'"),
    (dict(episodes="5"), r"episodes must be an integer >= 1, got '5'"),
    (dict(seeds=None), r"seeds must be an integer >= 1, got None"),
    (dict(seed=-1), r"seed must be an integer >= 0, got -1"),
])
def test_evaluate_numbers_given_as_strings_or_none_are_one_line(hyper, message):
    with pytest.raises(ValueError, match=message):
        evaluate(y_chain(), "td_lambda", **hyper)


def test_ptd_beta_given_as_a_string_is_one_line():
    from rvf_tabular.envs import random_walk
    with pytest.raises(ValueError, match="beta must be a number or an array of numbers, got 'high'"):
        evaluate(random_walk(5), "ptd", episodes=2, beta="high")


def _fn(episodes, phi, w0=0.0, *, alpha=0.1, on_divergence="raise"):
    raise AssertionError("not run")


def _fn_no_policy(episodes, phi, w0=0.0, *, alpha=0.1):
    raise AssertionError("not run")


@pytest.mark.parametrize("make, error, message", [
    (lambda L: L("x1", "x", _fn, defaults=[1, 2]), TypeError, "defaults must be a dict"),
    (lambda L: L("x2", "x", _fn, defaults={"alpha": 0.1, "lam": 0.5}), ValueError,
     r"defaults name \['lam'\], which fn of learner 'x2' does not take"),
    (lambda L: L("x3", None, _fn), ValueError, "label must be a non-empty string, got None"),
    (lambda L: L("x4", "x", _fn, stream_hyper="alpha"), TypeError, "stream_hyper must be a tuple of hyper-parameter names"),
    (lambda L: L("x5", "x", _fn_no_policy), TypeError, "must take on_divergence="),
    (lambda L: L("x6", "x"), ValueError, "needs a driver"),
    (lambda L: L("x:7", "x", _fn), ValueError, "name must be a non-empty string without"),
])
def test_register_learner_rejects_bad_records(make, error, message):
    from rvf_tabular.learners import Learner
    with pytest.raises(error, match=message):
        make(Learner)


def test_register_learner_replace_must_be_a_bool():
    from rvf_tabular.learners import Learner, register_learner
    with pytest.raises(TypeError, match="replace must be True or False, got 'yes'"):
        register_learner(Learner("x8", "x", _fn), replace="yes")


def test_rms_error_rejects_a_state_listed_twice():
    res = evaluate(y_chain(), "td0", episodes=2)
    with pytest.raises(ValueError, match=r"states must list each state once, got \[0, 0, 1\]"):
        res.rms_error(states=[0, 0, 1])
    np.testing.assert_allclose(res.rms_error(states=[0, 1]) ** 2,
                               ((res.predictions[..., [0, 1]] - res.true_values[[0, 1]]) ** 2).mean(axis=-1))
