"""The paper's MuJoCo comparison: {ppo, rppo} x {noise 0, 0.1} x environments x seeds.

    python -m experiments.mujoco_sweep --envs Hopper-v4,Walker2d-v4 --seeds 3 --steps 1000000 \\
        --workers 2 --out runs/sweep
    python -m experiments.mujoco_sweep ... --scheduler tcp://HOST:8786     # on a Dask cluster

Every run is one ``experiments.mujoco`` run (the same library path, ``runs.run_experiment``, the
same output files; its results.json records that command line), in
``OUT/runs/ENV_ALGO_noiseSIGMA_seedS/``. Runs go to ``--workers`` local worker processes, or, with
``--scheduler``, to a Dask distributed cluster through its ``concurrent.futures`` executor (install
the ``dask`` extra). The sweep is resumable: a run whose ``results.json`` says it finished is not
redone, and a local run that was killed continues from its checkpoint. A remote run trains in a
temporary folder on its worker and sends its output files back, so the folder layout is the same
either way. A run that fails or diverges is one line in the log and its record in the sweep's
``results.json`` (an env or a plugin that breaks is named with the method and what was expected, as
``experiments.mujoco`` says it), the others go on, and the exit status is 1; ``--debug`` logs the
failed run's traceback too. Bad arguments are one line and exit status 2 before any run starts; the
list flags (``--envs``, ``--algos``, ``--noises``) each take one comma-separated list.

Outputs: ``OUT/results.json`` (per run: status; per (task, method, noise): the report of the
sweep's finished runs, ``rvf_tabular.deep.report``, with Welch tests), ``OUT/sweep.png``
(the paper's layout: tasks in columns, noise levels in rows; mean over seeds +- one standard error)
and ``OUT/beta.png`` (mean and standard deviation of beta over training, R-PPO runs).
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import itertools
import json
import math
import multiprocessing
import os
import re
import sys
import tempfile
import time
import traceback
from pathlib import Path

from rvf_tabular.core.errors import DivergenceError
from rvf_tabular.deep import algos, runs
from rvf_tabular.deep.checkpoint import CheckpointError, load_checkpoint
from rvf_tabular.deep.common import ProtocolError, SettingError
from rvf_tabular.deep.envs import EnvError, EnvFault, check_env_id, make_env
from rvf_tabular.deep.observe import OBSERVATIONS, check_observe
from rvf_tabular.deep.report import markdown, plot_beta, plot_table, report
from rvf_tabular.deep.resume import set_aside
from rvf_tabular.deep.runs import MAX_NOISE, RUN_FILES
from rvf_tabular.learners.plugins import is_file_plugin
from rvf_tabular.toolkit.cli import CommaList, OneLineParser, add_debug_argument, clock_text, load_plugins
from rvf_tabular.toolkit.output import run_header, write_bytes_atomic, write_json_atomic


def run_name(spec: dict) -> str:
    """The run's folder name (``runs.run_name``, by its method)."""
    return runs.run_name(spec["env"], spec["algo"], spec["noise"], spec["seed"], spec.get("observe", "all"))


def _critic_kwargs(algo: str, settings: dict, spec: dict) -> dict:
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


def train_spec(spec: dict, out: str, resume: bool) -> dict:
    """Train one run of the sweep into ``out`` (``runs.run_experiment``, as experiments.mujoco does),
    after loading the spec's plugins; returns its record. Raises what the run raises."""
    for p in spec.get("plugins", ()):
        algos.load_plugin(p)
    algo, settings = algos.method_settings(spec["algo"])
    observe = spec.get("observe", "all")
    cfg = algos.make_config(algo, total_steps=int(spec["steps"]), noise=float(spec["noise"]),
                            **({} if observe == "all" else {"observe": observe}))
    return runs.run_experiment(spec["env"], algo, cfg, int(spec["seed"]), out,
                               critic_kwargs=_critic_kwargs(algo, settings, spec), resume=resume,
                               eval_episodes=int(spec["eval_episodes"]), argv=run_argv(spec, out, resume))


