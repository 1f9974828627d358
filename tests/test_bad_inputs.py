"""Bad inputs give one-line errors naming the argument: the learners and evaluate, the tabular process
and the returns, the benchmarks' command lines and the shared command-line list types."""
import numpy as np
import pytest

from rvf_tabular import evaluate
from rvf_tabular.processes.envs import y_chain
from rvf_tabular.learners.rtd import RTDConfig, rtd
from rvf_tabular.learners.settings import Real
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from tests.learner_calls import td_lambda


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


@pytest.mark.bitwise
def test_rtd_config_validates_once_and_is_reusable():
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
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
    from rvf_tabular.learners.gru import gru
    mdp, ep = _batch()
    with pytest.raises(ValueError, match=r"probe\[0\] takes an impossible step 1 -> 6"):
        rtd(ep, mdp.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, probe=[[0, 1, 6]], mdp=mdp)
    with pytest.raises(ValueError, match=r"probe\[0\] must start in a start state"):
        gru(ep, alpha=0.5, lam=0.9, probe=[[2, 3]], mdp=mdp)


# ---- the tabular process and the returns: real, finite inputs ------------------------------------
_P = np.array([[0.0, 0.5], [0.0, 0.0]])


@pytest.mark.parametrize("kwargs, error, message", [
    (dict(P=_P.astype(complex)), TypeError, r"P must hold real numbers, got dtype complex128"),
    (dict(P=[[0.0, 0.5j], [0.0, 0.0]]), TypeError, r"P must hold real numbers, got dtype complex128"),
    (dict(P=[["a", "b"], ["c", "d"]]), TypeError, r"P must hold real numbers, got dtype <U1"),
    (dict(P=_P, gamma="0.9"), TypeError, r"gamma must be a real number, got str '0.9'"),
    (dict(P=_P, gamma=True), TypeError, r"gamma must be a real number, got bool True"),
    (dict(P=_P, R=np.full((2, 2), 1j)), TypeError, r"R must hold real numbers"),
    (dict(P=_P, R=[[1.0, np.nan], [0.0, 0.0]]), ValueError, r"R must be finite, got NaN or inf at index \[0, 1\]"),
    (dict(P=[[0.9]], R=[[1e308]]), ValueError,
     r"R and r_terminal must keep the true values finite \(a value bound: .*\), got max \|R\| = 1e\+308"),
    (dict(P=[[0.5, 0.5], [0.0, 0.0]], r_terminal=[0.0, 1e308], R=[[1e308, 1e308], [0.0, 0.0]]), ValueError,
     r"must keep the true values finite"),
])
def test_a_tabular_mdp_needs_real_inputs_and_finite_true_values(kwargs, error, message):
    from rvf_tabular.processes.mdp import TabularMDP

    with pytest.raises(error, match=message) as info:
        TabularMDP(**{"gamma": 0.9, **kwargs})
    assert "\n" not in str(info.value)


def test_a_tabular_mdp_takes_numpy_scalars_and_large_finite_values():
    from rvf_tabular.processes.mdp import TabularMDP

    assert TabularMDP(P=_P, gamma=np.array(0.9)).gamma == 0.9
    assert TabularMDP(P=_P, gamma=np.float32(0.5)).gamma == 0.5
    big = TabularMDP(P=[[0.0]], gamma=0.9, r_terminal=[1e308])     # the largest values that still fit
    assert big.true_values()[0] == 1e308


