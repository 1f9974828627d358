"""How far rvf is from the compiled limit: every learner of the random-walk sweep, the suite and
ptd_figure against a compiled scalar loop (numba) of the same arithmetic, on the same data.

The work (``--work``, default all three):

* ``random_walk``: ``experiments.random_walk`` at its defaults (its protocol,
  ``rvf_tabular.toolkit.random_walk``): 100 runs x 21 alphas x 8 lambdas = 16,800 learner rows, 10
  episodes each, for lambda_return, true_online_td_lambda and td_lambda; rvf's side is one call of
  ``learners.run`` on the whole grid, as the experiment makes it; the loops of
  ``benchmarks.limit_loops``. The weights after every episode agree bit for bit on every row that rvf
  did not mark diverged (the same floating-point operations in the same order, no divergence rule).
* ``suite``: each task of ``experiments.suite``'s defaults and each of its methods at the setting the
  suite's search chose (``benchmarks/limit_settings.json``, ``benchmarks.limit_settings``), on its 25
  evaluation seeds, rvf as ``toolkit.jobs.suite_job`` calls it (``run_task``);
* ``ptd_figure``: ``experiments.ptd_figure``'s work at its defaults (the Y-chain and the elevator at
  lengths 5 to 25, 25 seeds; the paper-rate methods in one batch over the lengths, the searched ones
  at their chosen settings), rvf as ``toolkit.jobs.ptd_figure_job`` calls it.

For those two the loops are ``benchmarks.limit_loops_linear``, ``_rtd`` and ``_gru``; what is compared
is the weights after every episode (and RTD's omega), the GRU's error curve, on the rows rvf did not
mark diverged: bit for bit where they are equal, else within the learner's tolerance on the largest
difference relative to ``max(1, max |rvf's value|)`` (``TOLERANCE``; rvf's dot products go through
``np.einsum``, which sums in its own order, and its ``exp`` / ``tanh`` / ``pinv`` are NumPy's). Each
loop is timed after a warm-up compile, without the layout of its inputs (``sampling.episodes_of``).

numba is not a dependency of the library: ``python -m pip install -e ".[bench]"``, then

    python -m benchmarks.bench_limit [--work random_walk,suite,ptd_figure] [--learners td0,rtd,...]
                                     [--runs 100] [--seeds 25] [--json PATH]
"""
from __future__ import annotations

import os
import platform
import sys
import time
from types import SimpleNamespace

import numpy as np

from rvf_tabular.core.errors import divergence_bound
from rvf_tabular.learners import run
from rvf_tabular.learners.inputs import one_hot_columns
from rvf_tabular.processes.envs import random_walk
from rvf_tabular.toolkit import random_walk as protocol
from rvf_tabular.toolkit.cli import OneLineParser, int_in, name_list
from rvf_tabular.toolkit.output import write_json_atomic

from . import limit_settings, limit_work
from .end_to_end import load_average

WORKS = ("random_walk", "suite", "ptd_figure")
RANDOM_WALK_LEARNERS = ("lambda_return", "true_online_td_lambda", "td_lambda")
LEARNERS = RANDOM_WALK_LEARNERS + ("td0", "ptd", "etd", "td_lambda_sd", "lstd_lambda", "rtd", "ortd", "gru")
#: the largest difference allowed where the order of operations differs, relative to max(1, max |rvf|).
#: The linear learners: the dot products' summation order (``np.einsum``) and LSTD's pseudo-inverse
#: (NumPy's SVD against LAPACK's through numba). RTD with a learned beta: NumPy's ``exp`` (SIMD) and the C
#: library's differ in the last bit on about 5% of inputs, and where beta = sigmoid(omega . x) nears 1,
#: ``1 - beta`` cancels and omega's step sizes (up to 10) carry that into omega, which then stops moving
#: (beta is 1 to the last bit): the largest seen, 1.2e-6 on an omega of 110. The GRU: all of these
#: (``tanh`` differs on about 28% of inputs) carried through its training.
TOLERANCE = dict(dict.fromkeys(LEARNERS, 1e-9), rtd=1e-7, gru=1e-8)


