"""The MuJoCo sweep: local worker processes, resume, and a Dask LocalCluster giving the same layout."""
import json
import subprocess
import sys

import pytest

from experiments import mujoco_sweep as sweep

TINY = dict(envs=["InvertedPendulum-v4"], noises=[0.0], steps=2048, backprop_steps=5, eval_episodes=0)


def _specs(algos, seeds):
    return sweep.build_specs(TINY["envs"], algos, TINY["noises"], seeds, TINY["steps"],
                             TINY["backprop_steps"], TINY["eval_episodes"])


def test_local_sweep_runs_each_config_and_resume_skips_finished_runs(tmp_path):
    specs = _specs(["ppo"], [0, 1])
    records = sweep.run_sweep(specs, tmp_path, workers=2, log=lambda m: None)
    assert [r["status"] for r in records] == ["finished", "finished"]
    for s in specs:
        res = json.loads((tmp_path / "runs" / sweep.run_name(s) / "results.json").read_text())
        assert res["finished"] and res["seed"] == s["seed"]
    logs = []
    again = sweep.run_sweep(specs, tmp_path, workers=2, log=logs.append)
    assert [r["message"] for r in again] == ["already done", "already done"]
    assert "0 to run" in logs[0]
    summary, groups = sweep.summarise(specs, again, tmp_path)
    assert summary["rows"][0]["n"] == 2 and summary["rows"][0]["seeds"] == [0, 1]


def test_dask_local_cluster_writes_the_same_folder_layout_as_a_local_sweep(tmp_path):
    distributed = pytest.importorskip("distributed")
    specs = _specs(["ppo"], [0])
    local = tmp_path / "local"
    sweep.run_sweep(specs, local, workers=1, log=lambda m: None)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address="127.0.0.1:0") as cluster:
        remote = tmp_path / "remote"
        records = sweep.run_sweep(specs, remote, scheduler=cluster.scheduler_address, log=lambda m: None)
    assert records[0]["status"] == "finished"
    name = sweep.run_name(specs[0])
    want = {p.name for p in (local / "runs" / name).iterdir()} - {".lock"}
    got = {p.name for p in (remote / "runs" / name).iterdir()}
    assert got == want and "checkpoint.npz" in got         # the remote checkpoint came back
    a = json.loads((local / "runs" / name / "results.json").read_text())
    b = json.loads((remote / "runs" / name / "results.json").read_text())
    assert a["episodes"] == b["episodes"]  # same seed, same run, wherever it ran


def test_a_dask_run_killed_remotely_resumes_from_the_checkpoint_it_sent_back(tmp_path, capfd):
    distributed = pytest.importorskip("distributed")
    from rvf_tabular.deep.algos import train
    from rvf_tabular.deep.ppo import PPOConfig

    spec = dict(_specs(["ppo"], [0])[0], steps=4096)
    run_dir = tmp_path / "runs" / sweep.run_name(spec)
    # what the client holds after a remote run died after its first iteration: its shipped checkpoint
    train("ppo", spec["env"], PPOConfig(total_steps=4096), 0, run_dir=run_dir, log=None, stop_after=1)
    logs = []
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address="127.0.0.1:0") as cluster:
        records = sweep.run_sweep([spec], tmp_path, scheduler=cluster.scheduler_address, log=logs.append)
    assert records[0]["status"] == "finished", records
    assert "resumed at iteration 1" in capfd.readouterr().err
    full = tmp_path / "full"
    sweep.run_sweep([spec], full, workers=1, log=lambda m: None)
    a = json.loads((run_dir / "results.json").read_text())
    b = json.loads((full / "runs" / sweep.run_name(spec) / "results.json").read_text())
    assert a["episodes"] == b["episodes"]                   # resumed remotely = uninterrupted locally


def test_a_failing_run_is_recorded_and_does_not_stop_the_others(tmp_path):
    specs = _specs(["ppo"], [0]) + [dict(_specs(["ppo"], [1])[0], env="NoSuchEnv-v0")]
    records = sweep.run_sweep(specs, tmp_path, workers=1, log=lambda m: None)
    assert [r["status"] for r in records] == ["finished", "failed"]