def _checkpoint_usable(path: Path, log) -> bool:
    """True if ``path`` is a readable checkpoint; a damaged one is set aside (and logged)."""
    if not path.exists():
        return False
    try:
        load_checkpoint(str(path))
        return True
    except CheckpointError as e:
        log(f"[sweep] {e}; starting that run over (damaged file kept as {set_aside(path)})")
        return False


class _CheckpointShipper:
    """On a remote worker: send the run's checkpoint to the client whenever it changes (Dask Queue).

    A thread polls OUT/checkpoint.npz every ``period`` seconds and puts (run name, iteration line,
    checkpoint bytes) on the sweep's ``distributed.Queue``; the client writes the checkpoint into
    the sweep folder and prints the progress, so a killed remote run resumes from it.
    """

    def __init__(self, queue_name: str, name: str, out: str, period: float = 20.0):
        import threading

        self.name, self.path, self.period = name, Path(out) / "checkpoint.npz", period
        self.queue_name, self._stop = queue_name, threading.Event()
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

    def _ship(self):
        try:
            mtime = self.path.stat().st_mtime_ns
        except FileNotFoundError:
            return
        if mtime == getattr(self, "_sent", None):
            return
        data = self.path.read_bytes()
        progress = (Path(self.path.parent) / "curve.csv")
        line = progress.read_text().strip().splitlines()[-1] if progress.exists() else ""
        self._queue.put({"name": self.name, "checkpoint": data, "curve_row": line})
        self._sent = mtime

    def _run(self):
        while not self._stop.wait(self.period):
            self._ship()


def execute_run(spec: dict, workdir: str | None = None, checkpoint: bytes | None = None,
                queue_name: str | None = None, debug: bool = False) -> dict:
    """Run one configuration; the function a worker (local process or Dask worker) executes.

    With ``workdir`` (a local sweep) the run writes there directly and resumes a checkpoint it finds.
    Without it (a remote worker) it trains in a temporary folder, starting from ``checkpoint``
    (bytes of the sweep folder's checkpoint, if any), ships its checkpoint back while it trains
    (``queue_name``) and returns its output files as bytes. Never raises: failures come back as a
    status with a one-line message (an env's or a plugin's fault, ``EnvFault`` / ``ProtocolError``,
    says itself which and what was expected; ``debug``: the record holds the traceback too).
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
    log = lambda m: print(m, file=sys.stderr, flush=True)
    resume = _checkpoint_usable(Path(out) / "checkpoint.npz", log)
    status, message, trace = "finished", "", None
    ship = _CheckpointShipper(queue_name, run_name(spec), out) if (workdir is None and queue_name) else contextlib.nullcontext()
    try:
        with ship:
            train_spec(spec, out, resume)
    except Exception as exc:  # noqa: BLE001 - one run's failure must not stop the sweep
        status = "failed"
        message = (f"diverged: {exc}" if isinstance(exc, DivergenceError) else str(exc)
                   if isinstance(exc, (EnvFault, ProtocolError)) else f"{type(exc).__name__}: {exc}")
        message = " ".join(message.split())
        trace = traceback.format_exc().rstrip() if debug else None
    files = {}
    if workdir is None:
        for name in RUN_FILES:
            path = os.path.join(out, name)
            if os.path.exists(path):
                files[name] = Path(path).read_bytes()
        tmp.cleanup()
    rec = dict(name=run_name(spec), status=status, message=message, wall_time_s=time.time() - t0, files=files)
    return rec if trace is None else {**rec, "traceback": trace}


def run_finished(run_dir: Path) -> bool:
    """True if RUN_DIR/results.json says the run finished."""
    path = run_dir / "results.json"
    if not path.exists():
        return False
    try:
        return bool(json.loads(path.read_text()).get("finished"))
    except (json.JSONDecodeError, OSError):
        return False


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: a thread that ends this worker when the sweep process that started it dies."""
    import threading

    def watch():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, daemon=True).start()


