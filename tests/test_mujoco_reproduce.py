"""python -m experiments.mujoco_reproduce: a run retrained from its summary gives the same curve, exactly."""
import glob
import json
import os
import shutil
import subprocess
import sys

import pytest

pytest.importorskip("mujoco")

from experiments import mujoco as M
from experiments import mujoco_reproduce as R
from rvf_tabular.deep.common import signature_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """An R-PPO run of two iterations on InvertedPendulum, trained through experiments.mujoco."""
    out = str(tmp_path_factory.mktemp("runs") / "rppo")
    from rvf_tabular.deep.ppo import PPOConfig

    M.run_experiment("InvertedPendulum-v4", "rppo", PPOConfig(total_steps=4096, noise=0.1), 3, out,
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
        cfg = R.config_from_signature(d["algo"], d["signature"])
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
