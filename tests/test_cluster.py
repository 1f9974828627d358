"""The suite, ptd_figure and the MuJoCo sweep on a real Dask cluster: a ``dask scheduler`` and two ``dask worker``
processes on 127.0.0.1, started apart from the commands as a user would, and run from the command
line (``python -m``, where the experiment is ``__main__``). Their results.json numbers (every one but
the timings) are those of a local run, also when a worker is killed in the middle of a job.

The cluster is started once for the file, waited for with deadlines, and its process groups are
killed at the end, whatever happened.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
STARTUP_S = 90          # generous deadlines: a busy 2-core machine starts Python slowly
RUN_S = 300
#: keys whose values are timings or say where the jobs ran, not results
TIMINGS = {"wall_time_s", "steps_per_s", "wall_time", "sps", "rollout_s", "update_s", "seconds", "timestamp",
           "machine", "workers", "scheduler"}
SUITE = ["--methods", "ptd,rtd", "--tasks", "ychain:5,elevator:5", "--seeds", "3", "--search-seeds", "2",
         "--episodes", "5"]
PTD_FIGURE = ["--tasks", "ychain", "--lengths", "3,5", "--methods", "ptd,ortd", "--seeds", "2", "--search-seeds", "2",
              "--episodes", "5"]
SWEEP = ["--envs", "InvertedPendulum-v4", "--algos", "ppo,rppo", "--noises", "0", "--seeds", "1",
         "--steps", "4096", "--eval-episodes", "1"]
#: two GRU jobs of a few seconds each: long enough to kill a worker in the middle of one
LONG_SUITE = ["--methods", "gru", "--tasks", "elevator:10,elevator:9", "--seeds", "5", "--search-seeds", "3"]


def _env() -> dict:
    """This checkout first on the path of every process (scheduler, workers, commands): the scheduler
    unpickles the jobs' functions too."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    return env


def _start(args, log: Path) -> subprocess.Popen:
    """A process in its own process group (so teardown can end it and its children), output to ``log``."""
    with open(log, "wb") as fh:
        return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=_env(), stdout=fh,
                                stderr=subprocess.STDOUT, start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait(timeout=30)