def make_executor(workers: int, scheduler: str | None):
    """A ``concurrent.futures`` executor: local processes (which exit with the sweep), or a Dask cluster's."""
    if scheduler is None:
        return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                      initializer=_exit_with_parent, initargs=(os.getpid(),)), None
    try:
        from distributed import Client
    except ImportError as exc:
        raise ValueError("--scheduler needs Dask: pip install -e '.[dask]'") from exc
    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"--scheduler {scheduler!r}: cannot connect to a Dask scheduler there "
                         f"({type(exc).__name__})") from None
    return client.get_executor(pure=False), client


def _drain(queue, out: Path, log) -> None:
    """Client side of ``_CheckpointShipper``: write shipped checkpoints, print per-run progress."""
    while queue.qsize() > 0:
        msg = queue.get()
        write_bytes_atomic(out / "runs" / msg["name"] / "checkpoint.npz", msg["checkpoint"])
        row = msg["curve_row"].split(",")
        log(f"[sweep] {msg['name']}: iteration {row[0] if row else '?'}, checkpoint received")


def sweep_progress(elapsed: float, done: int, total: int) -> str:
    """"sweep elapsed H:MM:SS, eta H:MM:SS": the time left at the mean wall time per finished run so far
    (runs finish in parallel, so this already counts the workers)."""
    eta = elapsed * (total - done) / done if done else float("nan")
    return f"sweep elapsed {clock_text(elapsed, hours=True)}, eta {clock_text(eta, hours=True) if math.isfinite(eta) else '?'}"


def run_sweep(specs: list[dict], out: Path, workers: int = 1, scheduler: str | None = None,
              log=lambda msg: print(msg, file=sys.stderr, flush=True), debug: bool = False) -> list[dict]:
    """Run every spec not yet finished; returns one status record per spec (``debug``: a failed run's
    traceback is logged after its line)."""
    records, todo = {}, []
    for spec in specs:
        run_dir = out / "runs" / run_name(spec)
        if run_finished(run_dir):
            records[run_name(spec)] = dict(name=run_name(spec), status="finished", message="already done")
        else:
            todo.append(spec)
    log(f"[sweep] {len(specs)} runs, {len(specs) - len(todo)} already finished, {len(todo)} to run")
    if not todo:
        return [records[run_name(s)] for s in specs]
    executor, client = make_executor(workers, scheduler)
    queue = None
    try:
        futures = {}
        if client is not None:
            from distributed import Queue

            qname = f"rvf-sweep-{os.getpid()}-{time.time_ns()}"
            queue = Queue(qname, client=client)
        for spec in todo:
            run_dir = out / "runs" / run_name(spec)
            run_dir.mkdir(parents=True, exist_ok=True)
            if client is None:
                futures[executor.submit(execute_run, spec, str(run_dir), debug=debug)] = spec
            else:
                ck = run_dir / "checkpoint.npz"
                data = ck.read_bytes() if _checkpoint_usable(ck, log) else None
                futures[executor.submit(execute_run, spec, None, data, qname, debug=debug)] = spec
        pending = set(futures)
        done_count, t_start = 0, time.perf_counter()
        while pending:
            finished, pending = cf.wait(pending, timeout=2.0, return_when=cf.FIRST_COMPLETED)
            if queue is not None:
                _drain(queue, out, log)
            for fut in finished:
                rec = fut.result()
                trace = rec.pop("traceback", None)
                for fname, data in rec.pop("files", {}).items():
                    write_bytes_atomic(out / "runs" / rec["name"] / fname, data)
                records[rec["name"]] = rec
                done_count += 1
                log(f"[sweep] {done_count}/{len(todo)} {rec['name']}: {rec['status']} "
                    f"({rec['wall_time_s']:.0f}s){' ' + rec['message'] if rec['message'] else ''}; "
                    f"{sweep_progress(time.perf_counter() - t_start, done_count, len(todo))}")
                if trace:
                    log(trace)
    finally:
        executor.shutdown(wait=True)
        if client is not None:
            client.close()
    return [records[run_name(s)] for s in specs]


