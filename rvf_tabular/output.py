"""Atomic output for experiments: ``results.json`` and PNG figures in an output folder.

Every file is written to a temporary name in the same folder and then renamed over the target, so
a run killed while saving leaves either the old file or the new one, never half of one.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["write_json_atomic", "save_figure_atomic", "to_jsonable"]


def to_jsonable(obj):
    """Convert NumPy scalars and arrays (recursively) to plain Python for ``json``."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None  # JSON has no NaN/inf; such entries are reported separately by the caller
    return obj


def _atomic_target(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    return Path(tmp)


def write_json_atomic(path, data) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically; returns the path."""
    path = Path(path)
    tmp = _atomic_target(path)
    try:
        tmp.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def save_figure_atomic(fig, path, **kwargs) -> Path:
    """``fig.savefig`` to ``path`` atomically (PNG); returns the path."""
    path = Path(path)
    tmp = _atomic_target(path)
    try:
        fig.savefig(tmp, format="png", **kwargs)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