def parse_args(argv=None):
    p = OneLineParser(prog="python -m benchmarks.bench_limit", description=__doc__.split("\n\n")[0],
                      epilog="Needs numba (the bench extra). Prints one table; --json writes it too. Exit status 1 "
                             "when a pair disagrees beyond its tolerance, 2 for a bad argument.")
    p.add_argument("--work", type=name_list(WORKS, what="work"), default=list(WORKS),
                   help=f"comma-separated work to time (default {','.join(WORKS)})")
    p.add_argument("--learners", type=name_list(LEARNERS, what="learners"), default=list(LEARNERS),
                   help=f"comma-separated learners to time (default all: {','.join(LEARNERS)}); a method "
                        "spec counts as its learner (etd:interest=fixed is etd)")
    p.add_argument("--runs", type=int_in(1, 10_000), default=protocol.DEFAULT_RUNS,
                   help=f"random walk: runs per (lambda, alpha) (default {protocol.DEFAULT_RUNS}, the experiment's)")
    p.add_argument("--seed", type=int_in(0, 2**31), default=0,
                   help="random walk: integer seed of the episodes (default 0)")
    p.add_argument("--seeds", type=int_in(1, 10_000), default=None,
                   help="suite and ptd_figure: evaluation seeds (default the experiments', 25)")
    p.add_argument("--repeat", type=int_in(1, 100), default=1,
                   help="time each side this many times and keep the fastest, as timeit does (default 1)")
    p.add_argument("--json", type=str, default=None, metavar="PATH", help="also write the table as JSON to PATH")
    return p.parse_args(argv)


def fastest(timed, repeat: int):
    """``(seconds, result)``: the fastest of ``repeat`` calls of ``timed()`` (which returns ``(seconds,
    result)``; the results are the same each time), the least disturbed by other work."""
    runs = [timed() for _ in range(repeat)]
    return min(t for t, _ in runs), runs[-1][1]


def cpu() -> str:
    """The CPU model and the cores."""
    name = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            name = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), name)
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"


def machine(numba_version: str) -> str:
    """CPU model, cores, Python, NumPy and numba versions, and the load average."""
    return (f"{cpu()}, Python {platform.python_version()}, NumPy {np.__version__}, numba {numba_version}, "
            f"load average {load_average()}")


# ---- the random-walk sweep ------------------------------------------------------------------------------------
def loop_inputs(ep, cols, runs):
    """The compiled loops' arrays: the episodes' weight columns and the rows' streams, time last."""
    st = ep.as_streams()
    length = st.valid.sum(axis=1)
    episodes = (cols[ep.states], ep.rewards, ep.discounts, ep.lengths)
    streams = (cols[st.states], cols[st.next_states], st.rewards, st.discounts, st.starts, st.last, length)
    return episodes, streams, length


def random_walk_compiled(name, loops, episodes, streams, grid, F):
    """``(seconds, W)`` of learner ``name``'s compiled loop on the grid."""
    run_rows, alpha, lam = grid["rows"], grid["alpha"], grid["lam"]
    t0 = time.perf_counter()
    if name == "lambda_return":
        W = loops.lambda_return_loop(*episodes, run_rows, alpha, lam, F)
    else:
        loop = loops.true_online_loop if name == "true_online_td_lambda" else loops.td_lambda_loop
        W = loop(*streams, run_rows, alpha, 1.0 * lam, F)   # decay = gamma lambda, gamma = 1
    return time.perf_counter() - t0, W


def random_walk_rows(a, loops) -> list[dict]:
    """One table row per random-walk learner asked for."""
    names = [n for n in a.learners if n in RANDOM_WALK_LEARNERS]
    if not names:
        return []
    mdp = random_walk(protocol.N_STATES)
    phi = mdp.one_hot_features()
    ep = protocol.sample(a.runs, protocol.DEFAULT_EPISODES, a.seed)
    grid = protocol.grid_rows(protocol.DEFAULT_LAMBDAS, protocol.alpha_grid(), a.runs)
    episodes, streams, length = loop_inputs(ep, one_hot_columns(phi), a.runs)
    B, transitions = grid["rows"].size, int(length[grid["rows"]].sum())
    loops.rw.warm_up()
    rows = []
    def timed_rvf(name):
        with divergence_bound(protocol.bound(mdp.gamma)):
            t0 = time.perf_counter()
            out = run(name, ep, phi, gamma=mdp.gamma, on_divergence="mark", **grid)
        return time.perf_counter() - t0, out
    for name in names:
        t_rvf, out = fastest(lambda: timed_rvf(name), a.repeat)
        t_c, W = fastest(lambda: random_walk_compiled(name, loops.rw, episodes, streams, grid, phi.shape[1]), a.repeat)
        rows.append(_row(name, "random_walk", B, transitions, t_rvf, t_c,
                         *_agreement([(out.weights,)], [(W,)], [out.diverged_at], TOLERANCE[name])))
    return rows


