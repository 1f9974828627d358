"""Speed of the CartPole experiment: vectorised Monte Carlo vs one gymnasium env at a time, and the
wall time of the default experiment.

1. Monte Carlo ground truth. The same workload (on-policy states x rollouts, horizon from gamma)
   is valued twice: by ``monte_carlo_values`` (all rollouts in lock-step in gymnasium's
   ``CartPoleVectorEnv``) and by a Python loop stepping ``gymnasium.make("CartPole-v1")`` one env at
   a time. Prints both times and their ratio (goal: >= 50x), and the ratio extrapolated to the
   default ground truth (2000 states x 1000 rollouts) from the single env's time per rollout.
2. ``python -m experiments.cartpole`` with its defaults (the paper's setup: network features, the
   paper's grids searched on 40 separate samples, then 40 samples), timed end to end in a subprocess
   (goal: under 2 minutes on an unshared 2-core machine).
3. With ``--po``: ``python -m experiments.cartpole_po`` with its defaults (five observation cases, each
   searched and evaluated), timed the same way (goal: under 6 minutes).

    python -m benchmarks.bench_cartpole [--states 50 --rollouts 100] [--skip-experiment] [--po]
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from rvf_tabular.toolkit.cli import OneLineParser, positive_int
from rvf_tabular.linear.cartpole import (GAMMA, NO_TIME_LIMIT, LinearPolicy, mc_horizon, monte_carlo_values,
                                         sample_on_policy_states)


def single_env_values(policy, states, rollouts, gamma, horizon, rng):
    """Monte Carlo values with one ``gymnasium.make("CartPole-v1")`` env, one step at a time."""
    env = gym.make("CartPole-v1", max_episode_steps=NO_TIME_LIMIT)
    env.reset(seed=0)
    values, se, steps = np.zeros(len(states)), np.zeros(len(states)), 0
    gains, eps = np.asarray(policy.gains), policy.epsilon
    for i, s0 in enumerate(states):
        returns = np.zeros(rollouts)
        for k in range(rollouts):
            env.reset()
            env.unwrapped.state = s0.copy()
            s, G, disc = s0, 0.0, 1.0
            for _ in range(horizon):
                u = rng.random()
                a = int(u >= 0.5 * eps) if u < eps else int(gains @ s > 0.0)
                _, r, terminated, _, _ = env.step(a)
                G += disc * r
                disc *= gamma
                steps += 1
                s = env.unwrapped.state
                if terminated:
                    break
            returns[k] = G
        values[i], se[i] = returns.mean(), returns.std(ddof=1) / np.sqrt(rollouts)
    env.close()
    return values, se, steps


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m benchmarks.bench_cartpole", description=__doc__)
    p.add_argument("--states", type=positive_int, default=50, help="states in the shared Monte Carlo workload")
    p.add_argument("--rollouts", type=positive_int, default=100, help="rollouts per state in the shared workload")
    p.add_argument("--skip-experiment", action="store_true",
                   help="only the Monte Carlo comparison (part 1): no experiment is timed, so not with --po")
    p.add_argument("--po", action="store_true", help="also time the partial-observability experiment (part 3)")
    a = p.parse_args(argv)
    if a.rollouts < 2:
        p.error(f"--rollouts must be at least 2 (standard errors), got {a.rollouts}")
    if a.skip_experiment and a.po:
        p.error("--skip-experiment runs only the Monte Carlo comparison and --po times an experiment: "
                "give at most one of them")
    pol, gamma = LinearPolicy(), GAMMA
    H = mc_horizon(gamma, 1e-4)
    states = sample_on_policy_states(pol, np.random.default_rng(0), a.states, window=1).states
    print(f"cpus: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f}")
    print(f"Monte Carlo workload: {a.states} on-policy states x {a.rollouts} rollouts, gamma {gamma}, horizon {H}")

    t = time.perf_counter()
    ref, ref_se, steps = single_env_values(pol, states, a.rollouts, gamma, H, np.random.default_rng(1))
    t_single = time.perf_counter() - t
    t = time.perf_counter()
    vec = monte_carlo_values(pol, states, a.rollouts, gamma, np.random.default_rng(2))
    t_vec = time.perf_counter() - t
    n = a.states * a.rollouts
    print(f"  one gymnasium env at a time: {t_single:8.3f} s  ({steps} steps, {steps / t_single:,.0f} steps/s)")
    print(f"  vectorised (CartPoleVectorEnv): {t_vec:5.3f} s")
    print(f"  speed-up on the same workload: {t_single / t_vec:.0f}x")
    z = (vec.values - ref) / np.sqrt(vec.stderr**2 + ref_se**2 + 1e-300)
    print(f"  agreement: mean |difference| {np.mean(np.abs(vec.values - ref)):.3f}, "
          f"max |z| {np.max(np.abs(z)):.1f} (both are noisy estimates of the same values)")

    big_states = sample_on_policy_states(pol, np.random.default_rng(3), 2000, window=1).states
    t = time.perf_counter()
    monte_carlo_values(pol, big_states, 1000, gamma, np.random.default_rng(4))
    t_big = time.perf_counter() - t
    est_single = t_single / n * 2000 * 1000
    print(f"default ground truth, 2000 states x 1000 rollouts: vectorised {t_big:.1f} s; one env at a time "
          f"would take about {est_single / 3600:.1f} h ({t_single / n * 1e3:.2f} ms per rollout): "
          f"{est_single / t_big:.0f}x")

    runs = [] if a.skip_experiment else [("experiments.cartpole", 120)]
    runs += [("experiments.cartpole_po", 360)] if a.po else []
    for module, goal in runs:
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", module, "--out", tmp],
                                  capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
            wall = time.perf_counter() - t
            if proc.returncode != 0:
                print(proc.stderr, file=sys.stderr)
                return 1
            r = json.loads((Path(tmp) / "results.json").read_text())
        print(f"default experiment (python -m {module}): {wall:.1f} s wall "
              f"(ground truth {r['ground_truth']['seconds']:.1f} s); goal < {goal} s; "
              f"load average now {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
