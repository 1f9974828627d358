"""Where jobs run (``toolkit.pool``, ``toolkit.cluster``): local workers end with the process that
started them, even after ``kill -9``; ``--scheduler`` means the same in the three commands that take
it and is checked before any work; the in-process, pooled and Dask paths give the same results."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rvf_tabular.toolkit.cluster import SCHEDULER_HELP, call, parse_address, run_jobs

ROOT = Path(__file__).resolve().parents[1]
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
GONE_S = 5.0            # a worker must be gone this soon after its parent was killed
STARTUP_S = 90.0        # generous: a busy 2-core machine starts Python slowly


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process from /proc, None if it does not exist."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    state, ppid = text.rpartition(")")[2].split()[:2]
    return state, int(ppid)


def children(pid: int) -> list[int]:
    """The pids whose parent is ``pid``."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            st = _stat(int(d.name))
            if st is not None and st[1] == pid:
                found.append(int(d.name))
    return found


def alive(pid: int) -> bool:
    """Running (a zombie, dead and waiting for a parent to reap it, is not)."""
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def _kill_parent_and_time_its_workers(cmd, want: int, env=None) -> float:
    """Start ``cmd``, wait until it has ``want`` child processes, kill -9 it, and return how long
    its children lived on (failing after ``GONE_S``)."""
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids = []
    try:
        end = time.monotonic() + STARTUP_S
        while len(kids) < want and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.05)
            kids = children(proc.pid)
        assert len(kids) >= want, f"{cmd}: {len(kids)} worker processes after {STARTUP_S} s"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        t0 = time.monotonic()
        while any(alive(k) for k in kids) and time.monotonic() - t0 < GONE_S:
            time.sleep(0.05)
        left = [k for k in kids if alive(k)]
        assert not left, f"workers {left} of {cmd[2:4]} still run {GONE_S} s after their parent was killed"
        return time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
        for k in kids:
            if alive(k):
                os.kill(k, signal.SIGKILL)


@linux_only
@pytest.mark.parametrize("command", ["experiments.suite", "experiments.ptd_figure"])
def test_the_workers_of_a_killed_command_end_with_it(command, tmp_path):
    """The defaults' jobs take seconds to minutes; a worker that waited for its job to end would outlive
    the bound."""
    _kill_parent_and_time_its_workers([sys.executable, "-m", command, "--workers", "2", "--out", str(tmp_path)], 2)


POOL_SCRIPT = """
import sys, time
from concurrent.futures import ProcessPoolExecutor
import multiprocessing, os
from rvf_tabular.toolkit.pool import exit_with_parent, worker_pool

start, signal_too = sys.argv[1], sys.argv[2] == "1"
if __name__ == "__main__":
    if signal_too:
        pool = worker_pool(2, start)
    else:   # the watchdog thread alone, as where the kernel's parent-death signal is missing
        pool = ProcessPoolExecutor(2, mp_context=multiprocessing.get_context(start), initializer=exit_with_parent,
                                   initargs=(os.getpid(), False))
    futures = [pool.submit(time.sleep, 600) for _ in range(2)]
    time.sleep(600)
"""


@linux_only
@pytest.mark.parametrize("start, signal_too", [("fork", True), ("spawn", True), ("spawn", False)])
def test_forked_and_spawned_workers_end_with_their_parent(start, signal_too, tmp_path):
    script = tmp_path / "pool.py"
    script.write_text(POOL_SCRIPT)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    _kill_parent_and_time_its_workers([sys.executable, str(script), start, "1" if signal_too else "0"], 2, env)


def _scheduler_help(module: str) -> str:
    import importlib

    parser = importlib.import_module(module).build_parser()
    return next(a.help for a in parser._actions if "--scheduler" in a.option_strings)


def test_scheduler_means_the_same_in_the_three_commands():
    helps = {m: _scheduler_help(m) for m in ("experiments.suite", "experiments.ptd_figure", "experiments.mujoco_sweep")}
    assert set(helps.values()) == {SCHEDULER_HELP}, helps
    assert "docs/cluster.md" in SCHEDULER_HELP and (ROOT / "docs" / "cluster.md").is_file()


@pytest.mark.parametrize("module", ["experiments.suite", "experiments.ptd_figure", "experiments.mujoco_sweep"])
@pytest.mark.parametrize("args, fragment", [
    (["--scheduler", "notaurl"], "--scheduler must be 'local' or a Dask scheduler address"),
    (["--scheduler", "tcp://127.0.0.1:1"], "nothing answers there"),
    (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "has its own workers"),
])
def test_a_bad_scheduler_is_one_line_before_any_work(module, args, fragment, tmp_path):
    pytest.importorskip("distributed")
    if module.endswith("sweep"):
        pytest.importorskip("mujoco")
        args = args + ["--envs", "InvertedPendulum-v4"]
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", module, *args, "--out", str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=STARTUP_S)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1 and fragment in err[0] and "Traceback" not in proc.stderr, err
    assert not (out / "results.json").exists()


def test_addresses_are_normalised_and_checked():
    assert parse_address("127.0.0.1:8786") == ("tcp://127.0.0.1:8786", "127.0.0.1", 8786)
    assert parse_address("tls://[::1]:9000") == ("tls://[::1]:9000", "::1", 9000)
    for bad in ("local", "tcp://host", "tcp://host:0", "tcp://host:70000", "ucx://host:1", "http://host:8786", "host:port"):
        with pytest.raises(ValueError, match="--scheduler must be"):
            parse_address(bad)


def test_run_jobs_gives_the_results_in_the_jobs_order_in_process_in_a_pool_and_on_dask():
    """The one submit loop: results in the order of the jobs, ``on_result`` once per job, wherever
    they run (``_divmod`` stands for a library job function)."""
    jobs = [dict(a=a, b=3) for a in (7, 8, 9, 10)]
    want = [divmod(j["a"], j["b"]) for j in jobs]
    seen = []
    assert run_jobs(_divmod, [], workers=2) == []
    assert run_jobs(call, [dict(fn=_divmod, kwargs=j) for j in jobs], workers=1) == want
    assert run_jobs(_divmod, jobs, workers=2, on_result=lambda i, r: seen.append(i)) == want
    assert sorted(seen) == [0, 1, 2, 3]
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                      dashboard_address="127.0.0.1:0") as cluster:
        ticks = []
        assert run_jobs(_divmod, jobs, scheduler=cluster.scheduler_address, waiting=lambda: ticks.append(1)) == want
        assert ticks                                   # called at least once, right after the submission


def _divmod(a: int, b: int) -> tuple:
    """``divmod`` with keyword arguments (the builtin takes none)."""
    return divmod(a, b)
