"""Atomic checkpoints: arrays plus one JSON document in an .npz, written to a temp file and renamed.

A kill at any moment leaves either the previous checkpoint or the new one, never a torn file.
"""
from __future__ import annotations

import json
import os

import numpy as np

__all__ = ["CheckpointMismatch", "CHECKPOINT_VERSION", "save_checkpoint", "load_checkpoint",
           "describe_mismatch", "split_arrays", "join_arrays"]


class CheckpointMismatch(ValueError):
    """--resume with a checkpoint written by another configuration."""


CHECKPOINT_VERSION = 1


def save_checkpoint(path: str, meta: dict, arrays: dict) -> None:
    """Atomically write arrays + JSON meta to ``path`` (np.savez into a temp file, fsync, os.replace)."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = os.path.join(d, f".{os.path.basename(path)}.{os.getpid()}.tmp")
    payload = dict(arrays)
    payload["meta_json"] = np.array(json.dumps(meta))
    with open(tmp, "wb") as f:
        np.savez(f, **payload)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: str) -> tuple[dict, dict]:
    """(meta, arrays) of a checkpoint written by ``save_checkpoint``."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta_json"}
        meta = json.loads(str(z["meta_json"]))
    return meta, arrays


def describe_mismatch(a, b) -> str:
    """The first differing keys of two run signatures, for the error message."""
    if not isinstance(a, dict):
        return "not a checkpoint of this tool"
    keys = []
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            if isinstance(a.get(k), dict) and isinstance(b.get(k), dict):
                keys += [f"{k}.{kk}: {a[k].get(kk)!r} != {b[k].get(kk)!r}"
                         for kk in sorted(set(a[k]) | set(b[k])) if a[k].get(kk) != b[k].get(kk)]
            else:
                keys.append(f"{k}: {a.get(k)!r} != {b.get(k)!r}")
    return "; ".join(keys[:3])


def split_arrays(state: dict, prefix: str) -> tuple[dict, dict]:
    """Split a critic state into JSON-able values and arrays (stored under prefix+name)."""
    js, arrays = {}, {}
    for k, v in state.items():
        if isinstance(v, np.ndarray):
            arrays[prefix + k] = v
            js[k] = {"__array__": prefix + k}
        else:
            js[k] = v
    return js, arrays


def join_arrays(js: dict, arrays: dict, prefix: str) -> dict:
    return {k: (arrays[v["__array__"]] if isinstance(v, dict) and "__array__" in v else v)
            for k, v in js.items()}
