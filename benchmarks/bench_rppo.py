"""Speed of R-PPO against PPO on the same task, measured in one run.

Prints the training steps/s of PPO and of R-PPO (end to end through ``algos.train``: rollouts, the
10 x 32 minibatch updates, logging and per-iteration checkpoints), their ratio R-PPO / PPO (the paper
reports R-PPO 2x slower, i.e. 0.5; our goal is >= 0.8), and the rollout / update split of each.

    python -m benchmarks.bench_rppo [--env Hopper-v4] [--iterations 5] [--backprop-steps 5] [--rounds 2]

The two algorithms alternate (PPO, R-PPO, PPO, R-PPO, ...) for ``--rounds`` rounds and each rate is
the total steps over the total time of its runs, so a load change on the shared machine affects both
sides alike. BLAS runs single-threaded for both (``rvf_tabular.deep.blas``), as in experiments.mujoco.

It then times the floor of R-PPO's extra work: the matrix products its update adds to PPO's (V over
the N-1 earlier steps of each window and beta over all N, forward and backward, at the shapes of
the run), with random arrays of those shapes, and sets them against the time per step that a ratio
of 0.8 leaves for them.
"""
from __future__ import annotations

import sys
import tempfile
import time

from rvf_tabular.toolkit.cli import OneLineParser


def train_once(env_id: str, algo: str, iterations: int, backprop_steps: int, seed: int):
    from rvf_tabular.deep.algos import train
    from rvf_tabular.deep.ppo import PPOConfig

    cfg = PPOConfig(total_steps=iterations * 2048)
    kw = {} if algo == "ppo" else {"backprop_steps": backprop_steps}
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = train(algo, env_id, cfg, seed, critic_kwargs=kw, run_dir=d, log=None)
        dt = time.perf_counter() - t0
    curve = res["curve"]
    return {"steps": cfg.total_steps, "wall": dt, "rollout": sum(r["rollout_s"] for r in curve),
            "update": sum(r["update_s"] for r in curve)}


def window_floor_us(obs_dim: int, hidden, rows: int, reps: int = 200) -> tuple[float, float]:
    """Microseconds for one tanh MLP (obs_dim -> hidden -> 1) over ``rows`` rows, forward and backward,
    float32, split into (the matrix products, the elementwise passes over the hidden layers).

    Products: the forward layers, the weight gradients, the hidden layers' input gradients (the last
    layer's is an outer product). Elementwise: per hidden layer the bias add and tanh forward, and
    tanh' (h*h, 1 - ., times) and the bias gradient (a sum over rows) backward. Random arrays.
    """
    import numpy as np

    rng = np.random.default_rng(0)
    sizes = [obs_dim, *hidden, 1]
    W = [rng.standard_normal((a, b)).astype(np.float32) for a, b in zip(sizes[:-1], sizes[1:])]
    hs = [rng.standard_normal((rows, a)).astype(np.float32) for a in sizes[:-1]]
    dys = [rng.standard_normal((rows, b)).astype(np.float32) for b in sizes[1:]]
    bias = [rng.standard_normal(b).astype(np.float32) for b in sizes[1:-1]]

    def products():
        for h, w in zip(hs, W):
            h @ w                                        # forward
        for i in range(len(W) - 1, -1, -1):
            hs[i].T @ dys[i]                             # dL/dW
            if i > 0:
                dys[i] * W[i].T if W[i].shape[1] == 1 else dys[i] @ W[i].T   # dL/dh

    def elementwise():
        for h, dy, b in zip(hs[1:], dys[:-1], bias):
            z = h + b
            np.tanh(z, out=z)                            # forward
            d = np.multiply(h, h)
            np.subtract(1.0, d, out=d)
            d *= dy                                      # tanh'
            np.add.reduce(d, axis=0)                     # bias gradient

    times = []
    for fn in (products, elementwise):
        fn()
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        times.append(1e6 * (time.perf_counter() - t0) / reps)
    return times[0], times[1]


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
        env = make_env(args.env)
    except ValueError as e:
        p.error(str(e))
    obs_dim = env.observation_space.shape[0]
    env.close()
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
    from rvf_tabular.deep.ppo import PPOConfig

    cfg = PPOConfig()
    B, n = cfg.minibatch_size, args.backprop_steps
    per_step = cfg.update_epochs * cfg.num_minibatches / cfg.num_steps      # minibatch steps per env step
    parts = [window_floor_us(obs_dim, cfg.hidden, rows)   # V on the earlier window steps; beta on all
             for rows in ((n - 1) * B, n * B) if rows]
    floor = [per_step * sum(x) for x in zip(*parts)]
    t, r = tot["ppo"], tot["rppo"]
    allowed = 1e6 * (t["wall"] / t["steps"] / 0.8 - r["rollout"] / r["steps"] - t["update"] / t["steps"])
    extra = 1e6 * (r["update"] / r["steps"] - t["update"] / t["steps"])
    print(f"R-PPO's update costs {extra:.0f} us per env step more than PPO's; a ratio of 0.8 would leave "
          f"{allowed:.0f} us for it. Of V over {(n - 1) * B} rows and beta over {n * B} rows per minibatch, "
          f"the matrix products alone take {floor[0]:.0f} us per env step and the hidden layers' "
          f"elementwise passes {floor[1]:.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