# ---- the suite and ptd_figure ---------------------------------------------------------------------------------
def _agreement(rvf_sets, compiled_sets, diverged, tol) -> tuple[str, bool]:
    """``(text, ok)``: how many items agree bit for bit, and the largest relative difference of the
    others against ``tol``, over the rows not diverged of every item."""
    exact, worst, kept, lost = 0, 0.0, 0, 0
    for ra, ca, div in zip(rvf_sets, compiled_sets, diverged):
        ok = div < 0
        kept, lost = kept + int(ok.sum()), lost + int((~ok).sum())
        same = True
        for a, b in zip(ra, ca):
            a, b = a[ok], b[ok]
            same &= np.array_equal(a.view(np.int64), b.view(np.int64))
            if a.size:
                worst = max(worst, float(np.nanmax(np.abs(a - b))) / max(1.0, float(np.nanmax(np.abs(a)))))
        exact += same
    rows = f"{kept:,} rows ({lost:,} diverged)"
    n = len(rvf_sets)
    if exact == n:
        return f"bit for bit, {rows}", True
    good = worst <= tol
    part = f"bit for bit on {exact} of {n} tasks, else " if exact else ""
    return f"{part}{'within' if good else 'BEYOND'} {tol:g} (largest relative difference {worst:.1e}), {rows}", good


def case_rows(cases, loops, repeat: int = 1) -> list[dict]:
    """One table row per (method spec, work): rvf's calls and the compiled loops over its cases."""
    by_spec: dict = {}
    for c in cases:
        by_spec.setdefault((c.spec, c.work), []).append(c)
    rows = []
    for (spec, work), cs in by_spec.items():
        t_rvf = t_c = 0.0
        rs, ks, divs = [], [], []
        for c in cs:
            t, res = fastest(lambda: limit_work.run_rvf(c), repeat)
            t_rvf += t
            for item, (out, err) in zip(c.items, res):
                t, arrays = fastest(lambda: limit_work.compiled(loops, c, item), repeat)
                t_c += t
                rs.append(limit_work.rvf_arrays(c, out, err))
                ks.append(arrays)
                divs.append(out.diverged_at)
        name = cs[0].learner
        rows.append(_row(spec, work, sum(c.rows for c in cs), sum(c.transitions for c in cs), t_rvf, t_c,
                         *_agreement(rs, ks, divs, TOLERANCE[name])))
    return rows


def _row(learner, work, B, transitions, t_rvf, t_c, equality, ok) -> dict:
    return dict(learner=learner, work=work, rows=B, transitions=transitions, rvf_s=t_rvf, compiled_s=t_c,
                ratio=t_rvf / t_c if t_c > 0 else float("inf"), equality=equality, ok=ok)


def _together(rows, work) -> dict:
    tr, tc = sum(r["rvf_s"] for r in rows), sum(r["compiled_s"] for r in rows)
    return dict(learner="together", work=work, rows=sum(r["rows"] for r in rows),
                transitions=sum(r["transitions"] for r in rows), rvf_s=tr, compiled_s=tc, ratio=tr / tc,
                equality="", ok=True)


def table(rows, where_short) -> str:
    lines = ["| learner | work | rows | transitions | rvf s | compiled s | ratio | machine | equality |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['learner']} | {r['work']} | {r['rows']:,} | {r['transitions']:,} | {r['rvf_s']:.2f} | "
                     f"{r['compiled_s']:.3f} | {r['ratio']:.1f}x | {where_short} | {r['equality']} |")
    return "\n".join(lines)


def _load_loops():
    from . import limit_loops, limit_loops_gru, limit_loops_linear, limit_loops_rtd   # numba: the bench extra
    return SimpleNamespace(rw=limit_loops, linear=limit_loops_linear, rtd=limit_loops_rtd, gru=limit_loops_gru)


def main(argv=None) -> int:
    a = parse_args(argv)
    try:
        loops = _load_loops()
        import numba
    except ImportError as exc:
        print(f"python -m benchmarks.bench_limit: error: needs numba ({exc}); "
              "python -m pip install -e \".[bench]\"", file=sys.stderr)
        return 1
    rows = []
    if "random_walk" in a.work:
        rw = random_walk_rows(a, loops)
        rows += rw + ([_together(rw, "random_walk")] if len(rw) > 1 else [])
    settings = limit_settings.load()
    makers = dict(suite=limit_work.suite_cases, ptd_figure=limit_work.ptd_figure_cases)
    for work in ("suite", "ptd_figure"):
        if work in a.work:
            cases = [c for c in makers[work](settings, a.seeds) if c.learner in a.learners]
            if cases:
                for m in (loops.linear, loops.rtd, loops.gru):
                    m.warm_up()
                part = case_rows(cases, loops, a.repeat)
                rows += part + ([_together(part, work)] if len(part) > 1 else [])
    where = machine(numba.__version__)
    print(f"rvf against a compiled loop of the same arithmetic (numba); machine: {where}")
    print(table(rows, cpu()))
    if a.json:
        command = " ".join(["python -m benchmarks.bench_limit", *(sys.argv[1:] if argv is None else argv)])
        write_json_atomic(a.json, dict(command=command, machine=where, rows=rows))
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
