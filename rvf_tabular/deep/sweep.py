"""One run of the MuJoCo sweep, as a job: ``execute_run(spec, ...)``, what a worker runs.

A spec is a plain dict (env, algo, noise, seed, steps, backprop_steps, eval_episodes, optionally
observe and plugins), one per run of the sweep. ``execute_run`` trains it as
``experiments.mujoco`` would (``runs.run_experiment``, the same files; its results.json records that
command line, ``run_argv``) and never raises: a failure comes back as a status.

* In a local sweep (``workdir``) the run writes into its folder of the sweep and resumes the
  checkpoint it finds there.
* On a Dask worker (no ``workdir``) it trains in a temporary folder, starting from the checkpoint
  bytes it was given, sends its checkpoint to the sweep's client whenever it changes
  (``CheckpointShipper``, through a ``distributed.Queue``), and returns its output files as bytes.

Either way its numbers are a pure function of its arguments: a run resumed from a checkpoint gives
the numbers of the uninterrupted run bit for bit, so a run that Dask computes again after losing a
worker, from the checkpoint it was submitted with, returns the same curves, episodes and scores
(only the header's time stamp and wall times differ).
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

from ..core.errors import DivergenceError
from . import algos, runs
from .common import ProtocolError
from .envs import EnvFault
from .resume import checkpoint_problem, set_aside

__all__ = ["run_name", "critic_kwargs", "run_argv", "train_spec", "checkpoint_usable", "CheckpointShipper",
           "execute_run", "run_finished", "SHIP_EVERY_S"]

SHIP_EVERY_S = 20.0     # how often a remote run looks for a new checkpoint to send


def run_name(spec: dict) -> str:
    """The run's folder name (``runs.run_name``, by its method)."""
    return runs.run_name(spec["env"], spec["algo"], spec["noise"], spec["seed"], spec.get("observe", "all"))


def critic_kwargs(algo: str, settings: dict, spec: dict) -> dict:
    """The critic's arguments of a run: the algorithm's defaults, its method's settings, the sweep's
    --backprop-steps where the critic has that argument (as experiments.mujoco fills them)."""
    kw = {**algos.critic_defaults(algo), **settings}
    if "backprop_steps" in kw:
        kw["backprop_steps"] = int(spec["backprop_steps"])
    return kw


def run_argv(spec: dict, out: str, resume: bool) -> list[str]:
    """The ``experiments.mujoco`` command line of one run (``--resume`` or ``--restart``): what the
    run's results.json records and what reruns it alone. The spec's plugins must be loaded."""
    argv = [a for p in spec.get("plugins", ()) for a in ("--plugin", p)]
    algo, settings = algos.method_settings(spec["algo"])
    argv += ["--env", spec["env"], "--algo", algo, "--steps", str(spec["steps"]),
             "--seed", str(spec["seed"]), "--noise", repr(float(spec["noise"])), "--out", out,
             "--eval-episodes", str(spec["eval_episodes"])]
    argv += [a for k, v in settings.items() for a in (f"--{k.replace('_', '-')}", str(v))]
    if spec.get("observe", "all") != "all":
        argv += ["--observe", spec["observe"]]
    if "backprop_steps" in algos.critic_defaults(algo):
        argv += ["--backprop-steps", str(spec["backprop_steps"])]
    return argv + (["--resume"] if resume else ["--restart"])


def train_spec(spec: dict, out: str, resume: bool, record_out: str | None = None) -> dict:
    """Train one run of the sweep into ``out`` (``runs.run_experiment``, as experiments.mujoco does),
    after loading the spec's plugins; returns its record. ``record_out``: the folder its recorded
    command line names (default ``out``; a remote run names its folder in the sweep, not the
    temporary one it trains in). Raises what the run raises."""
    for p in spec.get("plugins", ()):
        algos.load_plugin(p)
    algo, settings = algos.method_settings(spec["algo"])
    observe = spec.get("observe", "all")
    cfg = algos.make_config(algo, total_steps=int(spec["steps"]), noise=float(spec["noise"]),
                            **({} if observe == "all" else {"observe": observe}))
    return runs.run_experiment(spec["env"], algo, cfg, int(spec["seed"]), out,
                               critic_kwargs=critic_kwargs(algo, settings, spec), resume=resume,
                               eval_episodes=int(spec["eval_episodes"]),
                               argv=run_argv(spec, out if record_out is None else record_out, resume))