@pytest.mark.parametrize("kwargs, error, message", [
    (dict(r_t=np.array([1.0, 1j]), discount_t=0.9, v_t=[0.0, 0.0]), TypeError, "r_t must hold real numbers"),
    (dict(r_t=[1.0, 1.0], discount_t=0.9j, v_t=[0.0, 0.0]), TypeError, "discount_t must hold real numbers"),
    (dict(r_t=[1.0, 1.0], discount_t=0.9, v_t=np.array([0.0, 1j])), TypeError, "v_t must hold real numbers"),
    (dict(r_t=[1.0, 1.0], discount_t=0.9, v_t=[0.0, 0.0], lambda_=0.5j), TypeError, "lambda_ must hold real"),
    (dict(r_t=["1", "2"], discount_t=0.9, v_t=[0.0, 0.0]), TypeError, "r_t must hold real numbers, got dtype <U1"),
    (dict(r_t=[1.0, np.inf], discount_t=0.9, v_t=[0.0, 0.0]), ValueError, "r_t must be finite"),
    (dict(r_t=[1.0, 1.0], discount_t=[0.9, np.inf], v_t=[0.0, 0.0]), ValueError, r"discount_t must be in \[0, 1\]"),
    (dict(r_t=[1.0, 1.0], discount_t=0.9, v_t=[0.0, 0.0], lambda_=np.inf), ValueError, r"lambda_ must be in \[0, 1\]"),
])
def test_lambda_returns_refuse_complex_and_non_finite_inputs(kwargs, error, message):
    from rvf_tabular.core.returns import lambda_returns

    with pytest.raises(error, match=message) as info:
        lambda_returns(**kwargs)
    assert "\n" not in str(info.value)


def test_lambda_returns_let_a_diverged_rows_values_through_without_stopping_the_others():
    from rvf_tabular.core.returns import lambda_returns

    with np.errstate(invalid="ignore"):
        G = lambda_returns([[1.0, 1.0], [1.0, 1.0]], 0.5, [[0.0, np.inf], [0.0, 2.0]], 0.5)
    assert not np.isfinite(G[0]).any()
    np.testing.assert_allclose(G[1], [1.0 + 0.5 * (0.5 * 0.0 + 0.5 * 2.0), 2.0])


# ---- benchmark command lines -----------------------------------------------------------------------
@pytest.mark.parametrize("module, argv, fragment", [
    ("benchmarks.bench_ychain", ["--repeats", "0"], "argument --repeats: expected an integer >= 1, got 0"),
    ("benchmarks.bench_cartpole", ["--skip-experiment", "--po"],
     "--skip-experiment runs only the Monte Carlo comparison and --po times an experiment"),
])
def test_benchmark_arguments_that_cannot_be_honoured_exit_2_in_one_line(module, argv, fragment, capsys):
    import importlib

    with pytest.raises(SystemExit) as info:
        importlib.import_module(module).main(argv)
    out = capsys.readouterr()
    err = out.err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1 and fragment in err[0], err
    assert out.out == ""                    # refused before any timing starts


# ---- the shared command-line list types ----------------------------------------------------------
def test_name_list_maps_aliases_and_refuses_empty_unknown_and_repeated_names():
    import argparse

    from rvf_tabular.toolkit.cli import name_list

    parse = name_list(("td0", "rtd"), {"rtd0": "rtd"}, "methods")
    assert parse(" td0 , rtd0") == ["td0", "rtd"]
    for text, message in (("td0,,rtd", "got an empty name in 'td0,,rtd'"), ("td0,x", "got 'x'"),
                          ("rtd,rtd0", "'rtd' is listed more than once")):
        with pytest.raises(argparse.ArgumentTypeError, match=message):
            parse(text)


@pytest.mark.parametrize("module", ["ptd_figure", "suite"])
@pytest.mark.parametrize("methods, message", [
    ("td0,,rtd", "argument --methods: expected methods separated by single commas, got an empty name in 'td0,,rtd'"),
    ("ptd,", "got an empty name in 'ptd,'"),
    ("", "got an empty name in ''"),
    ("ptd,ptd", "argument --methods: 'ptd' is listed more than once"),
    (" ptd , ptd", "'ptd' is listed more than once"),
    ("etd_fixed,etd:interest=fixed", "'etd:interest=fixed' is listed more than once"),   # an earlier name
    ("rtd_typed,ptd,rtd:beta_features=observation_type", "'rtd:beta_features=observation_type' is listed more"),
    ("rtd:lam=0.9:view=offline,rtd:view=offline:lam=0.90", "'rtd:lam=0.9:view=offline' is listed more than once"),
    ("ptd,nope", "argument --methods: expected methods from td0,"),
    ("mc", "got 'mc'"),                                                   # a plugin's name, plugin not loaded
])
def test_method_lists_with_an_empty_unknown_or_repeated_name_exit_2_before_running(module, methods, message,
                                                                                    tmp_path, capsys):
    import importlib

    from rvf_tabular.learners import specs as learners
    learners._SAID.clear()
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        importlib.import_module(f"experiments.{module}").main(["--methods", methods, "--out", str(out)])
    assert exc.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err       # no note about an earlier name before the error
    assert captured.out == "" and not out.exists()           # refused before the output folder or any run


