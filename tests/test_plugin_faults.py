"""A plugin learner that breaks its contract is named in one line, never a traceback: through the API
(``evaluate``, ``learners.run``, the task paths of the suite and ptd_figure) a ``LearnerError``; from
every experiment's command line one stderr line naming the learner, its file and what was expected,
exit status 1 (``--debug``: the traceback). Bad arguments stay exit status 2."""
import importlib
import json
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rvf_tabular import evaluate
from rvf_tabular.learners import (LEARNERS, Kernel, Learner, LearnerError, PluginError, load_plugin, parse_method,
                                  register_learner, run)
from rvf_tabular.learners.settings import Real
from rvf_tabular.processes.envs import y_chain
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from rvf_tabular.processes.tasks import make_task, sample_feature_streams

ROOT = Path(__file__).resolve().parents[1]
FAULTY = "tests/plugins/faulty.py"                     # as a user gives it, from the repository's root

#: learner -> what its one line says was wrong (tests/plugins/faulty.py)
FAULTS = {
    "step_none": r"its step \(transition 0\) returned None; expected the carry: an object whose theta is a \(\d+, \d+\) float array",
    "step_raises": "its step raised RuntimeError at transition 0: the step went wrong",
    "init_bad": r"its init returned theta float64 of shape \(\d+, 1\); expected the carry",
    "factory_bad": r"its step factory returned function; expected \(init, step\), two functions",
    "wrong_shape": r"returned float64 weights of shape \(\d+, \d+, 97\); expected \(\d+, K, \d+\) real numbers",
    "wrong_type": r"returned ndarray; expected a LearnerOutput",
    "kernel_raises": "its kernel 'whole' raised KeyError: 'no such column'",
}
STEP_FAULTS = ["step_none", "step_raises", "init_bad", "factory_bad"]   # those with a step factory (CartPole)


@pytest.fixture
def faulty(clean_registry):
    load_plugin(str(ROOT / FAULTY))


# ---- the API ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(FAULTS))
def test_evaluate_and_run_name_the_learner_its_file_and_what_was_expected(name, faulty):
    with pytest.raises(LearnerError, match=rf"^learner '{name}' \(registered by .*tests/plugins/faulty.py\): "
                                           + FAULTS[name]) as exc:
        evaluate(y_chain(), name, episodes=3, seeds=2)
    assert "\n" not in str(exc.value)
    mdp = y_chain()
    ep = sample_episodes(mdp, seed_streams(0, 2), 3)
    with pytest.raises(LearnerError, match=FAULTS[name]):
        run(name, ep.as_streams(), mdp.one_hot_features(), gamma=mdp.gamma, alpha=0.1, lam=0.5)
    err = pickle.loads(pickle.dumps(exc.value))          # crosses a worker pool's process boundary intact
    assert type(err) is LearnerError and str(err) == str(exc.value)


@pytest.mark.parametrize("name", list(FAULTS))
def test_the_task_paths_of_the_suite_and_ptd_figure_name_the_learner(name, faulty):
    from rvf_tabular.evaluate import run_task, run_task_batch
    from rvf_tabular.toolkit.search import search_tasks
    tasks = {n: make_task("ychain", n) for n in (3, 5)}
    streams = sample_feature_streams(tasks[3], seed=0, seeds=2, episodes=3)
    with pytest.raises(LearnerError, match=FAULTS[name]):
        run_task(tasks[3], name, streams, {})
    with pytest.raises(LearnerError, match=FAULTS[name]):
        run_task_batch([(tasks[3], streams, {}), (tasks[5], sample_feature_streams(tasks[5], seed=0, seeds=2,
                                                                                      episodes=3), {})], name)
    with pytest.raises(LearnerError, match=FAULTS[name]):
        search_tasks(name, tasks, seed=1, seeds=2, episodes=3)