def checkpoint_usable(path: Path, log) -> bool:
    """True if ``path`` is a checkpoint a run can resume from (``resume.checkpoint_problem``); a
    damaged one is set aside (and logged)."""
    if not path.exists():
        return False
    why = checkpoint_problem(path)
    if why:
        log(f"[sweep] {why}; starting that run over (damaged file kept as {set_aside(path)})")
    return not why


class CheckpointShipper:
    """On a Dask worker: send the run's checkpoint to the client whenever it changes.

    A thread polls OUT/checkpoint.npz every ``period`` seconds and puts ``{name, checkpoint (bytes),
    curve_row}`` on the sweep's ``distributed.Queue``; the client writes the checkpoint into the
    sweep folder and prints the progress, so a sweep stopped on a cluster resumes from it.
    """

    def __init__(self, queue_name: str, name: str, out: str, period: float = SHIP_EVERY_S):
        self.name, self.path, self.period = name, Path(out) / "checkpoint.npz", period
        self.queue_name, self._stop, self._sent = queue_name, threading.Event(), None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        from distributed import Queue

        self._queue = Queue(self.queue_name)          # made in the task's thread (it has the worker's client)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._ship()                                 # the final state
        return False

    def _ship(self):
        try:
            mtime = self.path.stat().st_mtime_ns
        except FileNotFoundError:
            return
        if mtime == self._sent:
            return
        data = self.path.read_bytes()
        progress = self.path.parent / "curve.csv"
        line = progress.read_text().strip().splitlines()[-1] if progress.exists() else ""
        self._queue.put({"name": self.name, "checkpoint": data, "curve_row": line})
        self._sent = mtime

    def _run(self):
        while not self._stop.wait(self.period):
            self._ship()


def execute_run(spec: dict, workdir: str | None = None, checkpoint: bytes | None = None,
                queue_name: str | None = None, record_out: str | None = None, debug: bool = False) -> dict:
    """Run one configuration; the job a worker (this process, a local process or a Dask worker) runs.

    With ``workdir`` (a local sweep) the run writes there directly and resumes a checkpoint it finds.
    Without it (a Dask worker) it trains in a temporary folder, starting from ``checkpoint`` (bytes
    of the sweep folder's checkpoint, if any), ships its checkpoint back while it trains
    (``queue_name``) and returns its output files as bytes; its results.json names ``record_out``
    (the run's folder in the sweep) as its ``--out``. Returns ``{name, status, message,
    wall_time_s, files}`` (and ``traceback`` of a failure with ``debug``); never raises: a failure is
    a status with a one-line message (an env's or a plugin's fault, ``EnvFault`` / ``ProtocolError``,
    says itself which and what was expected).
    """
    t0 = time.time()
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="rvf_sweep_")
        out = tmp.name
        if checkpoint:
            Path(out, "checkpoint.npz").write_bytes(checkpoint)
    else:
        out = workdir
    resume = checkpoint_usable(Path(out) / "checkpoint.npz", lambda m: print(m, file=sys.stderr, flush=True))
    status, message, trace = "finished", "", None
    ship = CheckpointShipper(queue_name, run_name(spec), out) if (workdir is None and queue_name) \
        else contextlib.nullcontext()
    try:
        with ship:
            train_spec(spec, out, resume, record_out)
    except Exception as exc:  # noqa: BLE001 - one run's failure must not stop the sweep
        status, message = "failed", " ".join(failure_message(exc).split())
        trace = traceback.format_exc().rstrip() if debug else None
    files = {}
    if workdir is None:
        for name in runs.RUN_FILES:
            path = os.path.join(out, name)
            if os.path.exists(path):
                files[name] = Path(path).read_bytes()
        tmp.cleanup()
    rec = dict(name=run_name(spec), status=status, message=message, wall_time_s=time.time() - t0, files=files)
    return rec if trace is None else {**rec, "traceback": trace}


def failure_message(exc: BaseException) -> str:
    """A failed run's message: a divergence says so, an env's or a plugin's fault speaks for itself,
    anything else is named by its type."""
    if isinstance(exc, DivergenceError):
        return f"diverged: {exc}"
    if isinstance(exc, (EnvFault, ProtocolError)):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def run_finished(run_dir: Path) -> bool:
    """True if RUN_DIR/results.json says the run finished."""
    path = Path(run_dir) / "results.json"
    if not path.exists():
        return False
    try:
        return bool(json.loads(path.read_text()).get("finished"))
    except (json.JSONDecodeError, OSError):
        return False
