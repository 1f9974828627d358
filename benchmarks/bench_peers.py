"""Speed of the lock-step peers' learners against a per-seed Python loop, on the PTD paper's tasks.

PTD on the elevator of length 10 (200 episodes, 23 steps each, 6 features) at the paper's alpha, for
25 seeds and for 25 seeds x 8 step sizes (200 rows): ``peers.ptd`` on all rows at once against the
loop a newcomer would write (one row at a time, one step at a time, NumPy vectors of length 6). Both
run on the same sampled streams and must give the same weights (checked); only the speed differs.
The ratio is measured in one run (it depends on the machine and its load).

    python -m benchmarks.bench_peers
"""
from __future__ import annotations

import time

import numpy as np

from rvf_tabular.toolkit.cli import OneLineParser
from rvf_tabular.learners import run


def ptd(streams, **hyper):
    """PTD through the one step driver (marking diverged rows)."""
    return run("ptd", streams, on_divergence="mark", **hyper)
from rvf_tabular.processes.tasks import ptd_elevator, sample_feature_streams


def loop_ptd(streams, alpha, beta):
    """One row at a time: e = beta x + gamma (1 - beta) e; w += alpha delta e."""
    B, K = streams.shape
    out = np.zeros((B, streams.n_features))
    for b in range(B):
        w, e = np.zeros(streams.n_features), np.zeros(streams.n_features)
        for k in range(K):
            if not streams.valid[b, k]:
                break
            if streams.starts[b, k]:
                e[:] = 0.0
            x, bt = streams.x[b, k], beta[streams.states[b, k]]
            e = bt * x + streams.gamma * (1.0 - bt) * e
            delta = streams.rewards[b, k] + streams.discounts[b, k] * w @ streams.x_next[b, k] - w @ x
            w = w + alpha[b] * delta * e
        out[b] = w
    return out


def timed(fn, repeats=2):
    best, res = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        best = min(best, time.perf_counter() - t0)
    return best, res


def main(argv=None) -> int:
    OneLineParser(prog="python -m benchmarks.bench_peers", description=__doc__.split("\n\n")[0]).parse_args(argv)
    task = ptd_elevator(10)
    base = sample_feature_streams(task, seed=0, seeds=25)
    beta = task.params["beta"]
    for H in (1, 8):
        streams = base.select(np.tile(np.arange(25), H)) if H > 1 else base
        alpha = np.repeat(np.geomspace(0.01, 0.2, H), 25) if H > 1 else np.full(25, 0.1)
        t_vec, out = timed(lambda: ptd(streams, alpha=alpha, beta=beta))
        t_loop, ref = timed(lambda: loop_ptd(streams, alpha, beta), repeats=1)
        np.testing.assert_allclose(out.weights[:, -1], ref, atol=1e-10)
        print(f"PTD elevator n=10, {streams.shape[0]:>3} rows x {streams.shape[1]} steps: lock-step {t_vec:.2f} s, "
              f"per-row loop {t_loop:.2f} s, ratio {t_loop / t_vec:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
