"""Resume: the whole training state in one checkpoint, the progress files beside it, and a lock.

``save_training_state`` / ``restore_training_state`` write and read everything that ``ppo.train``
needs to continue bit for bit: parameters, Adam moments and step, the random streams, the runner
(normalisers, the MuJoCo simulator state mid-episode), the critic's carried state, the curve and
the finished episodes. ``write_progress`` keeps ``curve.csv`` and ``episodes.csv`` current so a
running or killed run can be inspected. ``RunLock`` makes a run folder one process's at a time.
``TrainingRun`` puts the three together for a training loop: every trainer (PPO and its critics,
the recurrent-policy PPO, A2C) starts, checkpoints and resumes through it.
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Optional

import numpy as np

from ..output import write_bytes_atomic
from .checkpoint import (CHECKPOINT_VERSION, CheckpointError, CheckpointMismatch, describe_mismatch,
                         join_arrays, load_checkpoint, save_checkpoint, split_arrays)

__all__ = ["TrainingRun", "save_training_state", "restore_training_state", "write_progress", "set_aside",
           "RunLock", "RunLocked", "CheckpointError", "CheckpointMismatch"]


def _opt_state(opt) -> tuple[dict, dict]:
    """An optimiser's ``state_dict`` split into JSON meta and arrays, keyed PREFIX_NAME (adam_m, ...)."""
    prefix = getattr(opt, "state_prefix", "opt")
    sd = opt.state_dict()
    arrays = {f"{prefix}_{k}": v for k, v in sd.items() if isinstance(v, np.ndarray)}
    meta = {f"{prefix}_{k}": v for k, v in sd.items() if not isinstance(v, np.ndarray)}
    return meta, arrays


def save_training_state(path, *, signature, counters: dict, opt, params, rngs: dict, runner, curve, episodes,
                        state: dict | None = None) -> None:
    """Atomically checkpoint a training run (see the module docstring).

    ``counters``: the loop's position (e.g. iteration, global_step, wall_time); ``params`` the flat
    parameter vector; ``rngs`` the Generators to continue; ``runner`` has ``state() -> (meta,
    arrays)`` / ``load(meta, arrays)``; ``state``: carried values of the algorithm (floats, lists or
    arrays, e.g. the critic's last V^beta or a GRU's hidden state).
    """
    rmeta, rarrays = runner.state()
    cstate, carrays = split_arrays(state or {}, "state_")
    ometa, oarrays = _opt_state(opt)
    meta = {"version": CHECKPOINT_VERSION, "signature": signature, **counters, **ometa,
            "rng": {k: g.bit_generator.state for k, g in rngs.items()}, "runner": rmeta,
            "critic_state": cstate, "curve": curve, "episodes": episodes}
    save_checkpoint(str(path), meta, {"params": params, **oarrays, **rarrays, **carrays})


def restore_training_state(path, *, signature, counters=("iteration", "global_step", "wall_time"), opt, params,
                           rngs: dict, runner) -> dict:
    """Load a checkpoint of ``save_training_state`` into the objects; returns what the loop needs.

    Raises CheckpointMismatch if it was written by another configuration, CheckpointError if it
    cannot be read. Returns {the counters..., "curve", "episodes", "state" (the carried values),
    "env_exact" (the runner continued the same episodes)}.
    """
    prefix = getattr(opt, "state_prefix", "opt")
    meta, arrays = load_checkpoint(str(path), required=("params",))
    need = ("version", "signature", "rng", "runner", "critic_state", "curve", "episodes", *counters)
    missing = [k for k in need if k not in meta]
    if missing:
        raise CheckpointError(f"checkpoint {path} cannot be read (entry {missing[0]!r} is missing)")
    if meta["version"] != CHECKPOINT_VERSION or meta["signature"] != signature:
        raise CheckpointMismatch(
            f"checkpoint {path} was written by another configuration "
            f"({describe_mismatch(meta.get('signature'), signature)}); use another --out or drop --resume")
    if arrays["params"].shape != params.shape:
        raise CheckpointError(f"checkpoint {path} cannot be read (params of shape "
                              f"{arrays['params'].shape}, expected {params.shape})")
    try:
        params[...] = arrays["params"]
        sd = {k[len(prefix) + 1:]: v for k, v in {**meta, **arrays}.items() if k.startswith(prefix + "_")}
        opt.load_state_dict(sd)
        for k, g in rngs.items():
            g.bit_generator.state = meta["rng"][k]
        runner.load(meta["runner"], arrays)
        state = join_arrays(meta["critic_state"], arrays, "state_")
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {path} cannot be read ({type(e).__name__}: {e})") from None
    out = {k: meta[k] for k in counters}
    out.update(curve=meta["curve"], episodes=[tuple(e) for e in meta["episodes"]], state=state,
               env_exact=bool(meta["runner"].get("env_exact", False)))
    return out


