"""Timings for the theory package, measured in one run (not part of the test suite).

* wall time of ``python -m theory.verify`` with its defaults, as a ratio of the 30 s budget;
* the batched exact operator against a Python loop over instances (vectorisation over instances);
* Monte Carlo operator throughput (steps per second).

    python -m benchmarks.bench_theory
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from rvf_tabular.toolkit.cli import OneLineParser
from theory.markov import random_ergodic_chains
from theory.operator import rtd_operator


def _best_of(fn, repeats=3):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    OneLineParser(prog="python -m benchmarks.bench_theory", description=__doc__.split("\n\n")[0]).parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "theory.verify", "--out", tmp], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
    print(f"python -m theory.verify (defaults): {wall:.1f} s wall = {wall / 30:.2f} x the 30 s budget "
          f"({os.cpu_count()} cpus)")

    rng = np.random.default_rng(0)
    B, n = 200, 5
    P = random_ergodic_chains(B, n, rng)
    r = rng.uniform(1, 1.25, (B, n))
    for C in (0.0, 0.33, 0.77):
        beta = rng.uniform(max(C, 0.05), 1, (B, n))
        t_batch = _best_of(lambda: rtd_operator(P, r, beta, 0.5, C, validate=False))
        t_loop = _best_of(lambda: [rtd_operator(P[i], r[i], beta[i], 0.5, C, validate=False)
                                   for i in range(B)])
        print(f"exact operator, {B} chains x {n} states, C={C}: batched {1e3 * t_batch:.1f} ms, "
              f"loop {1e3 * t_loop:.1f} ms, loop/batched = {t_loop / t_batch:.1f}")
    beta = rng.uniform(0.3, 1, n)
    t_mc = _best_of(lambda: rtd_operator(P[0], r[0], beta, 0.5, 0.2, "monte_carlo", seed=1,
                                         n_steps=200_000), repeats=1)
    print(f"Monte Carlo operator: 200000 steps in {t_mc:.2f} s = {200_000 / t_mc:.0f} steps/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
