"""Shared test configuration.

Hypothesis runs derandomized and without deadlines so that the suite depends only on the repository:
the same examples on every machine, and no failure because a 2-core CI box is slower than a laptop.
"""
import matplotlib

matplotlib.use("Agg")

from hypothesis import settings

settings.register_profile("rvf", deadline=None, derandomize=True, database=None, print_blob=True)
settings.load_profile("rvf")

import pytest


@pytest.fixture
def single_threaded_blas():
    """Tiny matrices: OpenBLAS's thread pool only slows them down on a busy machine (deep/blas.py)."""
    from rvf_tabular.deep.blas import blas_threads, set_blas_threads

    before = blas_threads()
    set_blas_threads(1)
    yield
    if before:
        set_blas_threads(before)


@pytest.fixture
def clean_registry():
    """Learners a test registers (its plugins) are removed afterwards, and the plugins' modules forgotten."""
    import sys
    from rvf_tabular.learners import LEARNERS

    before, mods = dict(LEARNERS), set(sys.modules)
    yield
    LEARNERS.clear()
    LEARNERS.update(before)
    for m in set(sys.modules) - mods:
        if m.startswith("rvf_plugin_"):
            del sys.modules[m]
