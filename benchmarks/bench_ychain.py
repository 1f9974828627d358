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

from rvf_tabular.core.errors import divergence_bound, value_bound
from rvf_tabular.learners import method, run
from rvf_tabular.processes.envs import Y_CHAIN_ALIASED, y_chain
from rvf_tabular.processes.sampling import as_paths, path_from_start, sample_episodes, seed_streams
from rvf_tabular.toolkit.cli import OneLineParser, positive_int

METHODS = ("td0", "td_lambda", "gru", "rtd", "ortd")   # the paper's five, at their Y-chain settings


def time_cli(repeats: int) -> list[float]:
    times = []
    with tempfile.TemporaryDirectory() as out:
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "experiments.ychain", "--out", out], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
    return times


def _run(key, mdp, phi, batch, paths, rows=None):
    """One method on ``batch`` at its Y-chain settings (its ``ychain`` protocol in the registry)."""
    hp = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in method(key).protocol("ychain").given.items()}
    with divergence_bound(value_bound(1.0, mdp.gamma)):
        return run(key, batch, phi, mdp=mdp, probe=paths, rows=rows, on_divergence="mark", **hp)


def _estimates(key, out, phi):
    """The estimates on the aliased states: V^beta / the GRU's along the paths, or V of the observation."""
    if method(key).learner.predicts == "paths":
        return out.extras["probe_predictions"][:, :, :, -1]
    return (out.weights @ phi.T)[:, :, list(Y_CHAIN_ALIASED)]


def time_batched_vs_one_by_one(seeds=20, episodes=500):
    mdp = y_chain()
    phi = mdp.one_hot_features()
    batch = sample_episodes(mdp, seed_streams(0, seeds), episodes)
    paths = as_paths([path_from_start(mdp, s) for s in Y_CHAIN_ALIASED], mdp.n_states)
    rows = []
    for key in METHODS:
        t0 = time.perf_counter()
        full = _run(key, mdp, phi, batch, paths)
        t_batch = time.perf_counter() - t0
        t0 = time.perf_counter()
        singles = [_run(key, mdp, phi, batch, paths, rows=np.array([i])) for i in range(seeds)]
        t_single = time.perf_counter() - t0
        est_full = _estimates(key, full, phi)
        est_single = np.concatenate([_estimates(key, o, phi) for o in singles])
        np.testing.assert_allclose(est_full, est_single, rtol=1e-10, atol=1e-12)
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