@pytest.mark.parametrize("args", [["--seeds", "0"], ["--noises", "-1"], ["--envs", "Nope-v9"],
                                  ["--backprop-steps", "0"], ["--envs", "Hopper-v4,Hopper-v4"],
                                  ["--scheduler", "notaurl"], ["--envs", "Hopper-v4", "Walker2d-v4"],
                                  ["--noises", "0,,0.1"], ["--noises", "0,x"]])
def test_bad_arguments_give_one_line_and_status_2(args):
    proc = subprocess.run([sys.executable, "-m", "experiments.mujoco_sweep", *args], capture_output=True, text=True)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


@pytest.mark.parametrize("args, fragment", [
    (["--noises", "1e300"], "--noises must be finite sigmas in [0, 10] (as in experiments.mujoco), got [1e+300]"),
    (["--noises", "0,10.5"], "--noises must be finite sigmas in [0, 10]"),
    (["--noises", "0", "0.1"], "argument --noises: takes one comma-separated list (use commas, not spaces): "
                               "--noises 0,0.1"),
    (["--algos", "ppo", "rppo", "--seeds", "1"], "(use commas, not spaces): --algos ppo,rppo"),
    (["--envs=Hopper-v4", "Swimmer-v4"], "(use commas, not spaces): --envs Hopper-v4,Swimmer-v4"),
    (["--env", "Hopper-v4", "Swimmer-v4"], "(use commas, not spaces): --envs Hopper-v4,Swimmer-v4"),   # abbreviated
    (["--noises", "0,,0.1"], "argument --noises: expected items separated by single commas, got an empty item"),
    (["--noises", "0,x"], "argument --noises: expected comma-separated items of type float, got 'x' in '0,x'"),
    (["--algos", "rppo", "--backprop-steps", "5000"], "--backprop-steps must be an integer in [1, 1000], got 5000"),
    (["--observe", "positions", "--envs", "InvertedPendulum-v4"], "--observe 'positions' is defined for the tasks"),
    (["--envs", "CartPole-v1"], "--envs: env must have a bounded 1-D Box action space (continuous control), "
                                "got 'CartPole-v1' with Discrete(2)"),
])
def test_runs_that_would_each_fail_are_refused_before_any_run_and_nothing_is_written(args, fragment, tmp_path,
                                                                                  capsys):
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as info:
        sweep.main([*args, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1 and fragment in err[0], err
    assert not out.exists()


def test_sweep_progress_gives_elapsed_and_the_eta_at_the_mean_rate():
    from experiments.mujoco_sweep import sweep_progress
    assert sweep_progress(600.0, 2, 5) == "sweep elapsed 0:10:00, eta 0:15:00"
    assert sweep_progress(3725.0, 5, 5) == "sweep elapsed 1:02:05, eta 0:00:00"
    assert sweep_progress(1.0, 0, 3) == "sweep elapsed 0:00:01, eta ?"


def test_the_list_flags_take_one_comma_separated_word():
    args = sweep.build_parser().parse_args(["--envs", "Hopper-v4,Walker2d-v4", "--algos", "ppo, rppo-separate",
                                            "--noises=0,0.1"])
    assert (args.envs, args.algos, args.noises) == (["Hopper-v4", "Walker2d-v4"], ["ppo", "rppo-separate"], [0.0, 0.1])
    defaults = sweep.build_parser().parse_args([])
    assert (defaults.envs, defaults.algos, defaults.noises) == (["Hopper-v4"], ["ppo", "rppo"], [0.0, 0.1])
    usage = sweep.build_parser().format_usage()
    assert "[--envs ENVS]" in usage and "[--noises SIGMAS]" in usage and "..." not in usage


def test_a_checkpoint_without_the_training_state_is_set_aside_not_resumed(tmp_path):
    """The sweep's test of a checkpoint is the resume's own (``resume.checkpoint_problem``): a file that
    loads but lacks an entry every training state has is not resumable."""
    import numpy as np

    from rvf_tabular.deep.checkpoint import save_checkpoint
    from rvf_tabular.deep.sweep import checkpoint_usable

    path = tmp_path / "checkpoint.npz"
    save_checkpoint(str(path), {"version": 1}, {"params": np.zeros(2)})
    said = []
    assert checkpoint_usable(path, said.append) is False
    assert not path.exists() and len(said) == 1 and "entry 'signature' is missing" in said[0]
