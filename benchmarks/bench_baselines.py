"""Steps/s of the deep baselines on one task, measured in one run over a few iterations.

Trains each algorithm for ``--iterations`` x 2048 environment steps (A2C / R-A2C: the same number of
steps in updates of 16 envs x 5 steps) end to end through its train function, and prints its
steps/s and the ratio to PPO's in the same run:

    python -m benchmarks.bench_baselines [--env Hopper-v4] [--iterations 2] [--algos ppo,gru_ppo_window,...]

Algorithms: the names of the algorithm table ``rvf_tabular.deep.algos`` (ppo, rppo, ppo_large,
gru_ppo_window, gru_ppo_episode, a2c, ra2c), each trained with ``algos.train``. BLAS runs
single-threaded (``rvf_tabular.deep.blas``), as experiments.mujoco.
Short runs on a shared machine: the absolute rates depend on its load; the ratios are more stable.

A few iterations from scratch see only the short episodes of an untrained policy. ``--episode-length L``
instead times one update (10 epochs) of each recurrent-policy variant on a synthetic 2048-step
rollout whose episodes all last L steps (L = 1000: a Hopper policy that no longer falls):

    python -m benchmarks.bench_baselines --env Hopper-v4 --episode-length 1000
"""
from __future__ import annotations

import sys
import time

from rvf_tabular.toolkit.cli import OneLineParser

from rvf_tabular.deep import algos as table

ALGOS = table.BUILT_IN


def train_once(env_id: str, algo: str, steps: int, seed: int = 0) -> tuple[int, float]:
    """(steps trained, wall-clock seconds) of one training run of at least ``steps`` steps."""
    t0 = time.perf_counter()
    res = table.train(algo, env_id, table.make_config(algo, total_steps=steps), seed, log=None)
    return res["curve"][-1]["global_step"], time.perf_counter() - t0


def update_seconds(env_id: str, variant: str, episode_length: int, seed: int = 0) -> float:
    """Seconds of one recurrent-PPO update on a synthetic rollout with episodes of ``episode_length`` steps."""
    import numpy as np

    from rvf_tabular.deep import capacity, ppo, recurrent_policy as rp
    from rvf_tabular.deep.distributions import gaussian_log_prob
    from rvf_tabular.deep.rollout import Rollout

    D, A = capacity.env_dims(env_id)
    cfg = rp.RecurrentPPOConfig(variant=variant)
    rng = np.random.default_rng(seed)
    agent = rp.make_recurrent_agent(D, A, cfg, rng)
    T, dt = cfg.num_steps, agent.params.dtype
    obs = rng.standard_normal((T, D)).astype(dt)
    starts = np.arange(T) % episode_length == 0
    h = np.zeros((1, cfg.gru_hidden), dt)
    h_prev, means = np.empty((T, cfg.gru_hidden), dt), np.empty((T, A), dt)
    for t in range(T):
        h_prev[t] = h[0]
        h, mu = agent.actor.step(obs[t:t + 1], h, starts[t:t + 1])
        means[t] = mu[0]
    actions = (means + rng.standard_normal((T, A))).astype(dt)
    logp, _ = gaussian_log_prob(actions, means, agent.actor.log_std)
    v = agent.critic.v.forward(obs)[0]
    term = np.r_[starts[1:], False]
    ro = Rollout(obs, actions, means, logp, rng.standard_normal(T), term, np.zeros(T, bool), starts,
                     v, np.r_[v[1:], v[:1]], [])
    adv, ret, pred = agent.critic.targets(ro, cfg)
    opt = ppo.make_optimizer(agent, cfg)
    t0 = time.perf_counter()
    rp.recurrent_ppo_update(agent, opt, ro, h_prev, adv, ret, pred, cfg, rng)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m benchmarks.bench_baselines", description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v4")
    p.add_argument("--iterations", type=int, default=2, help="2048-step iterations per run (default 2)")
    p.add_argument("--algos", default=",".join(ALGOS), help=f"comma-separated subset of {','.join(ALGOS)}")
    p.add_argument("--episode-length", type=int, default=None,
                   help="time only the recurrent variants' update, episodes of this length (see above)")
    args = p.parse_args(argv)
    if args.episode_length is not None and args.episode_length < 1:
        p.error(f"--episode-length must be >= 1, got {args.episode_length}")
    if args.iterations < 1:
        p.error(f"--iterations must be >= 1, got {args.iterations}")
    algos = [a for a in args.algos.split(",") if a]
    bad = [a for a in algos if a not in ALGOS]
    if bad or not algos:
        p.error(f"--algos must be a comma-separated subset of {','.join(ALGOS)}, got {args.algos!r}")
    from rvf_tabular.deep.blas import set_blas_threads
    from rvf_tabular.deep.envs import make_env

    set_blas_threads(1)
    try:
        make_env(args.env).close()
    except ValueError as e:
        p.error(str(e))
    if args.episode_length is not None:
        for variant in ("window", "episode"):
            sec = update_seconds(args.env, variant, args.episode_length)
            print(f"gru_ppo_{variant:8s} one update (10 epochs) on 2048 steps, episodes of {args.episode_length}: "
                  f"{sec:6.2f} s", flush=True)
        return 0
    steps = args.iterations * 2048
    rates = {}
    for algo in algos:
        done, wall = train_once(args.env, algo, steps)
        rates[algo] = done / wall
        print(f"{algo:12s} {done} steps in {wall:6.1f} s: {rates[algo]:7.0f} steps/s"
              + (f"  ({rates[algo] / rates['ppo']:.2f} x PPO)" if "ppo" in rates and algo != "ppo" else ""),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
