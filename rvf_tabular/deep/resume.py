"""Resume: the whole training state in one checkpoint, the progress files beside it, and a lock.

``save_training_state`` / ``restore_training_state`` write and read everything that ``loop.train_loop``
needs to continue bit for bit: parameters, Adam moments and step, the random streams, the runner
(normalisers, the MuJoCo simulator state mid-episode), the critic's carried state, the curve and
the finished episodes. ``write_progress`` keeps ``curve.csv`` and ``episodes.csv`` current so a
running or killed run can be inspected. ``RunLock`` makes a run folder one process's at a time; its
``.lock`` file goes when the run ends. ``TrainingRun`` puts the three together for a training loop:
every trainer (PPO and its critics, the recurrent-policy PPO, A2C) starts, checkpoints and resumes
through it. A run that starts over replaces the folder's checkpoint; only a damaged (unreadable) one
is kept, as ``checkpoint.npz.damaged`` (``set_aside_if_damaged``), and only the latest such copy.
"""
from __future__ import annotations

import csv
import fcntl
import io
import os
import shutil
from pathlib import Path
from typing import Optional

import numpy as np

from ..toolkit.output import remove_stale_temporaries, write_bytes_atomic
from .checkpoint import (CHECKPOINT_VERSION, CheckpointError, CheckpointMismatch, describe_mismatch, join_arrays,
                         load_checkpoint, save_checkpoint, split_arrays)

__all__ = ["TrainingRun", "save_training_state", "restore_training_state", "write_progress", "set_aside",
           "checkpoint_problem", "set_aside_if_damaged", "RunLock", "RunLocked", "RUN_FOLDER_FILES", "CheckpointError", "CheckpointMismatch"]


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


_ENTRIES = ("version", "signature", "rng", "runner", "critic_state", "curve", "episodes")  # besides the counters


def restore_training_state(path, *, signature, counters=("iteration", "global_step", "wall_time"), opt, params,
                           rngs: dict, runner) -> dict:
    """Load a checkpoint of ``save_training_state`` into the objects; returns what the loop needs.

    Raises CheckpointMismatch if it was written by another configuration, CheckpointError if it
    cannot be read. Returns {the counters..., "curve", "episodes", "state" (the carried values),
    "env_exact" (the runner continued the same episodes)}.
    """
    prefix = getattr(opt, "state_prefix", "opt")
    meta, arrays = load_checkpoint(str(path), required=("params",))
    need = (*_ENTRIES, *counters)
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
    """Rename a damaged checkpoint to PATH.damaged, replacing an earlier damaged copy (so a folder keeps
    at most one, however often it is restarted); returns the new path."""
    path = Path(path)
    target = path.with_name(path.name + ".damaged")
    if target.is_dir() and not target.is_symlink():      # a rename replaces a file, not a folder
        shutil.rmtree(target)
    elif os.path.lexists(target) and path.is_dir():
        target.unlink()
    os.replace(path, target)
    return target


def set_aside_if_damaged(path) -> Optional[Path]:
    """Before a run starts over: if the checkpoint PATH exists and cannot be read (``load_checkpoint``
    raises CheckpointError, or an entry every training state has is missing), ``set_aside`` it and
    return the new path; an intact checkpoint (or none) stays where it is, for the new run to
    replace, and None is returned."""
    path = Path(path)
    return set_aside(path) if os.path.lexists(path) and checkpoint_problem(path) else None


def checkpoint_problem(path) -> Optional[str]:
    """Why the checkpoint PATH cannot resume a run (``load_checkpoint``'s CheckpointError, or an entry
    every training state has is missing), in one line; None if it can."""
    try:
        meta, _ = load_checkpoint(str(path))
    except CheckpointError as e:
        return str(e)
    missing = [k for k in _ENTRIES if k not in meta]
    return f"checkpoint {path} cannot be read (entry {missing[0]!r} is missing)" if missing else None


def _csv_bytes(header: list, rows: list) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue().encode()


#: the files of a run folder: the trainer's (checkpoint, progress CSVs) and the finished run's summary and
#: figure (``runs.run_experiment``); a rerun removes the temporaries a killed writer of any of them left
RUN_FOLDER_FILES = ("checkpoint.npz", "curve.csv", "episodes.csv", "results.json", "learning_curve.png")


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
    Leaving the block (the run finished, was stopped or failed) removes ``.lock``, and only the file
    this lock holds: it is unlinked while still locked, and a process that locked the file just as it
    was unlinked sees that it no longer is the one at RUN_DIR/.lock and locks that one instead.
    """

    def __init__(self, run_dir):
        self.path = Path(run_dir) / ".lock"
        self._fd = None

    def _holds_the_path(self, fd) -> bool:
        """True if ``fd`` is the file now at ``self.path`` (not one unlinked since it was opened)."""
        try:
            return os.path.samestat(os.fstat(fd), os.stat(self.path))
        except FileNotFoundError:
            return False

    def __enter__(self) -> "RunLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(100):                 # each retry means another holder just released the folder
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise RunLocked(f"run folder {self.path.parent} is being trained by another process "
                                f"(pid {holder}); wait for it to finish or use another --out") from None
            if self._holds_the_path(fd):
                break
            os.close(fd)                     # locked a .lock its holder removed meanwhile: take the new one
        else:
            raise RunLocked(f"run folder {self.path.parent}: its .lock file keeps being replaced by other "
                            "processes; wait for them to finish or use another --out")
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            try:
                if self._holds_the_path(self._fd):
                    os.unlink(self.path)     # still locked here, so no other process holds this file
            finally:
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
        """Restore from the checkpoint if ``resume`` and it exists; else the fresh state. A fresh start
        replaces the folder's checkpoint: it is removed now, under the lock, so a run stopped before
        its first checkpoint cannot later be resumed as the old run. Either way the temporary files a
        killed writer of the folder's files (``RUN_FOLDER_FILES``) left behind are removed first, under
        the lock."""
        if self.run_dir is not None:
            for name in RUN_FOLDER_FILES:
                remove_stale_temporaries(self.run_dir, name)
        if resume and self.checkpoint is not None and self.checkpoint.exists():
            st = restore_training_state(self.checkpoint, signature=self.signature, counters=self.counters,
                                        opt=self.opt, params=self.params, rngs=self.rngs, runner=self.runner)
            return {**st, "resumed": True}
        if self.checkpoint is not None and self.checkpoint.is_file():
            self.checkpoint.unlink()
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