@pytest.mark.parametrize("module", ["ptd_figure", "suite"])
def test_method_lists_keep_settings_earlier_names_and_plugin_names(module, tmp_path):
    import importlib
    import sys
    from pathlib import Path

    from rvf_tabular.learners import LEARNERS

    mod = importlib.import_module(f"experiments.{module}")
    out = str(tmp_path / "out")
    args = mod.parse_args(["--methods", " ptd , etd_fixed,rtd:lam=0.9:view=offline,ortd:lam=0.9:view=offline,"
                           "rtd:view=offline", "--out", out])
    assert args.methods == ["ptd", "etd:interest=fixed", "rtd:lam=0.9:view=offline", "ortd:lam=0.9:view=offline",
                            "rtd:view=offline"]
    defaults = getattr(mod, "ALL_METHODS", None) or getattr(mod, "DEFAULT_METHODS")
    assert mod.parse_args(["--out", out]).methods == list(defaults)
    plugin = str(Path(__file__).resolve().parents[1] / "examples" / "every_visit_mc.py")
    before, modules = dict(LEARNERS), set(sys.modules)
    try:                                     # the plugin's name is allowed once the plugin is loaded
        assert mod.parse_args(["--plugin", plugin, "--methods", "mc,ptd", "--out", out]).methods == ["mc", "ptd"]
    finally:
        LEARNERS.clear()
        LEARNERS.update(before)
        for m in set(sys.modules) - modules:
            if m.startswith("rvf_plugin_"):
                del sys.modules[m]


