"""Local worker processes for independent jobs, which end when the process that started them dies.

A job is an importable function with plain arguments that computes the same numbers wherever it
runs, so the results do not depend on the pool or the number of workers. ``toolkit.cluster`` runs
jobs in this process, in such a pool, or on a Dask cluster.

A worker of ``worker_pool`` ends at once when its parent dies, even by ``kill -9``: on Linux the
kernel sends it SIGKILL (``prctl(PR_SET_PDEATHSIG)``, set in the worker's initializer), and on every
platform a thread of the worker polls its parent's pid and ends the worker when it changes. Without
them, a worker would finish its current job (minutes) before noticing that nobody waits for it.
"""
from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
from concurrent.futures import ProcessPoolExecutor

__all__ = ["available_cores", "worker_pool", "START_METHODS", "PARENT_POLL_S"]

START_METHODS = ("fork", "spawn")
PARENT_POLL_S = 0.25        # how often a worker's watchdog thread looks at its parent's pid
PR_SET_PDEATHSIG = 1        # linux/prctl.h


def available_cores() -> int:
    """The number of cores this process may run on (the default number of worker processes)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:   # not Linux
        return max(1, os.cpu_count() or 1)


def _parent_death_signal() -> bool:
    """Ask the Linux kernel to SIGKILL this process when the thread that created it ends (which is
    the parent's main thread: ``worker_pool`` sets it only then). False where there is no prctl."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int, period: float) -> None:
    """Poll the parent's pid; end this process at once (no clean-up) when the parent is gone."""
    while os.getppid() == parent:
        threading.Event().wait(period)
    os._exit(3)


def exit_with_parent(parent: int, death_signal: bool = True, period: float = PARENT_POLL_S) -> None:
    """Worker initializer: end this worker when process ``parent`` dies. ``death_signal``: also the
    kernel's parent-death signal (Linux; only when the pool's processes are started by the parent's
    main thread, since the kernel ties it to the creating thread). Works for forked and spawned
    workers alike (both are children of ``parent``)."""
    if death_signal:
        _parent_death_signal()
    if os.getppid() != parent:          # the parent died before the signal was armed
        os._exit(3)
    threading.Thread(target=_watch_parent, args=(parent, period), name="rvf-watch-parent", daemon=True).start()


def worker_pool(workers: int, start: str | None = None) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes for independent jobs, each ending with this process
    (``exit_with_parent``). ``start``: "fork" (default where the platform allows it: no second
    start-up and import) or "spawn" (a fresh interpreter, as the MuJoCo sweep wants). A job computes
    the same numbers in either, so the results do not depend on the pool. Submit from the thread
    that made the pool (the processes start on the first submission)."""
    if start is None:
        start = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    if start not in START_METHODS:
        raise ValueError(f"start must be one of {START_METHODS}, got {start!r}")
    main = threading.current_thread() is threading.main_thread()
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(start),
                               initializer=exit_with_parent, initargs=(os.getpid(), main))
