"""Worker pools for independent jobs: local processes, or a Dask cluster.

A job is an importable function with plain arguments that computes the same numbers wherever it
runs, so the results do not depend on the pool or the number of workers.
"""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

__all__ = ["available_cores", "worker_pool"]


def available_cores() -> int:
    """The number of cores this process may run on (the default number of worker processes)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:   # not Linux
        return max(1, os.cpu_count() or 1)


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes for independent jobs: forked from this process where the
    platform allows it (no second start-up and import), else spawned. A job computes the same
    numbers in either, so the results do not depend on the pool."""
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(method))
