"""python -m experiments.mujoco_reproduce: a run retrained from its summary gives the same curve, exactly;
otherwise it names what differs in the environment, the largest relative difference per column, and
exits 0 (identical), 3 (within --tolerance), 1 (differs) or 2 (bad input)."""
import glob
import json
import os
import shutil
import subprocess
import sys

import pytest

from rvf_tabular.deep import algos

pytest.importorskip("mujoco")

from rvf_tabular.deep import runs
from experiments import mujoco_reproduce as R
from rvf_tabular.deep.common import signature_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """An R-PPO run of two iterations on InvertedPendulum, trained through experiments.mujoco."""
    out = str(tmp_path_factory.mktemp("runs") / "rppo")
    from rvf_tabular.deep.ppo import PPOConfig
    runs.run_experiment("InvertedPendulum-v4", "rppo", PPOConfig(total_steps=4096, noise=0.1), 3, out,
                     critic_kwargs={"backprop_steps": 3, "clip": "separate"}, eval_episodes=0)
    return out


def test_a_run_reproduces_exactly_and_a_changed_value_is_found(short_run, tmp_path, capsys):
    assert R.main([short_run, "--iterations", "2", "--quiet"]) == 0
    assert "identical (2 rows" in capsys.readouterr().out
    tampered = tmp_path / "tampered"
    shutil.copytree(short_run, tampered)
    d = json.load(open(tampered / "results.json"))
    d["curve"]["value_loss"][1] *= 1 + 1e-12                 # one rounding's worth, in row 2
    (tampered / "results.json").write_text(json.dumps(d))
    assert R.main([short_run, str(tampered), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "differs at row 2, column value_loss" in out and "1 of 2 runs reproduce exactly" in out
    assert "largest relative difference per column over 2 rows: value_loss 1.0e-12" in out


def test_tolerance_statuses_and_exit_codes(short_run, tmp_path, capsys):
    tampered = tmp_path / "tampered"
    shutil.copytree(short_run, tampered)
    d = json.load(open(tampered / "results.json"))
    d["curve"]["value_loss"][0] *= 1 + 1e-9
    (tampered / "results.json").write_text(json.dumps(d))
    args = [str(tampered), "--iterations", "1", "--quiet"]
    assert R.main(args + ["--tolerance", "1e-8"]) == R.EXIT_WITHIN_TOLERANCE == 3
    out = capsys.readouterr().out
    assert "within tolerance 1e-08 (first difference at row 1, column value_loss)" in out
    assert R.main(args + ["--tolerance", "1e-10"]) == R.EXIT_DIFFERS == 1
    assert "differs at row 1, column value_loss" in capsys.readouterr().out
    assert R.main([short_run, str(tampered), "--iterations", "1", "--quiet", "--tolerance", "1e-8"]) == 3
    assert "1 of 2 runs reproduce exactly, 1 within tolerance 1e-08, 0 differ" in capsys.readouterr().out
    assert R.main([short_run, "--iterations", "1", "--quiet", "--tolerance", "1e-8"]) == R.EXIT_IDENTICAL == 0


def test_exit_status_is_the_worst_run():
    assert R.exit_status(["identical", "identical"]) == 0
    assert R.exit_status(["identical", "within tolerance"]) == 3
    assert R.exit_status(["within tolerance", "differs", "identical"]) == 1


def test_largest_relative_difference_per_column():
    recorded = {"wall_time": [1.0, 2.0], "a": [1.0, 2.0], "b": [4, 5], "c": [None, 1.0], "d": [0.5, 0.5]}
    curve = [{"wall_time": 7.0, "a": 1.0 + 1e-9, "b": 4, "c": None, "d": 0.5},
             {"wall_time": 8.0, "a": 2.0 + 1e-6, "b": 6, "c": 1.0}]
    cols = R.column_differences(recorded, curve, 2)
    assert set(cols) == {"a", "b", "d"}                      # wall_time not compared, c equal
    assert cols["a"][:2] == (pytest.approx(1e-6 / (2 + 1e-6)), 2)     # the larger of the two rows
    assert cols["b"] == (pytest.approx(1 / 6), 2, 5, 6) and cols["d"][0] == float("inf")   # d missing in row 2
    assert R.relative_difference(None, 0.5) == R.relative_difference(0.5, "x") == float("inf")
    assert R.relative_difference(-2.0, -2.0) == R.relative_difference(0, 0.0) == 0.0
    assert R.relative_difference(-1.0, 1.0) == 2.0
    status, text = R.verdict(recorded, curve, 2, tolerance=1.0)
    assert status == "differs" and "d (row 2: recorded 0.5, now 'missing')" in text   # a missing value never passes
    status, text = R.verdict({"a": [1.0]}, [{"a": 1.0 + 2e-12}], 1, tolerance=1e-11)
    assert status == "within tolerance" and "a 2.0e-12" in text and "(0 of 1 columns identical)" in text
    assert R.verdict({"a": [1.0]}, [{"a": 1.0}], 1)[0] == "identical"
    assert R.verdict({"a": [1.0, 1.0]}, [{"a": 1.0}], 2)[0] == "differs"


def _machine(**change):
    from rvf_tabular.toolkit.output import machine_info

    m = machine_info()
    for path, value in change.items():
        *outer, last = path.split("__")
        node = m
        for key in outer:
            node = node[key]
        node[last] = value
    return m


def test_the_environment_diff_names_versions_cpu_simd_and_blas():
    here = {"versions": {"numpy": "2.4.6", "mujoco": "4.1.0"}, "machine": _machine(), "git_commit": "b" * 40}
    assert R.environment_differences({"versions": dict(here["versions"]), "machine": _machine()}, here) == []
    old = {"versions": {"numpy": "2.4.6", "mujoco": "4.0.1"}, "git_commit": "a" * 40,
           "machine": _machine(cpu="Some Other CPU", python="3.10.1", simd__dispatched=["NO_SUCH_TARGET"],
                               simd__cpu_features=["SSE", "NO_SUCH_FEATURE"], blas__core="NO_SUCH_CORE")}
    diffs = R.environment_differences(old, here)
    assert "mujoco 4.0.1 -> 4.1.0" in diffs and not any(d.startswith("numpy") for d in diffs)
    cur = here["machine"]
    assert f"CPU Some Other CPU -> {cur['cpu']}" in diffs and f"python 3.10.1 -> {cur['python']}" in diffs
    assert any(d.startswith("NumPy SIMD dispatched [NO_SUCH_TARGET] -> ") for d in diffs)
    assert any(d.startswith("CPU features ") and "now without NO_SUCH_FEATURE" in d for d in diffs)
    assert f"BLAS core NO_SUCH_CORE -> {cur['blas']['core']}" in diffs
    line = R.environment_line("RUN", old, here)
    assert line.startswith("RUN: recorded at commit aaaaaaa, retrained at bbbbbbb; environment differs: ")
    assert R.environment_line("RUN", {**old, "versions": here["versions"], "machine": cur, "git_commit": "b" * 40},
                              here) == "RUN: at commit bbbbbbb; environment as recorded"


def test_a_committed_summary_without_a_machine_record_says_so():
    early = os.path.join(ROOT, "docs", "mujoco", "runs", "Hopper-v4_ppo_noise0.1_seed0", "results.json")
    rec = R.recorded_environment(json.load(open(early)))
    assert rec["machine"] is None and rec["git_commit"] is None and rec["versions"]["mujoco"] == "4.0.1"
    here = {"versions": {**rec["versions"], "mujoco": "4.1.0"}, "machine": _machine(), "git_commit": "c" * 40}
    line = R.environment_line("RUN", rec, here)
    assert line.startswith("RUN: no commit recorded; environment differs: mujoco 4.0.1 -> 4.1.0; no machine record")
    assert "unknown" in line


def test_a_new_run_records_its_machine_and_matches_this_one(short_run):
    rec = R.recorded_environment(json.load(open(os.path.join(short_run, "results.json"))))
    assert rec["machine"]["simd"] is not None and rec["machine"]["blas"] is not None
    assert R.environment_differences(rec, R.current_environment()) == []


def test_time_columns_are_not_compared_but_every_computed_one_is():
    recorded = {"wall_time": [1.0], "sps": [2.0], "loss": [0.5], "beta_mean": [0.4]}
    assert R.first_difference(recorded, [{"wall_time": 9.0, "sps": 9.0, "loss": 0.5, "beta_mean": 0.4}], 1) is None
    assert R.first_difference(recorded, [{"loss": 0.5}], 1) == ("beta_mean", 1, 0.4, "missing")
    assert R.first_difference(recorded, [], 1)[0] == "rows"


def test_every_committed_summary_rebuilds_its_recorded_configuration():
    runs = sorted(glob.glob(os.path.join(ROOT, "docs", "mujoco", "runs", "*", "results.json")))
    assert len(runs) >= 100
    for path in runs:
        d = json.load(open(path))
        cfg = algos.config_from_signature(d["algo"], d["signature"])
        rebuilt = json.loads(json.dumps(signature_config(cfg)))
        assert rebuilt == d["signature"]["config"], path


def _summary(folder, algo="ppo", env_id="Hopper-v4", config=None):
    """A minimal results.json of experiments.mujoco with one curve row."""
    sig = {"env_id": env_id, "algo": algo, "seed": 0, "config": config or {"total_steps": 2048}}
    d = {"experiment": "mujoco", "algo": algo, "signature": sig, "curve": {"iteration": [1]}}
    (folder / "results.json").write_text(json.dumps(d))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "experiments.mujoco_reproduce", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("make,args,needles", [
    (lambda d: None, ["--iterations", "2"], ["no results.json"]),
    (lambda d: (d / "results.json").write_text("{"), [], ["cannot be read"]),
    (lambda d: (d / "results.json").write_text('{"experiment": "ychain"}'), [], ["not a run summary"]),
    (lambda d: None, ["--iterations", "0"], ["--iterations", "0"]),
    (lambda d: _summary(d, algo="sac"), [], ["algo 'sac'"]),
    (lambda d: _summary(d, env_id="NoSuchEnv-v0"), [], ["NoSuchEnv-v0"]),
    (lambda d: _summary(d, config={"no_such_field": 1}), [], ["does not make a config", "no_such_field"]),
    (_summary, ["--tolerance=-1e-6"], ["--tolerance", ">= 0", "-1e-6"]),
    (_summary, ["--tolerance", "nan"], ["--tolerance", "finite", "nan"]),
    (_summary, ["--tolerance", "1e-6x"], ["--tolerance", "a number", "1e-6x"]),
])
def test_bad_input_is_one_line_with_exit_2(tmp_path, make, args, needles):
    make(tmp_path)
    proc = run_cli(str(tmp_path), *args)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert len(proc.stderr.strip().splitlines()) == 1 and all(n in last for n in needles), proc.stderr


def test_more_iterations_than_recorded_rows_is_refused_before_training(short_run):
    proc = run_cli(short_run, "--iterations", "3")
    assert proc.returncode == 2 and "--iterations must be <= the 2 rows" in proc.stderr
    assert "retraining" not in proc.stderr