def test_a_divergence_and_the_built_ins_own_errors_are_not_faults(clean_registry):
    from rvf_tabular.core.errors import DivergenceError
    with pytest.raises(DivergenceError):
        evaluate(y_chain(), "td0", episodes=5, seeds=1, alpha=1e300)
    with pytest.raises(ValueError, match="beta must be given for ortd"):
        run("ortd", sample_episodes(y_chain(), seed_streams(0, 1), 2).as_streams(), y_chain().one_hot_features(),
            gamma=1.0, kernels=False)


def test_a_check_that_breaks_is_named_and_one_that_refuses_is_a_bad_setting(clean_registry):
    def broken(settings):
        raise AttributeError("no attribute 'x'")

    def refuses(settings):
        if settings["alpha"] > 1:
            raise ValueError("alpha above 1 diverges here")
    steps = LEARNERS["td0"].stream
    register_learner(Learner("chk_broken", "x", steps, {"alpha": 0.1}, stream_hyper=("alpha",), check=broken))
    register_learner(Learner("chk_refuses", "x", steps, {"alpha": 0.1}, stream_hyper=("alpha",), check=refuses))
    with pytest.raises(LearnerError, match=r"learner 'chk_broken' \(registered by [\w.]*test_plugin_faults\): its check "
                                           r"of the settings raised AttributeError: no attribute 'x'"):
        parse_method("chk_broken:alpha=0.5")
    with pytest.raises(ValueError, match="method chk_refuses:alpha=2: alpha above 1 diverges here"):
        parse_method("chk_refuses:alpha=2")


# ---- registration ---------------------------------------------------------------------------------------
def _steps(hyper, B, gamma):
    raise AssertionError("not run")


@pytest.mark.parametrize("make, error, message", [
    (lambda: Learner("r1", "x", _steps, {"alpha": 0.1}, search={"beta": (1.0,)}), ValueError,
     r"search names \['beta'\], which are not in defaults"),
    (lambda: Learner("r2", "x", _steps, {"alpha": 0.1}, task_params={"lam": "lam_td"}), ValueError,
     r"task_params names \['lam'\]"),
    (lambda: Learner("r3", "x", _steps, {"alpha": 0.1}, per_state=("beta",)), ValueError, r"per_state names \['beta'\]"),
    (lambda: Learner("r4", "x", _steps, {"alpha": 0.1}, stream_hyper=("lam",)), ValueError, r"stream_hyper names \['lam'\]"),
    (lambda: Learner("r5", "x", _steps, {"alpha": 0.1}, allowed={"lam": None}), ValueError, r"allowed names \['lam'\]"),
    (lambda: Learner("r6", "x", _steps, {"alpha": 0.1}, search={"alpha": (0.1, -1.0)},
                     allowed={"alpha": Real(0.0)}), ValueError,
     r"method r6 \(search\): alpha must be a number >= 0, got -1.0"),
    (lambda: Learner("r7", "x", _steps, {"lam": float("nan")}), ValueError, r"default lam=nan must be a finite number"),
    (lambda: Learner("r8", "x", lambda hyper, B: None, {"alpha": 0.1}), TypeError, "must be a step factory"),
    (lambda: Learner("r9", "x", lambda hyper, B, gamma, extra: None, {"alpha": 0.1}), TypeError,
     r"it also asks for \['extra'\]"),
    (lambda: Learner("r10", "x", _steps, {"alpha": 0.1}, check=lambda: None), TypeError,
     "check must take 1 positional argument"),
    (lambda: Learner("r11", "x", kernels=(Kernel("k", lambda: None, lambda i: i),)),
     TypeError, "kernel 'k' accepts must take 1 positional argument"),
    (lambda: Learner("r12", "x", _steps, {"alpha": 0.1}, description=3), TypeError, "description must be a string"),
    (lambda: Learner("r13", "x", _steps, {"trace": "accumulating"}, stream_hyper=("trace",)), ValueError,
     "trace is in stream_hyper .* its default must be a number or None, got 'accumulating'"),
])
def test_register_learner_checks_every_field_against_the_learner(make, error, message):
    with pytest.raises(error, match=message):
        make()


