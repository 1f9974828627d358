"""Shared test configuration.

Hypothesis runs derandomized and without deadlines so that the suite depends only on the repository:
the same examples on every machine, and no failure because a 2-core CI box is slower than a laptop.

The tests write nothing into the checkout: a session fixture compares its new files (untracked or
ignored, ``git status``; without git, the top folder's entries) before and after the session and
fails on any, tool caches aside. Tests that run code which may write into the working folder (MuJoCo
writes MUJOCO_LOG.TXT there on a model compiler's warning) run in a temporary one; Hypothesis keeps
its files in a temporary folder too.
"""
import os
import subprocess
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from hypothesis import settings

settings.register_profile("rvf", deadline=None, derandomize=True, database=None, print_blob=True)
settings.load_profile("rvf")
try:                                  # its cache of constants would go to .hypothesis/ in the checkout
    from hypothesis.configuration import set_hypothesis_home_dir

    set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "rvf-tests-hypothesis")
except ImportError:
    pass

import pytest

ROOT = Path(__file__).resolve().parents[1]
CACHES = ("__pycache__", ".pytest_cache", ".hypothesis")      # the tools' own, ignored by the checkout


def new_files(root) -> set | None:
    """The files under ``root`` that are not tracked (untracked or ignored, ``git status``), tool caches
    left out; None where git cannot tell (no git, or not a checkout)."""
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all", "--ignored", "-z"],
                             cwd=root, capture_output=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    entries = [e for e in out.stdout.decode(errors="replace").split("\0") if e]
    paths = {e[3:] for e in entries if e[:2] in ("??", "!!")}
    return {p for p in paths if not any(part in CACHES for part in Path(p).parts)}


def top_entries(root) -> set:
    """The entries of ``root`` itself, tool caches left out (where git cannot list new files)."""
    return {e for e in os.listdir(root) if e not in CACHES}


@pytest.fixture(scope="session", autouse=True)
def the_checkout_stays_clean():
    """Fail the session if its tests left new files in the checkout (``new_files``) or new entries in
    its root (``top_entries``: git does not list an empty folder such as a default ``runs/``)."""
    before, listed = new_files(ROOT), top_entries(ROOT)
    yield
    left = set(top_entries(ROOT) - listed)
    if before is not None:
        left |= (new_files(ROOT) or set()) - before
    if left:
        left = sorted(left)
        pytest.fail(f"the tests left {len(left)} new file(s) in the checkout (run them in tmp_path): "
                    + ", ".join(left[:10]), pytrace=False)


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