def _until(what: str, check, deadline_s: float, every: float = 0.1):
    """Poll ``check()`` until it returns something true; fail naming ``what`` after ``deadline_s``."""
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        value = check()
        if value:
            return value
        time.sleep(every)
    pytest.fail(f"{what} within {deadline_s} s")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``(address, client)`` of a scheduler and two single-threaded workers (each with its nanny)."""
    from rvf_tabular.toolkit.cluster import scheduler_problem

    tmp = tmp_path_factory.mktemp("cluster")
    file = tmp / "scheduler.json"
    procs = [_start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(file)], tmp / "scheduler.log")]
    client = None
    try:
        def address():
            try:
                return json.loads(file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                return None
        addr = _until("the scheduler wrote its address", address, STARTUP_S)
        _until("the scheduler answered", lambda: scheduler_problem(addr) is None, STARTUP_S, every=0.5)
        procs += [_start(["distributed.cli.dask_worker", addr, "--nthreads", "1", "--no-dashboard", "--name", f"w{i}"],
                         tmp / f"worker{i}.log") for i in range(2)]
        client = distributed.Client(addr, timeout=f"{STARTUP_S}s", set_as_default=False)
        client.wait_for_workers(2, timeout=STARTUP_S)
        yield addr, client
    finally:
        if client is not None:
            client.close()
        for p in reversed(procs):
            _stop(p)


def _two_workers(client) -> None:
    client.wait_for_workers(2, timeout=STARTUP_S)


def numbers(obj, path: str = "") -> list:
    """Every number (and None, bool) in a JSON value with its path, timings left out; a string counts
    as its place only (paths and time stamps differ between runs)."""
    if isinstance(obj, dict):
        return [x for k in sorted(obj) if k not in TIMINGS for x in numbers(obj[k], f"{path}.{k}")]
    if isinstance(obj, list):
        return [x for i, v in enumerate(obj) for x in numbers(v, f"{path}[{i}]")]
    return [(path, obj if obj is None or isinstance(obj, (bool, int, float)) else "string")]


def same_numbers(a: Path, b: Path) -> None:
    """Every results.json under ``a`` has its counterpart under ``b``, with the same numbers."""
    files = sorted(p.relative_to(a) for p in a.rglob("results.json"))
    assert files and files == sorted(p.relative_to(b) for p in b.rglob("results.json"))
    for f in files:
        x, y = numbers(json.loads((a / f).read_text())), numbers(json.loads((b / f).read_text()))
        assert len(x) == len(y) and x == y, f"{f}: {next((p, q) for p, q in zip(x, y) if p != q)}"


def _command(module: str, args, out: Path, timeout: float = RUN_S) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", module, *args, "--out", str(out)], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.mark.parametrize("module, args", [("experiments.suite", SUITE), ("experiments.ptd_figure", PTD_FIGURE)])
def test_the_tabular_jobs_on_a_cluster_give_the_numbers_of_a_local_run(module, args, cluster, tmp_path):
    addr, client = cluster
    _two_workers(client)
    _command(module, args + ["--scheduler", addr], tmp_path / "cluster")
    _command(module, args + ["--workers", "1"], tmp_path / "local")
    same_numbers(tmp_path / "local", tmp_path / "cluster")
    done = json.loads((tmp_path / "cluster" / "results.json").read_text())
    assert done["config"]["scheduler"] == addr and len(done["rows"]) == 4


def test_the_mujoco_sweep_on_a_cluster_gives_the_numbers_of_a_local_run(cluster, tmp_path):
    pytest.importorskip("mujoco")
    addr, client = cluster
    _two_workers(client)
    _command("experiments.mujoco_sweep", SWEEP + ["--scheduler", addr], tmp_path / "cluster")
    _command("experiments.mujoco_sweep", SWEEP + ["--workers", "1"], tmp_path / "local")
    same_numbers(tmp_path / "local", tmp_path / "cluster")          # the sweep's and each run's
    names = {p.name for p in (tmp_path / "cluster" / "runs").iterdir()}
    assert names == {"InvertedPendulum-v4_ppo_noise0_seed0", "InvertedPendulum-v4_rppo_noise0_seed0"}
    run = json.loads((tmp_path / "cluster" / "runs" / sorted(names)[0] / "results.json").read_text())
    assert run["finished"] and str(tmp_path / "cluster" / "runs") in run["command"]   # names its sweep folder


def _rescheduled(story) -> bool:
    """True if the scheduler's story of a key has it leave "processing" because its worker was removed
    (a transition whose stimulus is the worker's clean-up)."""
    return any("processing" in t and any(isinstance(x, str) and ("worker-cleanup" in x or "remove-worker" in x)
                                         for x in t) for t in story)


def test_a_worker_killed_in_the_middle_of_a_job_changes_no_number(cluster, tmp_path):
    """Kill -9 the worker process that is executing a job: Dask computes the job again (on the other
    worker, or on the one its nanny restarts) and the results are those of a local run."""
    addr, client = cluster
    _two_workers(client)
    with open(tmp_path / "suite.log", "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "experiments.suite", *LONG_SUITE, "--scheduler", addr,
                                 "--out", str(tmp_path / "cluster")], cwd=ROOT, env=_env(), stdout=log,
                                stderr=subprocess.STDOUT)
    try:
        def executing():
            return next(((w, k) for w, keys in client.call_stack().items() for k in keys
                         if str(k).startswith("suite_job")), None)
        worker, key = _until("a worker executed a job", executing, STARTUP_S, every=0.05)
        pid = client.run(os.getpid, workers=[worker])[worker]
        os.kill(pid, signal.SIGKILL)
        assert proc.wait(timeout=RUN_S) == 0, (tmp_path / "suite.log").read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert _rescheduled(client.story(key)), f"the job was not computed again: {client.story(key)}"
    _command("experiments.suite", LONG_SUITE + ["--workers", "1"], tmp_path / "local")
    same_numbers(tmp_path / "local", tmp_path / "cluster")
