"""Wall time of the default Y-chain experiment and the speed-up of lock-step seeds over one seed at a time.

1. The whole default command ``python -m experiments.ychain`` (five methods, 20 seeds, 500 episodes,
   results.json + PNG), as a fresh process, ``--repeats`` times (the machine is shared: the minimum
   is the least disturbed run, the median what to expect).
2. For each method, the learner on all 20 seeds in one batch against the same learner called once per
   seed (``Episodes.select``, the GRU with the same initialisation stream), on the same episodes; the
   results must agree (checked), only the time differs.

    python -m benchmarks.bench_ychain [--repeats 3]
"""
from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from experiments import ychain
from rvf_tabular.processes.envs import y_chain
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from rvf_tabular.toolkit.cli import OneLineParser, positive_int


def time_cli(repeats: int) -> list[float]:
    times = []
    with tempfile.TemporaryDirectory() as out:
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "experiments.ychain", "--out", out], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
    return times


def time_batched_vs_one_by_one(seeds=20, episodes=500):
    mdp = y_chain()
    phi = mdp.one_hot_features()
    batch = sample_episodes(mdp, seed_streams(0, seeds), episodes)
    hps = ychain.hyper_parameters(ychain.parse_args([]))
    rows = []
    for key in ychain.ALL_METHODS:
        t0 = time.perf_counter()
        full = ychain.run_learner(key, hps[key], mdp, batch, phi)
        t_batch = time.perf_counter() - t0
        t0 = time.perf_counter()
        singles = [ychain.run_learner(key, hps[key], mdp, batch.select(i), phi, init_rows=np.array([i]))
                   for i in range(seeds)]
        t_single = time.perf_counter() - t0
        err_full = ychain.aliased_errors(key, full, mdp, phi)
        err_single = np.concatenate([ychain.aliased_errors(key, o, mdp, phi) for o in singles])
        np.testing.assert_allclose(err_full, err_single, rtol=1e-10, atol=1e-12)
        rows.append((key, t_batch, t_single))
    return rows


def main(argv=None):
    p = OneLineParser(prog="python -m benchmarks.bench_ychain", description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=positive_int, default=3, help="runs of the whole CLI, >= 1 (default 3)")
    args = p.parse_args(argv)
    times = time_cli(args.repeats)
    print(f"python -m experiments.ychain (defaults: 5 methods, 20 seeds, 500 episodes, JSON + PNG): "
          f"min {min(times):.2f} s, median {statistics.median(times):.2f} s over {len(times)} runs "
          f"[{', '.join(f'{t:.2f}' for t in times)}]; target < 20 s")
    rows = time_batched_vs_one_by_one()
    print(f"{'method':<10} {'20 seeds batched':>17} {'one seed at a time':>19} {'speed-up':>9}")
    for key, tb, ts in rows:
        print(f"{key:<10} {tb:>15.3f} s {ts:>17.3f} s {ts / tb:>8.1f}x")
    tb, ts = sum(r[1] for r in rows), sum(r[2] for r in rows)
    print(f"{'all':<10} {tb:>15.3f} s {ts:>17.3f} s {ts / tb:>8.1f}x")


if __name__ == "__main__":
    main()
