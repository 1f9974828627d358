"""Atomic checkpoints: arrays plus one JSON document in an .npz, written to a temp file and renamed.

A kill at any moment leaves either the previous checkpoint or the new one, never a torn file, and
the temporary file of an interrupted write is removed on the next save. A file that cannot be read
back as a checkpoint (truncated, empty, random bytes, a folder, bad or missing parts) raises
``CheckpointError`` with one line naming the file.
"""
from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from ..toolkit.output import _atomic_target, remove_stale_temporaries

__all__ = ["CheckpointMismatch", "CheckpointError", "CHECKPOINT_VERSION", "save_checkpoint",
           "load_checkpoint", "describe_mismatch", "split_arrays", "join_arrays"]


class CheckpointMismatch(ValueError):
    """--resume with a checkpoint written by another configuration."""


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read (damaged, not a checkpoint, parts missing)."""


CHECKPOINT_VERSION = 1


def save_checkpoint(path: str, meta: dict, arrays: dict) -> None:
    """Atomically write arrays + JSON meta to ``path`` (np.savez into a temp file, fsync, os.replace)."""
    target = Path(path)
    remove_stale_temporaries(target.parent if str(target.parent) else ".", target.name)
    tmp = _atomic_target(target)
    payload = dict(arrays)
    payload["meta_json"] = np.array(json.dumps(meta))
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def load_checkpoint(path: str, required=("params",)) -> tuple[dict, dict]:
    """(meta, arrays) of a checkpoint written by ``save_checkpoint``; CheckpointError if unreadable.

    ``required`` names arrays that must be present.
    """
    def damaged(why: str):
        return CheckpointError(f"checkpoint {path} cannot be read ({why})")

    if os.path.isdir(path):
        raise damaged("it is a folder, not a file")
    try:
        with open(path, "rb") as f:
            blob = f.read()
        if not blob.startswith(b"PK"):
            raise damaged("empty" if not blob else "not an .npz archive: truncated or another file")
        with np.load(io.BytesIO(blob), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != "meta_json"}
            if "meta_json" not in z.files:
                raise damaged("no meta_json entry")
            meta = json.loads(str(z["meta_json"]))
    except CheckpointError:
        raise
    except OSError as e:
        raise damaged(e.strerror or type(e).__name__) from None
    except (zipfile.BadZipFile, EOFError, ValueError, KeyError, json.JSONDecodeError, UnicodeDecodeError) as e:
        msg = str(e).splitlines()[0][:80] if str(e) else type(e).__name__
        raise damaged(f"{type(e).__name__}: {msg}") from None
    if not isinstance(meta, dict):
        raise damaged("meta_json is not a JSON object")
    missing = [k for k in required if k not in arrays]
    if missing:
        raise damaged(f"array {missing[0]!r} is missing")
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
    """Inverse of ``split_arrays``."""
    return {k: (arrays[v["__array__"]] if isinstance(v, dict) and "__array__" in v else v)
            for k, v in js.items()}
