"""Helpers of the end-to-end benchmarks: time a command as a fresh process, report the machine's load.

The measured thing is a whole command, interpreter start-up, imports and output files included, so
each side of a comparison runs as its own process (``time_process``), the sides alternate round by
round (a load change then hits both alike), and the load average is printed with the numbers.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["ROOT", "time_process", "load_average", "python_command"]

ROOT = Path(__file__).resolve().parents[1]   # the project's root: ``python -m experiments.X`` runs from here


def python_command(*args: str) -> list[str]:
    """``[sys.executable, *args]``: a command of this interpreter."""
    return [sys.executable, *args]


def time_process(cmd: list[str], cwd=None, label: str | None = None) -> float:
    """Wall seconds of ``cmd`` run to its end as a fresh process; its output is discarded.

    A failing command raises ``RuntimeError`` naming it (``label``, else the command) with the last
    line of its stderr."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd or ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no stderr)"])[-1]
        what = label or " ".join(map(str, cmd))
        raise RuntimeError(f"{what} failed with status {proc.returncode}: {last}")
    return wall


def load_average() -> str:
    """The 1-minute load average as text ("n/a" where the system does not report it)."""
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except (AttributeError, OSError):
        return "n/a"
