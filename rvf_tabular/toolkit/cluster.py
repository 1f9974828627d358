"""Where an experiment's jobs run: this process, local worker processes, or a Dask cluster.

The suite, ptd_figure and the MuJoCo sweep take one ``--scheduler local|ADDRESS`` with one meaning
(``add_scheduler_argument``, checked at parse time by ``check_scheduler``) and run their jobs
through one function, ``run_jobs`` (``JobPool.run``):

* no ``--scheduler``, ``--workers 1``: every job in this process, in order;
* no ``--scheduler``, ``--workers N``: N local processes (``pool.worker_pool``; they end with this one);
* ``--scheduler local``: a Dask ``LocalCluster`` of ``--workers`` processes started for the command;
* ``--scheduler tcp://HOST:PORT``: the workers of a running Dask scheduler (docs/cluster.md).

A job is an importable library function called with plain keyword arguments (numbers, strings,
lists): nothing of ``__main__`` and no closure, so a worker that imports the same rvf version can
run it. Jobs are pure: a job's result depends on its arguments only (its seeds are among them), so
Dask submits it with ``pure=True`` (its key is a hash of function and arguments) and, when a worker
dies mid-job, computes it again on another worker with the same result. Dask is optional: it is
imported only when a scheduler is asked for.
"""
from __future__ import annotations

import asyncio
import concurrent.futures as cf
import importlib.util
import re
import socket

from .pool import available_cores, worker_pool

__all__ = ["SCHEDULER_HELP", "add_scheduler_argument", "check_scheduler", "scheduler_problem", "parse_address",
           "JobPool", "run_jobs", "call"]

SCHEDULER_HELP = ("where the jobs run: 'local' starts a Dask cluster of --workers processes on this machine for "
                  "this command; an ADDRESS such as tcp://HOST:8786 sends them to the workers of a running Dask "
                  "scheduler, whose environment has this rvf version and the same package versions "
                  "(docs/cluster.md). Without it the jobs run in --workers local processes. The results are the "
                  "same bit for bit wherever the jobs run")
#: ``[scheme://]host:port`` of a Dask scheduler reached over TCP
ADDRESS = re.compile(r"^(?:(?P<scheme>tcp|tls|ws|wss)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):(?P<port>\d{1,5})$")
CONNECT_TIMEOUT_S = 10.0


def add_scheduler_argument(parser) -> None:
    """``--scheduler local|ADDRESS``, the same in every command that runs jobs (``SCHEDULER_HELP``)."""
    parser.add_argument("--scheduler", default=None, metavar="local|ADDRESS", help=SCHEDULER_HELP)


def parse_address(text: str) -> tuple[str, str, int]:
    """``(address with its scheme, host, port)`` of ``[scheme://]host:port`` (scheme tcp when none);
    ValueError if it is not one."""
    m = ADDRESS.match(str(text).strip())
    if m is None or not 0 < int(m["port"]) < 65536:
        raise ValueError(f"--scheduler must be 'local' or a Dask scheduler address such as tcp://HOST:8786, "
                         f"got {text!r}")
    scheme, host, port = m["scheme"] or "tcp", m["host"], int(m["port"])
    return f"{scheme}://{host}:{port}", host.strip("[]"), port


def scheduler_problem(address: str, timeout: float = CONNECT_TIMEOUT_S) -> str | None:
    """Why no Dask scheduler answers at ``address`` (one line), or None when one does: a TCP
    connection first (a refused or unknown address fails at once), then Dask's ``identity`` call,
    bounded by ``timeout`` seconds (a server that is not Dask's never answers it)."""
    address, host, port = parse_address(address)
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        return f"--scheduler {address}: nothing answers there ({exc.strerror or type(exc).__name__})"
    try:
        kind = asyncio.run(asyncio.wait_for(_identity(address), timeout)).get("type")
    except (OSError, TimeoutError, ValueError, TypeError, AttributeError) as exc:
        return f"--scheduler {address}: no Dask scheduler answered there in {timeout:g} s ({type(exc).__name__})"
    if kind != "Scheduler":
        return f"--scheduler {address}: a Dask {kind} answers there, not a scheduler"
    return None


async def _identity(address: str) -> dict:
    """The ``identity`` a Dask server at ``address`` gives (its type, id, workers)."""
    from distributed.core import rpc

    async with rpc(address) as server:
        return await server.identity()


