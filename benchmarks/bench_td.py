"""Throughput of the Sutton & Barto Figure 12.6 sweep: vectorised TD(lambda) against the textbook's loop.

The sweep: online TD(lambda) with accumulating traces on the 19-state random walk, 8 lambdas x 11
alphas (0, 0.1, ..., 1) x 100 runs x 10 episodes, every (lambda, alpha) on the same 100 runs'
episodes (common random numbers).

* vectorised: the whole sweep, 8800 learner rows, as one call of ``rvf_tabular.learners.td.td_lambda`` with
  per-row ``alpha`` and ``lam`` and ``rows=`` pointing every row at its run's episodes; one-hot
  features take the index-based path (the same floats as the feature-vector step): rows that share
  a run and a lambda share one trace (``td.trace_groups``; the trace does not depend on alpha), and a
  step touches only the runs whose stream has not ended.
* textbook: the book's own style, one run at a time, a Python loop per transition over NumPy arrays
  of values and traces (``loop_td_lambda``). It costs the same per transition whatever the run, so
  its throughput is measured on the first ``--baseline-runs`` runs of every (lambda, alpha) (the full
  sweep would take about a minute); both give the same values there (checked).

The two measurements alternate for ``--rounds`` rounds (a load change on a shared machine then hits
both alike) and the median of the per-round ratios is reported with every round's. Prints
transitions/s of both and their ratio, in one run on this machine:

    python -m benchmarks.bench_td
"""
from __future__ import annotations

import sys
import time

import numpy as np

from rvf_tabular.toolkit.cli import OneLineParser, positive_int
from rvf_tabular.processes.envs import random_walk
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from rvf_tabular.learners import run

LAMBDAS = (0.0, 0.4, 0.8, 0.9, 0.95, 0.975, 0.99, 1.0)
ALPHAS = np.linspace(0.0, 1.0, 11)


def loop_td_lambda(states, rewards, discounts, lengths, n_states, alpha, lam, gamma):
    """One run, textbook style: accumulating TD(lambda) on a value table, a Python loop per transition.

    ``states (E, T + 1)``, ``rewards``/``discounts (E, T)``, ``lengths (E,)`` of one run. Returns the
    values after each episode ``(E, n_states)``.
    """
    v = np.zeros(n_states + 1)
    out = np.empty((len(lengths), n_states))
    for e in range(len(lengths)):
        z = np.zeros(n_states + 1)
        for t in range(int(lengths[e])):
            s, s1 = states[e, t], states[e, t + 1]
            delta = rewards[e, t] + discounts[e, t] * v[s1] - v[s]
            z *= gamma * lam
            z[s] += 1.0
            v += alpha * delta * z
            v[n_states] = 0.0
        out[e] = v[:n_states]
    return out


def parse_args(argv=None):
    p = OneLineParser(prog="python -m benchmarks.bench_td", description=__doc__.split("\n\n")[0],
                      epilog="Prints transitions/s of both and the ratio.")
    p.add_argument("--runs", type=positive_int, default=100, help="runs per (lambda, alpha) (default 100)")
    p.add_argument("--episodes", type=positive_int, default=10, help="episodes per run (default 10)")
    p.add_argument("--baseline-runs", type=positive_int, default=3,
                   help="runs per (lambda, alpha) timed for the textbook loop (default 3)")
    p.add_argument("--rounds", type=positive_int, default=5,
                   help="alternating rounds of both measurements; the median ratio is reported (default 5)")
    p.add_argument("--seed", type=int, default=0, help="integer seed (default 0)")
    return p.parse_args(argv)


def time_vectorised(ep, phi, alpha_rows, lam_rows, rows, gamma):
    """One call of the whole sweep; returns (seconds, LearnerOutput)."""
    t0 = time.perf_counter()
    out = run("td_lambda", ep, phi, alpha=alpha_rows, lam=lam_rows, gamma=gamma, rows=rows, on_divergence="mark")
    return time.perf_counter() - t0, out


def time_loop(ep, grid, nb, per_run, n_states, check=None):
    """The textbook loop on the first ``nb`` runs of every setting; returns (seconds, transitions).
    ``check = (out, bounded, runs)`` compares its values with the vectorised sweep's."""
    n_loop, t_loop = 0, 0.0
    with np.errstate(over="ignore", invalid="ignore"):    # large step sizes overflow, as in the sweep
        for g, (lam, alpha) in enumerate(grid):
            for run in range(nb):
                t0 = time.perf_counter()
                v = loop_td_lambda(ep.states[run], ep.rewards[run], ep.discounts[run], ep.lengths[run], n_states,
                                   alpha, lam, 1.0)
                t_loop += time.perf_counter() - t0
                n_loop += int(per_run[run])
                if check is not None:
                    out, bounded, runs = check
                    i = g * runs + run
                    if bounded[i]:  # a run that blows up amplifies the rounding of the loop's other operation order
                        np.testing.assert_allclose(v, out.weights[i, 1:], rtol=1e-9, atol=1e-9)
    return t_loop, n_loop


def main(argv=None) -> int:
    a = parse_args(argv)
    mdp = random_walk(19)
    phi = mdp.one_hot_features()
    ep = sample_episodes(mdp, seed_streams(a.seed, a.runs), a.episodes)
    grid = [(lam, alpha) for lam in LAMBDAS for alpha in ALPHAS]
    lam_rows = np.repeat([g[0] for g in grid], a.runs)
    alpha_rows = np.repeat([g[1] for g in grid], a.runs)
    rows = np.tile(np.arange(a.runs), len(grid))
    per_run = ep.lengths.sum(axis=1)
    n_vec = int(per_run.sum()) * len(grid)
    nb = min(a.baseline_runs, a.runs)

    vec_tps, loop_tps = [], []
    for r in range(a.rounds):              # the two sides alternate, so a load change hits both alike
        t_vec, out = time_vectorised(ep, phi, alpha_rows, lam_rows, rows, mdp.gamma)
        if r == 0:
            bounded = (np.abs(out.weights).max(axis=(1, 2)) < 1e3) & (out.diverged_at < 0)
            diverged = int((out.diverged_at >= 0).sum())
        t_loop, n_loop = time_loop(ep, grid, nb, per_run, 19, (out, bounded, a.runs) if r == 0 else None)
        vec_tps.append(n_vec / t_vec)
        loop_tps.append(n_loop / t_loop)
    ratios = np.array(vec_tps) / np.array(loop_tps)
    print(f"S&B Figure 12.6 sweep: TD(lambda), {len(LAMBDAS)} lambdas x {len(ALPHAS)} alphas x {a.runs} runs x "
          f"{a.episodes} episodes, 19-state random walk ({n_vec} transitions; {diverged} "
          f"of {rows.size} runs overflowed and were frozen, {int(bounded.sum())} kept |V| < 1e3)")
    print(f"  vectorised, one batch, index path   median {np.median(vec_tps):12,.0f} transitions/s")
    print(f"  textbook loop, {nb} runs per setting   median {np.median(loop_tps):12,.0f} transitions/s "
          f"({n_loop} transitions)")
    print(f"  throughput ratio, {a.rounds} alternating rounds: median {np.median(ratios):.1f}x "
          f"(rounds: {', '.join(f'{x:.1f}' for x in ratios)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