# ---- plugins that register nothing -------------------------------------------------------------------
def test_a_module_or_a_file_that_registers_nothing_is_refused_alike(tmp_path, monkeypatch, clean_registry):
    (tmp_path / "nothing_here.py").write_text("x = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for source in ("nothing_here", str(tmp_path / "nothing_here.py")):
        for _ in range(2):                                   # a second load says the same
            with pytest.raises(PluginError, match=r"registers no learner"):
                load_plugin(source)
    sys.modules.pop("nothing_here", None)


def test_a_module_whose_learners_were_removed_is_refused_and_one_imported_plainly_is_accepted(tmp_path, monkeypatch,
                                                                                             clean_registry):
    (tmp_path / "mine_plain.py").write_text(
        "from rvf_tabular.learners import LEARNERS, Learner, register_learner\n"
        "register_learner(Learner('mine_plain', 'mine', LEARNERS['td0'].stream, {'alpha': 0.1}, stream_hyper=('alpha',)))\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        importlib.import_module("mine_plain")                # imported as a module, not through load_plugin
        assert load_plugin("mine_plain") == ["mine_plain"]
        del LEARNERS["mine_plain"]
        with pytest.raises(PluginError, match=r"imported before, and no learner it registered is registered now"):
            load_plugin("mine_plain")
    finally:
        sys.modules.pop("mine_plain", None)


# ---- the command lines --------------------------------------------------------------------------------
CARTPOLE = ["--samples", "2", "--transitions", "60", "--gt-states", "10", "--rollouts", "3", "--features", "fourier",
            "--window", "4"]
ARGS = {
    "ychain": ["--seeds", "2", "--episodes", "3", "--no-plot"],
    "random_walk": ["--runs", "2", "--alphas", "2", "--lambdas", "0", "0.5", "--episodes", "2"],
    "cartpole": CARTPOLE + ["--order", "1", "--eval-every", "30", "--vbeta-every", "60", "--no-search"],
    "cartpole_po": CARTPOLE + ["--noises", "0.3"],
    "suite": ["--tasks", "ychain:3", "--seeds", "2", "--search-seeds", "2", "--episodes", "3", "--workers", "1"],
    "ptd_figure": ["--tasks", "ychain", "--lengths", "3", "--seeds", "2", "--search-seeds", "2", "--episodes", "3",
                   "--workers", "1"],
}


def _methods(module, name):
    return ["--methods", name] if module == "random_walk" else ["--methods", "td0," + name]


def _cli(module, *argv):
    return subprocess.run([sys.executable, "-m", f"experiments.{module}", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.parametrize("module, name", [(m, n) for m in ARGS for n in
                                           (STEP_FAULTS if m.startswith("cartpole") else list(FAULTS))])
def test_every_experiment_names_a_faulty_plugin_in_one_line_and_exits_1(module, name, tmp_path):
    proc = _cli(module, "--plugin", FAULTY, *_methods(module, name), *ARGS[module], "--out", str(tmp_path / "o"))
    assert proc.returncode == 1, proc.stderr[-3000:]
    line = proc.stderr.strip().splitlines()[-1]
    expected = rf"learner '{name}' \(registered by tests/plugins/faulty.py\): " + FAULTS[name]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert line.startswith(f"python -m experiments.{module}: error: learner '{name}'"), line
    assert line.endswith("(--debug shows the traceback)")
    assert re.search(expected, line), line


@pytest.mark.parametrize("module", list(ARGS))
def test_debug_shows_the_traceback(module, tmp_path):
    proc = _cli(module, "--plugin", FAULTY, *_methods(module, "step_raises"), *ARGS[module], "--debug",
                "--out", str(tmp_path / "o"))
    assert proc.returncode == 1
    assert "Traceback" in proc.stderr and "RuntimeError: the step went wrong" in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("rvf_tabular.learners.registry.LearnerError: learner "
                                                           "'step_raises'")


@pytest.mark.parametrize("module", list(ARGS))
def test_a_plugin_module_or_file_that_registers_nothing_is_one_line_and_exit_2(module, tmp_path):
    (tmp_path / "empty_plugin.py").write_text("x = 1\n")
    for source in (str(tmp_path / "empty_plugin.py"), "empty_plugin"):
        proc = subprocess.run([sys.executable, "-m", f"experiments.{module}", "--plugin", source, *ARGS[module],
                               "--out", str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True, timeout=300,
                              env={**os.environ, "PYTHONPATH": f"{tmp_path}"})
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
        assert "--plugin: plugin" in lines[0] and "registers no learner" in lines[0]


def test_a_lambda_where_every_alpha_diverges_is_reported_not_a_crash(tmp_path, capsys, clean_registry):
    """The random walk with a plugin whose values are NaN at lambda 1: that lambda has no best alpha
    (null, named on stderr); the other lambdas are drawn; exit status 0. NaN at every lambda: exit 1."""
    import json
    from experiments import random_walk
    out = tmp_path / "rw"
    assert random_walk.main(["--plugin", str(ROOT / FAULTY), "--methods", "nan_at_lam1", "td_lambda", "--runs", "2",
                             "--alphas", "3", "--lambdas", "0.5", "1", "--episodes", "2", "--out", str(out)]) == 0
    best = json.loads((out / "results.json").read_text())["best"]
    assert best["nan_at_lam1"][1] == {"lam": 1.0, "alpha": None, "error": None}
    assert best["nan_at_lam1"][0]["alpha"] is not None and all(b["alpha"] is not None for b in best["td_lambda"])
    assert "nan_at_lam1: every alpha diverged at lambda 1" in capsys.readouterr().err
    assert random_walk.main(["--plugin", str(ROOT / FAULTY), "--methods", "nan_at_lam1", "--runs", "2", "--alphas",
                             "2", "--lambdas", "1", "--episodes", "2", "--out", str(tmp_path / "rw2")]) == 1
    assert "nan_at_lam1 diverged at every point of the sweep" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        random_walk.main(["--lambdas", "nan", "--out", str(tmp_path / "rw3")])
    assert exc.value.code == 2


def test_the_help_says_what_the_exit_statuses_and_divergence_mean(capsys):
    from experiments import ychain
    with pytest.raises(SystemExit):
        ychain.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "diverges on every seed has no curve, is named on stderr and makes the exit status 1" in text
    assert "exit status: 0 when the run is done; 1 when a learner or plugin broke its contract" in text
    assert "--debug" in text


def test_one_line_errors_turns_a_learner_or_plugin_error_into_one_line_and_exit_1(capsys):
    from rvf_tabular.toolkit.cli import one_line_errors, run_main

    def main(argv=None):
        if "--plugin-fails" in argv:
            raise PluginError("plugin 'x.py' failed to import: ImportError: no")
        if "--exit" in argv:
            raise SystemExit(2)
        raise LearnerError("learner 'x' (registered by x.py): its step raised\nRuntimeError")
    wrapped = one_line_errors(main)
    assert wrapped([]) == 1 and run_main(main, ["--plugin-fails"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err == [f"python -m {__name__}: error: learner 'x' (registered by x.py): its step raised RuntimeError "
                   "(--debug shows the traceback)",
                   f"python -m {__name__}: error: plugin 'x.py' failed to import: ImportError: no "
                   "(--debug shows the traceback)"]
    with pytest.raises(LearnerError):
        wrapped(["--debug"])
    with pytest.raises(SystemExit):
        wrapped(["--exit"])
    with pytest.raises(ValueError):                  # anything else is not a plugin's fault: its traceback
        one_line_errors(lambda argv=None: int("x"))([])


def test_evaluate_says_the_initial_value_is_v0():
    with pytest.raises(ValueError, match=r"evaluate takes the initial value as v0= .*, not w0="):
        evaluate(y_chain(), "td0", episodes=2, w0=0.5)
    assert evaluate(y_chain(), "td0", episodes=2, v0=0.5, alpha=0.0).values[0, -1, 0] == 0.5
    task = make_task("ychain", 3)
    w = np.arange(1.0, task.n_features + 1)
    res = evaluate(task, "td0", episodes=2, seeds=1, v0=w, alpha=0.0)
    np.testing.assert_array_equal(res.weights[0, -1], w)          # on a task v0 is the initial weights, not ignored