# ---- the experiments' sizes, the registry's records, evaluate's numbers --------------------------------
@pytest.mark.parametrize("module,args,message", [
    ("ptd_figure", ["--lengths", "1000000000"], "--lengths must be integers in [2, 1000]"),
    ("suite", ["--tasks", "ychain:1000000000"], "task length must be an integer in [2, 1000]"),
    ("ptd_figure", ["--lengths", "5", "--curve-length", "7"], "--curve-length must be one of --lengths (5)"),
    ("suite", ["--tasks", "rvf_ychain:5"], "task rvf_ychain has no length"),
    ("suite", ["--methods", "etd:interest"], "each setting must be key=value"),
    ("suite", ["--methods", "etd:nope=1"], "etd has no setting 'nope'"),
    ("suite", ["--methods", "etd:alpha=0.1:alpha=0.2"], "'alpha' is given twice"),
    ("suite", ["--methods", "lambda_return:lam=2"], "lam must be a number in [0, 1], got 2"),
    ("ptd_figure", ["--methods", "gru:hidden=2.5"], "hidden must be an integer in [1, 10000], got 2.5"),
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
    from rvf_tabular.processes.tasks import make_task, ptd_y_chain
    with pytest.raises(ValueError, match="n .the chain length. must be an integer >= 2 and <= 1000"):
        ptd_y_chain(10**9)
    with pytest.raises(ValueError, match="task rvf_ychain has no length"):
        make_task("rvf_ychain", 5)


@pytest.mark.parametrize("hyper, message", [
    (dict(alpha="0.1"), r"method td_lambda: alpha must be a number >= 0, got '0.1'"),
    (dict(alpha=None), r"method td_lambda: alpha must be a number >= 0, got None"),
    (dict(alpha=True), r"method td_lambda: alpha must be a number >= 0, got True"),
    (dict(lam="x"), r"method td_lambda: lam must be a number in \[0, 1\], got 'x'"),
    (dict(episodes="5"), r"episodes must be an integer >= 1, got '5'"),
    (dict(seeds=None), r"seeds must be an integer >= 1, got None"),
    (dict(seed=-1), r"seed must be an integer >= 0, got -1"),
])
def test_evaluate_numbers_given_as_strings_or_none_are_one_line(hyper, message):
    with pytest.raises(ValueError, match=message):
        evaluate(y_chain(), "td_lambda", **hyper)


def test_ptd_beta_given_as_a_string_is_one_line():
    from rvf_tabular.processes.envs import random_walk
    with pytest.raises(ValueError, match="method ptd: beta must be a number or per-state array in \\[0, 1\\], or a "
                                         "task's 'beta', got 'high'"):
        evaluate(random_walk(5), "ptd", episodes=2, beta="high")


def _fn(episodes, phi, w0=0.0, *, alpha=0.1, on_divergence="raise"):
    raise AssertionError("not run")


def _fn_no_policy(episodes, phi, w0=0.0, *, alpha=0.1):
    raise AssertionError("not run")


def _steps(hyper, B, gamma):
    raise AssertionError("not run")


@pytest.mark.parametrize("make, error, message", [
    (lambda L: L("x1", "x", _steps, defaults=[1, 2]), TypeError, "defaults must be a dict"),
    (lambda L: L("x2", "x", _steps, defaults={"alpha": 0.1}, search={"beta": (1.0,)}), ValueError,
     r"learner 'x2': search names \['beta'\], which are not in defaults"),
    (lambda L: L("x2b", "x", _steps, defaults={"alpha": 0.1}, task_params={"lam": "lam_td"}), ValueError,
     r"learner 'x2b': task_params names \['lam'\], which are not in defaults"),
    (lambda L: L("x2c", "x", _steps, defaults={"alpha": 0.1}, per_state=("beta",)), ValueError,
     r"learner 'x2c': per_state names \['beta'\], which are not in defaults"),
    (lambda L: L("x2d", "x", _steps, defaults={"alpha": -0.1}, allowed={"alpha": Real(0.0, None)}), ValueError,
     r"method x2d: alpha must be a number >= 0, got -0.1"),
    (lambda L: L("x3", None, _steps), ValueError, "label must be a non-empty string, got None"),
    (lambda L: L("x4", "x", _steps, stream_hyper="alpha"), TypeError, "stream_hyper must be a tuple of setting names"),
    (lambda L: L("x5", "x", _fn_no_policy), TypeError, "must be a step factory"),
    (lambda L: L("x6", "x"), ValueError, "needs a way to run"),
    (lambda L: L("x:7", "x", _steps), ValueError, "name must be a non-empty string without"),
])
def test_register_learner_rejects_bad_records(make, error, message):
    from rvf_tabular.learners import Learner
    with pytest.raises(error, match=message):
        make(Learner)


def test_register_learner_replace_must_be_a_bool():
    from rvf_tabular.learners import Learner, register_learner
    with pytest.raises(TypeError, match="replace must be True or False, got 'yes'"):
        register_learner(Learner("x8", "x", _steps), replace="yes")


def test_rms_error_rejects_a_state_listed_twice():
    res = evaluate(y_chain(), "td0", episodes=2)
    with pytest.raises(ValueError, match=r"states must list each state once, got \[0, 0, 1\]"):
        res.rms_error(states=[0, 0, 1])
    np.testing.assert_allclose(res.rms_error(states=[0, 1]) ** 2,
                               ((res.predictions[..., [0, 1]] - res.true_values[[0, 1]]) ** 2).mean(axis=-1))


def test_a_divergence_error_survives_pickling_for_worker_processes():
    import pickle
    from rvf_tabular.core.errors import DivergenceError
    for err in (DivergenceError("rtd", 3, 7), DivergenceError("gru", 1, 2, "non-finite beta")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is DivergenceError and str(back) == str(err)
        assert (back.method, back.seed, back.episode, back.detail) == (err.method, err.seed, err.episode, err.detail)
