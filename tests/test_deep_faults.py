"""Faults: damaged checkpoints give one line and --restart recovers, locked run folders, temp files,
sweep workers that exit with their parent, a sweep that sets a damaged checkpoint aside."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("mujoco")

from rvf_tabular.deep import algos, ppo as P
from rvf_tabular.deep.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from rvf_tabular.deep.resume import RunLock, RunLocked

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = "InvertedPendulum-v4"


def run_cli(*args, module="experiments.mujoco"):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def _damage(path, how):
    if how == "truncated":
        data = open(path, "rb").read()
        open(path, "wb").write(data[: len(data) // 2])
    elif how == "empty":
        open(path, "wb").close()
    elif how == "random":
        open(path, "wb").write(np.random.default_rng(0).bytes(4096))
    elif how == "folder":
        os.remove(path)
        os.mkdir(path)
    elif how == "bad_meta":
        meta, arrays = load_checkpoint(path)
        arrays["meta_json"] = np.array("{not json")
        with open(path, "wb") as f:
            np.savez(f, **arrays)
    elif how == "no_params":
        meta, arrays = load_checkpoint(path)
        del arrays["params"]
        save_checkpoint(path, meta, arrays)


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("good") / "run"
    proc = run_cli("--env", ENV, "--steps", "2048", "--out", str(out), "--eval-episodes", "0")
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.parametrize("how", ["truncated", "empty", "random", "folder", "bad_meta", "no_params"])
def test_a_damaged_checkpoint_raises_a_checkpoint_error_naming_the_file(good_run, tmp_path, how):
    ck = tmp_path / "checkpoint.npz"
    ck.write_bytes((good_run / "checkpoint.npz").read_bytes())
    _damage(str(ck), how)
    with pytest.raises(CheckpointError, match=r"checkpoint .*checkpoint\.npz cannot be read \(") as e:
        load_checkpoint(str(ck))
    assert "\n" not in str(e.value)
    with pytest.raises(CheckpointError):
        algos.restore_agent(str(ck))


@pytest.mark.parametrize("how", ["truncated", "bad_meta"])
def test_the_cli_reports_a_damaged_checkpoint_in_one_line_and_restart_recovers(good_run, tmp_path, how):
    out = tmp_path / "run"
    out.mkdir()
    ck = out / "checkpoint.npz"
    ck.write_bytes((good_run / "checkpoint.npz").read_bytes())
    _damage(str(ck), how)
    proc = run_cli("--env", ENV, "--steps", "2048", "--out", str(out), "--eval-episodes", "0", "--resume")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(ck) in lines[0] and "--restart" in lines[0], proc.stderr
    proc = run_cli("--env", ENV, "--steps", "2048", "--out", str(out), "--eval-episodes", "0", "--restart")
    assert proc.returncode == 0, proc.stderr
    assert (out / "checkpoint.npz.damaged").exists() and json.loads((out / "results.json").read_text())["finished"]


def test_restart_sets_aside_only_a_damaged_checkpoint_and_keeps_one_copy(good_run, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    ck = out / "checkpoint.npz"
    for _ in range(2):                               # damaged twice: still one copy, the latest
        ck.write_bytes(b"truncated")
        proc = run_cli("--env", ENV, "--steps", "2048", "--out", str(out), "--eval-episodes", "0", "--restart")
        assert proc.returncode == 0 and "the damaged checkpoint is kept as" in proc.stderr, proc.stderr
    assert sorted(p.name for p in out.glob("checkpoint.npz*")) == ["checkpoint.npz", "checkpoint.npz.damaged"]
    assert (out / "checkpoint.npz.damaged").read_bytes() == b"truncated"
    # an intact checkpoint (here one iteration of another run) is replaced by the new run, not copied
    (out / "checkpoint.npz.damaged").unlink()
    ck.write_bytes((good_run / "checkpoint.npz").read_bytes())
    proc = run_cli("--env", ENV, "--steps", "4096", "--out", str(out), "--eval-episodes", "0", "--restart")
    assert proc.returncode == 0 and "starts over and replaces the existing checkpoint" in proc.stderr, proc.stderr
    assert [p.name for p in out.glob("checkpoint.npz*")] == ["checkpoint.npz"]
    assert load_checkpoint(str(ck))[0]["iteration"] == 2


def test_a_fresh_start_removes_the_old_checkpoint_before_training(tmp_path):
    from rvf_tabular.deep.resume import TrainingRun

    (tmp_path / "checkpoint.npz").write_bytes(b"an old run's checkpoint")
    with TrainingRun(tmp_path, signature={}, opt=None, params=np.zeros(1), rngs={}, runner=None) as run:
        st = run.start(resume=False)
    assert not st["resumed"] and not (tmp_path / "checkpoint.npz").exists()


TINY = dict(total_steps=256, num_steps=256, num_minibatches=4)


class _Stop(Exception):
    pass


@pytest.mark.parametrize("ending", ["finished", "failed", "stopped"])
def test_a_run_removes_its_lock_file_when_it_ends(ending, tmp_path):
    def log(msg):
        if ending == "failed":
            raise _Stop(msg)
        if ending == "stopped":
            raise KeyboardInterrupt

    if ending == "finished":
        algos.train("ppo", ENV, P.PPOConfig(**TINY), 0, run_dir=tmp_path, log=None)
    else:
        with pytest.raises(_Stop if ending == "failed" else KeyboardInterrupt):
            algos.train("ppo", ENV, P.PPOConfig(**TINY), 0, run_dir=tmp_path, log=log)
    assert not (tmp_path / ".lock").exists()
    with RunLock(tmp_path):                          # and the folder can be taken again
        assert (tmp_path / ".lock").read_text() == str(os.getpid())


def test_the_cli_leaves_no_lock_file_in_a_finished_run_folder(good_run):
    assert (good_run / "results.json").exists() and not (good_run / ".lock").exists()


def test_a_lock_removes_only_the_lock_file_it_holds(tmp_path):
    first = RunLock(tmp_path).__enter__()
    (tmp_path / ".lock").unlink()                    # e.g. removed by hand while the run trained
    second = RunLock(tmp_path).__enter__()           # a new file: another run may take the folder
    first.__exit__(None, None, None)
    assert (tmp_path / ".lock").exists()             # the first lock left the second one's file alone
    with pytest.raises(RunLocked):
        RunLock(tmp_path).__enter__()
    second.__exit__(None, None, None)
    assert not (tmp_path / ".lock").exists()


def test_a_lock_taken_on_a_file_its_holder_just_removed_moves_to_the_new_file(tmp_path, monkeypatch):
    import fcntl

    real, calls = fcntl.flock, []

    def flock(fd, op):
        if op & fcntl.LOCK_EX and not calls:         # the previous holder removes .lock just before
            os.unlink(tmp_path / ".lock")
        calls.append(op)
        return real(fd, op)

    monkeypatch.setattr(fcntl, "flock", flock)
    with RunLock(tmp_path) as lock:
        assert os.path.samestat(os.fstat(lock._fd), os.stat(tmp_path / ".lock"))
        assert sum(1 for op in calls if op & fcntl.LOCK_EX) == 2
    assert not (tmp_path / ".lock").exists()


def test_a_run_folder_is_locked_while_a_process_trains_it(tmp_path):
    with RunLock(tmp_path):
        with pytest.raises(RunLocked, match=str(os.getpid())):
            algos.train("ppo", ENV, P.PPOConfig(total_steps=256, num_steps=256, num_minibatches=4), 0,
                        run_dir=tmp_path, log=None)
        proc = run_cli("--env", ENV, "--steps", "2048", "--out", str(tmp_path), "--eval-episodes", "0")
        assert proc.returncode == 2 and "being trained by another process" in proc.stderr, proc.stderr
    algos.train("ppo", ENV, P.PPOConfig(total_steps=256, num_steps=256, num_minibatches=4), 0, run_dir=tmp_path,
                log=None)


@pytest.mark.parametrize("algo", ["a2c", "gru_ppo_window"])
def test_the_baselines_lock_their_run_folder_and_resume_only_when_asked(algo, tmp_path):
    from rvf_tabular.deep.algos import make_config, train

    small = {"hidden": (8, 8)} if algo == "a2c" else {"hidden": (8, 8), "num_steps": 128,
                                                      "num_minibatches": 4, "update_epochs": 1}
    cfg = make_config(algo, total_steps=2 * (80 if algo == "a2c" else 128), **small)
    with RunLock(tmp_path):
        with pytest.raises(RunLocked, match=str(os.getpid())):
            train(algo, ENV, cfg, 0, run_dir=tmp_path, log=None)
    first = train(algo, ENV, cfg, 0, run_dir=tmp_path, log=None)
    assert (tmp_path / "checkpoint.npz").exists() and (tmp_path / "curve.csv").exists()
    again = train(algo, ENV, cfg, 0, run_dir=tmp_path, log=None)            # no resume: trains anew
    assert len(again["curve"]) == len(first["curve"])
    np.testing.assert_array_equal(again["agent"].params.data, first["agent"].params.data)
    done = train(algo, ENV, cfg, 0, run_dir=tmp_path, resume=True, log=None)   # finished: nothing to do
    assert done["curve"] == again["curve"] and done["finished"]                   # wall times too


def test_a_training_run_without_a_folder_reads_and_writes_nothing(tmp_path, monkeypatch):
    from rvf_tabular.deep.resume import TrainingRun

    monkeypatch.chdir(tmp_path)
    with TrainingRun(None, signature={}, opt=None, params=np.zeros(1), rngs={}, runner=None,
                     counters=("update", "global_step", "wall_time")) as run:
        st = run.start(resume=True)
        run.save({"update": 1, "global_step": 1, "wall_time": 0.0}, [], [])
    assert not st["resumed"] and (st["update"], st["global_step"], st["wall_time"]) == (0, 0, 0.0)
    assert st["curve"] == [] and st["episodes"] == [] and st["state"] == {}
    assert list(tmp_path.iterdir()) == []


def test_a_stale_temporary_checkpoint_is_removed_at_the_next_save(tmp_path):
    stale = tmp_path / ".checkpoint.npz.12345.tmp"
    stale.write_bytes(b"left by a killed writer")
    algos.train("ppo", ENV, P.PPOConfig(total_steps=256, num_steps=256, num_minibatches=4), 0, run_dir=tmp_path,
                log=None)
    assert not stale.exists() and (tmp_path / "checkpoint.npz").exists()
    assert oct((tmp_path / "checkpoint.npz").stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_a_sweep_sets_a_damaged_checkpoint_aside_and_runs_it_again(tmp_path, capfd):
    from experiments import mujoco_sweep as sweep

    spec = sweep.build_specs([ENV], ["ppo"], [0.0], [0], 2048, 5, 0)[0]
    run_dir = tmp_path / "runs" / sweep.run_name(spec)
    run_dir.mkdir(parents=True)
    (run_dir / "checkpoint.npz").write_bytes(b"truncated")
    rec = sweep.run_sweep([spec], tmp_path, workers=1, log=lambda m: None)
    assert rec[0]["status"] == "finished", rec
    err = capfd.readouterr().err                     # the worker's own log line
    assert "cannot be read" in err and "starting that run over" in err, err
    assert (run_dir / "checkpoint.npz.damaged").exists()


def _children(pid):
    import psutil

    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def test_sweep_workers_exit_when_the_sweep_process_is_killed(tmp_path):
    """With --workers 2 (--workers 1 runs in the sweep process itself), the spawned worker ends with it."""
    psutil = pytest.importorskip("psutil")
    proc = subprocess.Popen([sys.executable, "-m", "experiments.mujoco_sweep", "--envs", ENV, "--algos", "ppo",
                             "--noises", "0", "--seeds", "1", "--steps", "400000", "--eval-episodes", "0",
                             "--workers", "2", "--out", str(tmp_path)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        workers = []
        while time.time() < deadline and not (tmp_path / "runs").exists() or not workers:
            workers = [c for c in _children(proc.pid) if "spawn_main" in " ".join(c.cmdline())]
            if time.time() > deadline:
                break
            time.sleep(0.5)
        assert workers, "no worker process started"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        gone, alive = psutil.wait_procs(workers, timeout=30)
        assert not alive, f"workers still running after their parent was killed: {alive}"
    finally:
        if proc.poll() is None:
            proc.kill()
        for c in _children(proc.pid):
            c.kill()
