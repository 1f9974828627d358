"""The paper's MuJoCo comparison: {ppo, rppo} x {noise 0, 0.1} x environments x seeds.

    python -m experiments.mujoco_sweep --envs Hopper-v4,Walker2d-v4 --seeds 3 --steps 1000000 \\
        --workers 2 --out runs/sweep
    python -m experiments.mujoco_sweep ... --scheduler tcp://HOST:8786     # on a Dask cluster

Every run is one ``experiments.mujoco`` run (the same library path, ``deep.sweep.execute_run`` on
``runs.run_experiment``, the same output files; its results.json records that command line), in
``OUT/runs/ENV_ALGO_noiseSIGMA_seedS/``. Runs go to ``--workers`` local worker processes (1: one
after another in this process), or, with ``--scheduler``, to a Dask cluster (``local``: one of
``--workers`` processes on this machine; an address: a running scheduler's workers; install the
``dask`` extra; docs/cluster.md). The sweep is resumable: a run whose ``results.json`` says it
finished is not redone, and a run that was stopped continues from its checkpoint (on a cluster,
from the last checkpoint its worker sent back). A run on a Dask worker trains in a temporary folder
there and sends its output files back, so the folder layout is the same either way. A run that
fails or diverges is one line in the log and its record in the sweep's ``results.json`` (an env or a
plugin that breaks is named with the method and what was expected, as ``experiments.mujoco`` says
it), the others go on, and the exit status is 1; ``--debug`` logs the failed run's traceback too.
Bad arguments are one line and exit status 2 before any run starts; the list flags (``--envs``,
``--algos``, ``--noises``) each take one comma-separated list.

Outputs: ``OUT/results.json`` (per run: status; per (task, method, noise): the report of the
sweep's finished runs, ``rvf_tabular.deep.report``, with Welch tests), ``OUT/sweep.png``
(the paper's layout: tasks in columns, noise levels in rows; mean over seeds +- one standard error)
and ``OUT/beta.png`` (mean and standard deviation of beta over training, R-PPO runs).
"""
from __future__ import annotations

import itertools
import math
import os
import sys
import time
from pathlib import Path

from rvf_tabular.deep import algos, runs
from rvf_tabular.deep.common import SettingError
from rvf_tabular.deep.envs import EnvError, check_env_id, make_env
from rvf_tabular.deep.observe import OBSERVATIONS, check_observe
from rvf_tabular.deep.report import markdown, plot_beta, plot_table, report
from rvf_tabular.deep.runs import MAX_NOISE
from rvf_tabular.deep.sweep import checkpoint_usable, critic_kwargs, execute_run, run_argv, run_finished, run_name
from rvf_tabular.learners.plugins import is_file_plugin
from rvf_tabular.toolkit.cli import CommaList, OneLineParser, add_debug_argument, clock_text, load_plugins, plugin_sources
from rvf_tabular.toolkit.cluster import JobPool, add_scheduler_argument, check_scheduler
from rvf_tabular.toolkit.output import run_header, write_bytes_atomic, write_json_atomic

__all__ = ["run_name", "run_argv", "build_specs", "run_sweep", "summarise", "sweep_progress", "main"]


def _drain(queue, out: Path, log) -> None:
    """Client side of ``deep.sweep.CheckpointShipper``: write shipped checkpoints, print per-run progress."""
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


def sweep_jobs(todo: list[dict], out: Path, queue_name: str | None, log, debug: bool = False) -> list[dict]:
    """The ``execute_run`` keyword arguments of each spec to run: locally its folder in the sweep; on
    a cluster (``queue_name``) the bytes of its usable checkpoint, if any, and that folder's name."""
    jobs = []
    for spec in todo:
        run_dir = out / "runs" / run_name(spec)
        run_dir.mkdir(parents=True, exist_ok=True)
        if queue_name is None:
            jobs.append(dict(spec=spec, workdir=str(run_dir), debug=debug))
        else:
            ck = run_dir / "checkpoint.npz"
            data = ck.read_bytes() if checkpoint_usable(ck, log) else None
            jobs.append(dict(spec=spec, checkpoint=data, queue_name=queue_name, record_out=str(run_dir), debug=debug))
    return jobs


def run_sweep(specs: list[dict], out: Path, workers: int | None = 1, scheduler: str | None = None,
              log=lambda msg: print(msg, file=sys.stderr, flush=True), debug: bool = False) -> list[dict]:
    """Run every spec not yet finished (``toolkit.cluster.JobPool``: this process, ``workers``
    spawned processes, or a Dask cluster); returns one status record per spec (``debug``: a failed
    run's traceback is logged after its line)."""
    records, todo = {}, []
    for spec in specs:
        if run_finished(out / "runs" / run_name(spec)):
            records[run_name(spec)] = dict(name=run_name(spec), status="finished", message="already done")
        else:
            todo.append(spec)
    log(f"[sweep] {len(specs)} runs, {len(specs) - len(todo)} already finished, {len(todo)} to run")
    if not todo:
        return [records[run_name(s)] for s in specs]
    t_start = time.perf_counter()

    def finished(_, rec):
        trace = rec.pop("traceback", None)
        for fname, data in rec.pop("files", {}).items():
            write_bytes_atomic(out / "runs" / rec["name"] / fname, data)
        records[rec["name"]] = rec
        n = len(records) - (len(specs) - len(todo))
        log(f"[sweep] {n}/{len(todo)} {rec['name']}: {rec['status']} ({rec['wall_time_s']:.0f}s)"
            f"{' ' + rec['message'] if rec['message'] else ''}; "
            f"{sweep_progress(time.perf_counter() - t_start, n, len(todo))}")
        if trace:
            log(trace)

    with JobPool(workers, scheduler, start="spawn") as pool:
        queue = qname = None
        if pool.client is not None:
            from distributed import Queue

            qname = f"rvf-sweep-{os.getpid()}-{time.time_ns()}"
            queue = Queue(qname, client=pool.client)
        pool.run(execute_run, sweep_jobs(todo, out, qname, log, debug), on_result=finished,
                 waiting=None if queue is None else (lambda: _drain(queue, out, log)))
        if queue is not None:
            _drain(queue, out, log)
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
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes, alone or as the cluster of --scheduler local (default: the cores "
                        "available; 1 without --scheduler runs every run in this process)")
    add_scheduler_argument(p)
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
        if getattr(args, name) is not None and getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")
    if args.first_seed < 0:
        p.error(f"--first-seed must be >= 0, got {args.first_seed}")
    plugins = plugin_sources(args.plugin)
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
        kwargs = critic_kwargs(algo, settings, {"backprop_steps": args.backprop_steps})
        try:
            runs.check_settings(algo, env, args.first_seed, args.noises[0], args.observe, args.steps, kwargs)
        except SettingError as e:
            p.error(e.flag())
    check_scheduler(p, args)                  # last: it may connect to a scheduler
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
