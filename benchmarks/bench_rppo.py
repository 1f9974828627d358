"""Speed of R-PPO against PPO on the same task, measured in one run.

Prints the training steps/s of PPO and of R-PPO (end to end through ``ppo.train``: rollouts, the
10 x 32 minibatch updates, logging and per-iteration checkpoints), their ratio R-PPO / PPO (the paper
reports R-PPO 2x slower, i.e. 0.5; our goal is >= 0.8), and the rollout / update split of each.

    python -m benchmarks.bench_rppo [--env Hopper-v4] [--iterations 5] [--backprop-steps 5] [--rounds 2]

The two algorithms alternate (PPO, R-PPO, PPO, R-PPO, ...) for ``--rounds`` rounds and each rate is
the total steps over the total time of its runs, so a load change on the shared machine affects both
sides alike. BLAS runs single-threaded for both (``rvf_tabular.deep.blas``), as in experiments.mujoco.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time

from rvf_tabular.cli import OneLineParser


def train_once(env_id: str, algo: str, iterations: int, backprop_steps: int, seed: int):
    from rvf_tabular.deep.ppo import PPOConfig, train

    cfg = PPOConfig(total_steps=iterations * 2048)
    kw = {} if algo == "ppo" else {"backprop_steps": backprop_steps}
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = train(env_id, cfg, seed, algo=algo, critic_kwargs=kw, run_dir=d, log=None)
        dt = time.perf_counter() - t0
    curve = res["curve"]
    return {"steps": cfg.total_steps, "wall": dt, "rollout": sum(r["rollout_s"] for r in curve),
            "update": sum(r["update_s"] for r in curve)}


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m benchmarks.bench_rppo", description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v4")
    p.add_argument("--iterations", type=int, default=5, help="iterations of 2048 steps per run (default 5)")
    p.add_argument("--backprop-steps", type=int, default=5, help="R-PPO's window N (default 5)")
    p.add_argument("--rounds", type=int, default=2, help="alternating PPO / R-PPO rounds (default 2)")
    args = p.parse_args(argv)
    for name in ("iterations", "backprop_steps", "rounds"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    from rvf_tabular.deep.blas import set_blas_threads
    from rvf_tabular.deep.envs import make_env

    set_blas_threads(1)              # as experiments.mujoco does, for both algorithms
    try:
        make_env(args.env).close()
    except ValueError as e:
        p.error(str(e))
    tot = {a: {"steps": 0, "wall": 0.0, "rollout": 0.0, "update": 0.0} for a in ("ppo", "rppo")}
    for r in range(args.rounds):
        for algo in ("ppo", "rppo"):
            m = train_once(args.env, algo, args.iterations, args.backprop_steps, seed=r)
            for k in m:
                tot[algo][k] += m[k]
            print(f"round {r + 1}/{args.rounds} {algo}: {m['steps'] / m['wall']:.0f} steps/s", file=sys.stderr)
    sps = {}
    for algo, t in tot.items():
        sps[algo] = t["steps"] / t["wall"]
        print(f"{algo.upper():5s} on {args.env}: {sps[algo]:.0f} steps/s over {t['steps']} steps "
              f"(rollout {1e6 * t['rollout'] / t['steps']:.0f} us/step, update {1e6 * t['update'] / t['steps']:.0f} us/step)")
    ratio = sps["rppo"] / sps["ppo"]
    print(f"ratio R-PPO / PPO steps/s: {ratio:.2f}  (N = {args.backprop_steps}; paper: 0.5; goal >= 0.8)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