# ------------------------------------------------------------------------------------ summary
def summarise(specs: list[dict], records: list[dict], out: Path) -> tuple[dict, dict]:
    """(per-run status plus the report of the sweep's finished runs, ``report.report``; their pooled
    groups, ``runs.pool``)."""
    status = [dict(spec, name=run_name(spec), status=rec["status"], message=rec.get("message", ""))
              for spec, rec in zip(specs, records)]
    found = runs.find_runs([out / "runs" / run_name(s) for s in specs if (out / "runs" / run_name(s)).is_dir()])
    groups = runs.pool(found)
    return {"runs": status, **report(groups)}, groups


def build_specs(envs, algos, noises, seeds, steps, backprop_steps, eval_episodes, observe="all",
                plugins=()) -> list[dict]:
    """Every (seed, env, noise, algo), seed-major: a sweep cut short has every cell at equal depth.
    ``observe`` (``experiments.mujoco --observe``) is the same for every run; "all" is not recorded;
    ``plugins`` (``--plugin``, recorded only if any) are imported by every run."""
    obs = {} if observe == "all" else {"observe": observe}
    plug = {"plugins": list(plugins)} if plugins else {}
    return [dict(env=e, algo=a, noise=float(n), seed=int(s), steps=int(steps),
                 backprop_steps=int(backprop_steps), eval_episodes=int(eval_episodes), **obs, **plug)
            for s, e, n, a in itertools.product(seeds, envs, noises, algos)]