def check_scheduler(parser, args) -> None:
    """Check ``args.scheduler`` and ``args.workers`` right after parsing (``parser.error``: one line,
    exit 2, before any work): 'local' or the address of a Dask scheduler that answers, Dask
    installed, and no ``--workers`` with an address (that cluster has its own). Normalises an address
    to ``scheme://host:port``; sets ``args.workers`` (default: the cores available), None with an
    address."""
    if args.scheduler is not None:
        if args.scheduler != "local":
            try:
                args.scheduler = parse_address(args.scheduler)[0]
            except ValueError as exc:
                parser.error(str(exc))
            if args.workers is not None:
                parser.error("--workers sets the processes of this machine (alone or with --scheduler local); "
                             f"the cluster at --scheduler {args.scheduler} has its own workers")
        if importlib.util.find_spec("distributed") is None:
            parser.error("--scheduler needs Dask, which is not installed (pip install 'rvf[dask]')")
        problem = None if args.scheduler == "local" else scheduler_problem(args.scheduler)
        if problem:
            parser.error(problem)
    if args.workers is None and args.scheduler in (None, "local"):
        args.workers = available_cores()


def call(fn, kwargs: dict):
    """``fn(**kwargs)``: what a Dask worker runs (one positional pair, so no job argument can clash
    with ``Client.submit``'s own keywords)."""
    return fn(**kwargs)


class JobPool:
    """Where jobs run, as a context manager: this process (``workers == 1``, no scheduler), a local
    ``worker_pool``, or a Dask client of a ``LocalCluster`` ("local") or of a scheduler's address.

    ``client`` is the Dask client (None without Dask): a command that talks to its jobs while they
    run (the MuJoCo sweep's checkpoints) makes its Dask objects with it; with a client, the jobs may
    run on other machines and do not share this process's files.
    """

    def __init__(self, workers: int | None = 1, scheduler: str | None = None, start: str | None = None):
        self.workers, self.scheduler, self.start = int(workers or 1), scheduler, start
        self.client = self._cluster = self._pool = None

    def __enter__(self):
        if self.scheduler is None:
            if self.workers > 1:
                self._pool = worker_pool(self.workers, self.start)
            return self
        from distributed import Client, LocalCluster

        if self.scheduler == "local":
            self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                         host="127.0.0.1", dashboard_address="127.0.0.1:0")   # a free port
            self.client = Client(self._cluster, set_as_default=False)
        else:
            self.client = Client(self.scheduler, timeout=f"{3 * CONNECT_TIMEOUT_S:g}s", set_as_default=False)
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=exc[0] is None, cancel_futures=True)
        if self.client is not None:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()
        return False

    def run(self, fn, jobs, on_result=None, waiting=None, every: float = 2.0) -> list:
        """``fn(**job)`` for every job (plain keyword dicts; ``fn`` an importable library function);
        returns the results in the order of ``jobs``. Jobs start in that order (Dask: by priority).
        ``on_result(i, result)`` is called in this process as each job finishes; ``waiting()`` right
        after the jobs are submitted and again at least every ``every`` seconds while they run (not
        when they run in this process). A job's exception is raised here."""
        jobs = [dict(j) for j in jobs]
        results = [None] * len(jobs)
        on_result = on_result or (lambda i, r: None)
        if self._pool is None and self.client is None:
            for i, job in enumerate(jobs):
                results[i] = fn(**job)
                on_result(i, results[i])
            return results
        if self.client is not None:
            from dask.base import tokenize

            executor = self.client.get_executor(pure=True)      # concurrent.futures' interface to Dask
            futures = {executor.submit(call, fn, job, key=f"{fn.__name__}-{tokenize(fn, job)}",
                                       priority=len(jobs) - i): i for i, job in enumerate(jobs)}
        else:
            futures = {self._pool.submit(fn, **job): i for i, job in enumerate(jobs)}
        pending = set(futures)
        while pending:
            if waiting is not None:
                waiting()
            finished, pending = cf.wait(pending, timeout=every, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                results[futures[fut]] = fut.result()
                on_result(futures[fut], results[futures[fut]])
        return results


def run_jobs(fn, jobs, *, workers: int = 1, scheduler: str | None = None, start: str | None = None,
             on_result=None, waiting=None, every: float = 2.0) -> list:
    """``JobPool(workers, scheduler, start).run(fn, jobs, ...)``: the jobs' results in their order."""
    with JobPool(workers, scheduler, start) as pool:
        return pool.run(fn, jobs, on_result=on_result, waiting=waiting, every=every)