def set_aside(path) -> Path:
    """Rename a damaged checkpoint to PATH.damaged (PATH.damaged.1, ... if taken); returns the new path."""
    path = Path(path)
    target, k = path.with_name(path.name + ".damaged"), 0
    while target.exists():
        k += 1
        target = path.with_name(f"{path.name}.damaged.{k}")
    os.replace(path, target)
    return target


def _csv_bytes(header: list, rows: list) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue().encode()


def write_progress(run_dir, curve: list, episodes: list) -> None:
    """RUN_DIR/curve.csv (one row per iteration) and RUN_DIR/episodes.csv, written atomically."""
    run_dir = Path(run_dir)
    if curve:
        header = list(curve[0].keys())
        write_bytes_atomic(run_dir / "curve.csv", _csv_bytes(header, [[row.get(k) for k in header] for row in curve]))
    write_bytes_atomic(run_dir / "episodes.csv",
                       _csv_bytes(["global_step", "return", "length"], [list(e) for e in episodes]))


class RunLocked(ValueError):
    """The run folder is being trained by another process."""


class RunLock:
    """Exclusive lock on a run folder (``fcntl.flock`` on RUN_DIR/.lock) while a process trains it.

    The lock goes with the process: a killed trainer releases it. ``with RunLock(dir): ...``
    raises RunLocked (one line, naming the folder and the holder's pid) if another process holds it.
    """

    def __init__(self, run_dir):
        self.path = Path(run_dir) / ".lock"
        self._fd = None

    def __enter__(self) -> "RunLock":
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise RunLocked(f"run folder {self.path.parent} is being trained by another process "
                            f"(pid {holder}); wait for it to finish or use another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        import fcntl

        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


class TrainingRun:
    """One training loop's run folder: its lock, RUN_DIR/checkpoint.npz and the progress CSVs.

    ``with TrainingRun(run_dir, signature=..., opt=..., params=..., rngs=..., runner=...) as run:``
    holds the folder's ``RunLock`` for the loop's lifetime. ``run.start(resume)`` loads the
    checkpoint into the objects when ``resume`` is set and one exists, and returns where the loop
    stands (``restore_training_state``'s dict plus "resumed"), or a fresh start: counters 0, empty
    curve and episodes, no carried state. ``run.save(counters, curve, episodes, state)`` checkpoints
    atomically and rewrites curve.csv / episodes.csv. With ``run_dir=None`` nothing is locked, read
    or written. ``counters`` names the loop's position entries (the first one counts iterations).
    """

    def __init__(self, run_dir, *, signature: dict, opt, params: np.ndarray, rngs: dict, runner,
                 counters=("iteration", "global_step", "wall_time")):
        self.run_dir = None if run_dir is None else Path(run_dir)
        self.checkpoint = None if run_dir is None else self.run_dir / "checkpoint.npz"
        self.signature, self.opt, self.params, self.rngs, self.runner = signature, opt, params, rngs, runner
        self.counters = tuple(counters)
        self._lock: Optional[RunLock] = None

    def __enter__(self) -> "TrainingRun":
        if self.run_dir is not None:
            self._lock = RunLock(self.run_dir).__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._lock is not None:
            self._lock.__exit__(*exc)
            self._lock = None

    def start(self, resume: bool) -> dict:
        """Restore from the checkpoint if ``resume`` and it exists; else the fresh state."""
        if resume and self.checkpoint is not None and self.checkpoint.exists():
            st = restore_training_state(self.checkpoint, signature=self.signature, counters=self.counters,
                                        opt=self.opt, params=self.params, rngs=self.rngs, runner=self.runner)
            return {**st, "resumed": True}
        fresh = {k: 0.0 if k == "wall_time" else 0 for k in self.counters}
        return {**fresh, "curve": [], "episodes": [], "state": {}, "env_exact": True, "resumed": False}

    def save(self, counters: dict, curve: list, episodes: list, state: Optional[dict] = None) -> None:
        """Checkpoint (``save_training_state``) and write the progress CSVs; nothing without a folder."""
        if self.checkpoint is None:
            return
        save_training_state(self.checkpoint, signature=self.signature, counters=counters, opt=self.opt,
                            params=self.params, rngs=self.rngs, runner=self.runner, curve=curve,
                            episodes=episodes, state=state)
        write_progress(self.run_dir, curve, episodes)
