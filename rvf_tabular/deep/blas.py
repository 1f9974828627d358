"""Limit the BLAS thread pool at run time (no threadpoolctl): the deep code multiplies small matrices.

OpenBLAS starts a thread per core and splits any product above a small size across them. Our
products are tiny ([320, 64] x [64, 64] in R-PPO's window update), so the hand-off costs far more than
it saves, and on a machine whose cores are busy with other runs it is catastrophic (measured here: one
such product 1.3 ms with the default pool against 0.03 ms single-threaded). ``set_blas_threads(1)``
calls OpenBLAS's own ``*_set_num_threads`` in the library numpy has loaded.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
from typing import Optional

import numpy as np  # noqa: F401  (loads the BLAS library we look for)

__all__ = ["set_blas_threads", "blas_threads", "one_blas_thread", "single_blas_thread"]

_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads_64_",
            "openblas_set_num_threads64_", "openblas_set_num_threads")
_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads_64_",
            "openblas_get_num_threads64_", "openblas_get_num_threads")


def _openblas_libs() -> list:
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line}
    except OSError:                                  # not Linux: leave the pool alone
        return []
    libs = []
    for p in sorted(paths):
        try:
            libs.append(ctypes.CDLL(p))
        except OSError:
            pass
    return libs


def _first(lib, names):
    for n in names:
        fn = getattr(lib, n, None)
        if fn is not None:
            return fn
    return None


def set_blas_threads(n: int) -> bool:
    """Set the OpenBLAS thread count of this process to ``n`` (>= 1); True if a library took it."""
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    done = False
    for lib in _openblas_libs():
        fn = _first(lib, _SETTERS)
        if fn is not None:
            fn(ctypes.c_int(n))
            done = True
    return done


def blas_threads() -> Optional[int]:
    """The OpenBLAS thread count, or None if no OpenBLAS is loaded."""
    for lib in _openblas_libs():
        fn = _first(lib, _GETTERS)
        if fn is not None:
            fn.restype = ctypes.c_int
            return int(fn())
    return None


@contextlib.contextmanager
def one_blas_thread():
    """Run a block with one OpenBLAS thread and restore the previous count afterwards.

    Besides speed (module docstring), one thread makes a training run's floats independent of the
    caller's thread pool: OpenBLAS splits a product differently over 1 and 2 threads, and on some
    kernels that changes the last bits of a sum."""
    before = blas_threads()
    set_blas_threads(1)
    try:
        yield
    finally:
        if before and before != 1:
            set_blas_threads(before)


def single_blas_thread(fn):
    """Decorator: ``fn`` runs inside ``one_blas_thread()`` (every trainer is wrapped in it)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with one_blas_thread():
            return fn(*args, **kwargs)
    return wrapper