def build_parser() -> OneLineParser:
    """The command line (module docstring)."""
    p = OneLineParser(prog="python -m experiments.mujoco_sweep", description=__doc__)
    p.add_argument("--envs", action=CommaList, default=["Hopper-v4"], metavar="ENVS",
                   help="comma-separated gymnasium ids of continuous-control tasks (Box actions), e.g. "
                        "MuJoCo's, or MODULE:ID / FILE.py:ID as experiments.mujoco --env (default Hopper-v4)")
    p.add_argument("--algos", action=CommaList, default=["ppo", "rppo"], metavar="ALGOS",
                   help="comma-separated methods: ppo, rppo (the authors' R-PPO: one joint gradient clip), "
                        "rppo-separate (beta's gradient clipped on its own), the other algorithms of "
                        "experiments.mujoco (ppo_large, gru_ppo_window, gru_ppo_episode, a2c, ra2c) and any a "
                        "--plugin registers (default ppo,rppo)")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE_OR_FILE",
                   help="import this module (or FILE.py), which registers algorithms "
                        "(experiments.mujoco --plugin), here and in every run (repeatable)")
    p.add_argument("--noises", action=CommaList, item=float, default=[0.0, 0.1], metavar="SIGMAS",
                   help=f"comma-separated sensor noise sigmas in [0, {MAX_NOISE:g}] (default 0,0.1)")
    p.add_argument("--observe", choices=OBSERVATIONS, default="all",
                   help="what every run's agent observes (experiments.mujoco --observe; default all): "
                        "positions hides the joint velocities")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per configuration (default 3)")
    p.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--steps", type=int, default=1_000_000, help="environment steps per run (default 1M)")
    p.add_argument("--backprop-steps", type=int, default=5, help="R-PPO's truncation window N (default 5)")
    p.add_argument("--eval-episodes", type=int, default=10, help="deterministic evaluation episodes per run")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)), help="local worker processes")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address (e.g. tcp://host:8786): run on that cluster instead")
    p.add_argument("--out", type=Path, default=Path("runs/mujoco_sweep"), help="sweep folder")
    add_debug_argument(p)
    return p


def _check_envs(p, envs, observe: str) -> None:
    """Each env id is registered, has the ``observe`` setting and is continuous control (built once
    here, as every run will build it)."""
    for env in envs:
        try:
            check_env_id(env)
        except EnvError as e:
            p.error(f"--envs: {e}")
        try:
            check_observe(observe, env)
        except ValueError as e:
            p.error(f"--{e}")
        try:
            make_env(env, observe).close()
        except EnvError as exc:
            p.error(f"--envs: {exc}")


def check_args(p, args) -> list:
    """Every check of the command line before any run (p.error: one line, exit 2); returns the
    plugins, .py files as absolute paths (every run imports them)."""
    for name in ("seeds", "workers", "backprop_steps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")
    if args.first_seed < 0:
        p.error(f"--first-seed must be >= 0, got {args.first_seed}")
    plugins = [str(Path(x).resolve()) if x.endswith(".py") else x for x in args.plugin]
    args.envs = [_absolute_file(e) for e in args.envs]
    load_plugins(p, plugins, algos.load_plugin)
    bad = [a for a in args.algos if a not in algos.methods()]
    if bad:
        p.error(f"--algos must be among {', '.join(algos.methods())}, got {bad[0]!r}")
    if args.eval_episodes < 0:
        p.error(f"--eval-episodes must be >= 0, got {args.eval_episodes}")
    if args.steps < 2048:
        p.error(f"--steps must be >= 2048 (one rollout), got {args.steps}")
    bad = [n for n in args.noises if not _valid(runs.check_noise, n)]
    if bad:
        p.error(f"--noises must be finite sigmas in [0, {MAX_NOISE:g}] (as in experiments.mujoco), got {bad}")
    if args.scheduler is not None and not re.match(r"^(tcp|tls|ws|wss|inproc|ucx)://[^\s/]+$", args.scheduler):
        p.error(f"--scheduler must be a Dask scheduler address such as tcp://HOST:8786, got {args.scheduler!r}")
    if args.out.exists() and not args.out.is_dir():
        p.error(f"--out {args.out} exists and is not a folder")
    for name in ("envs", "algos", "noises"):
        vals = getattr(args, name)
        dup = sorted({v for v in vals if vals.count(v) > 1}, key=str)
        if dup:
            p.error(f"--{name} lists {dup[0]!r} more than once")
    _check_envs(p, args.envs, args.observe)
    for env, method in itertools.product(args.envs, args.algos):   # each run's settings: experiments.mujoco's check
        algo, settings = algos.method_settings(method)
        kwargs = _critic_kwargs(algo, settings, {"backprop_steps": args.backprop_steps})
        try:
            runs.check_settings(algo, env, args.first_seed, args.noises[0], args.observe, args.steps, kwargs)
        except SettingError as e:
            p.error(e.flag())
    return plugins


def _absolute_file(env_id: str) -> str:
    """A FILE.py:ID env id with FILE.py as an absolute path (as the sweep records --plugin files: every
    run imports it, wherever it runs); other ids as they are."""
    module, _, name = env_id.rpartition(":")
    return f"{Path(module).resolve()}:{name}" if module and is_file_plugin(module) else env_id


def _valid(check, value) -> bool:
    """True if ``check(value)`` accepts it (raises no ValueError)."""
    try:
        check(value)
    except ValueError:
        return False
    return True


def write_summary(specs, records, out: Path, argv, wall: float) -> list:
    """OUT/results.json (``summarise``, after ``run_header``), sweep.png and beta.png of the finished
    runs; prints their tables; returns the files written."""
    summary, groups = summarise(specs, records, out)
    summary = {**run_header("experiments.mujoco_sweep", argv), "wall_time_s": wall, **summary}
    files = [str(write_json_atomic(out / "results.json", summary))]
    if groups:
        files.append(str(plot_table(groups, out / "sweep.png")))
        beta = plot_beta(groups, out / "beta.png")
        files += [str(beta)] if beta else []
        print(markdown({k: summary[k] for k in ("rows", "welch_tests", "beta")}))
    return files


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    plugins = check_args(p, args)
    specs = build_specs(args.envs, args.algos, args.noises,
                        range(args.first_seed, args.first_seed + args.seeds), args.steps,
                        args.backprop_steps, args.eval_episodes, args.observe, plugins)
    t0 = time.time()
    try:
        records = run_sweep(specs, args.out, workers=args.workers, scheduler=args.scheduler, debug=args.debug)
    except (ValueError, OSError) as exc:
        p.error(str(exc))
    print("wrote " + ", ".join(write_summary(specs, records, args.out, argv, time.time() - t0)))
    return 1 if any(r["status"] != "finished" for r in records) else 0


if __name__ == "__main__":
    sys.exit(main())
