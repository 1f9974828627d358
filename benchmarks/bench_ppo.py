"""Speed of the NumPy PPO against the bare simulator, measured in one run.

Prints (1) the bare env's steps/s with uniformly random actions (``gymnasium.make(ENV)`` with its
default wrappers, resets included), (2) PPO's training steps/s over ``--iterations`` full iterations
(rollout of 2048 steps + 10 x 32 minibatch updates, end to end through ``algos.train``, logging and
per-iteration checkpoints included), their ratio (goal >= 0.8), the rollout / update split, and the
wall time of a 1M-step run extrapolated from the measured rate.

Then (3) where a training step's time goes: a second training run with the env's ``step`` and
``reset`` timed (a thin wrapper; its own cost lands on the env side) splits the rollout into the
simulator and the rest, and the bare env replays that run's actions from the same reset seed: the
same states, so the same simulator work as in training, which random actions (an agent that falls
at once) are not. The ratio of training to that replay is the share of a training step spent in
the simulator.

    python -m benchmarks.bench_ppo [--env Hopper-v4] [--iterations 10] [--bare-steps 20000]

The two measurements alternate (bare, train, bare) and the bare rate is the mean of its two runs,
so a load change on a shared machine affects both sides alike.
"""
from __future__ import annotations

import sys
import tempfile
import time

import numpy as np
from rvf_tabular.toolkit.cli import OneLineParser


def bare_env_sps(env_id: str, steps: int, seed: int = 0) -> float:
    from rvf_tabular.deep.envs import make_env

    env = make_env(env_id)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(steps, low.shape[0])).astype(env.action_space.dtype)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t0
    env.close()
    return steps / dt


def _train(env_id: str, iterations: int, seed: int = 0):
    """(cfg, result, wall seconds) of ``iterations`` PPO iterations through ``algos.train`` with a run folder."""
    from rvf_tabular.deep.algos import train
    from rvf_tabular.deep.ppo import PPOConfig

    cfg = PPOConfig(total_steps=iterations * 2048)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = train("ppo", env_id, cfg, seed, run_dir=d, log=None)
        return cfg, res, time.perf_counter() - t0


def train_sps(env_id: str, iterations: int, seed: int = 0):
    cfg, res, dt = _train(env_id, iterations, seed)
    curve = res["curve"]
    rollout = sum(r["rollout_s"] for r in curve)
    update = sum(r["update_s"] for r in curve)
    return cfg.total_steps / dt, rollout, update, dt, cfg.total_steps


class _Timed:
    """Forwards to an env, adding the wall time of every step / reset and recording the actions."""

    def __init__(self, env):
        self.env, self.seconds, self.actions, self.reset_seed, self.resets = env, 0.0, [], None, 0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, a):
        self.actions.append(np.array(a, copy=True))
        t0 = time.perf_counter()
        out = self.env.step(a)
        self.seconds += time.perf_counter() - t0
        return out

    def reset(self, **kw):
        if self.reset_seed is None:
            self.reset_seed = kw.get("seed")
        self.resets += 1
        t0 = time.perf_counter()
        out = self.env.reset(**kw)
        self.seconds += time.perf_counter() - t0
        return out


def timed_train(env_id: str, iterations: int, seed: int = 0) -> dict:
    """A training run like ``train_sps``'s with the env's step / reset timed and its actions kept."""
    from unittest import mock

    from rvf_tabular.deep import rollout
    from rvf_tabular.deep.envs import make_env

    box = []

    def make_timed(name, observe="all"):
        box.append(_Timed(make_env(name, observe)))
        return box[-1]

    with mock.patch.object(rollout, "make_env", make_timed):
        cfg, res, wall = _train(env_id, iterations, seed)
    env, curve = box[0], res["curve"]
    return {"steps": cfg.total_steps, "wall_s": wall, "env_s": env.seconds, "actions": env.actions,
            "reset_seed": env.reset_seed, "episodes_started": env.resets,
            "rollout_s": sum(r["rollout_s"] for r in curve), "update_s": sum(r["update_s"] for r in curve)}


def replay_sps(env_id: str, reset_seed: int, actions: list) -> tuple[float, int]:
    """(steps/s, episodes started) of the bare env stepping ``actions`` from ``reset(seed=reset_seed)``,
    resets included."""
    from rvf_tabular.deep.envs import make_env

    env = make_env(env_id)
    env.reset(seed=reset_seed)
    started = 1
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
            started += 1
    dt = time.perf_counter() - t0
    env.close()
    return len(actions) / dt, started


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m benchmarks.bench_ppo", description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v4")
    p.add_argument("--iterations", type=int, default=10, help="PPO iterations of 2048 steps to time")
    p.add_argument("--bare-steps", type=int, default=20000, help="random-action steps per bare run")
    args = p.parse_args(argv)
    if args.iterations < 1 or args.bare_steps < 1:
        p.error("--iterations and --bare-steps must be >= 1")
    from rvf_tabular.deep.blas import set_blas_threads

    set_blas_threads(1)                      # as experiments.mujoco does (both sides of the ratio)
    try:
        b1 = bare_env_sps(args.env, args.bare_steps)
    except ValueError as e:
        p.error(str(e))
    sps, rollout, update, wall, steps = train_sps(args.env, args.iterations)
    b2 = bare_env_sps(args.env, args.bare_steps, seed=1)
    bare = 0.5 * (b1 + b2)
    print(f"env {args.env}: bare env with random actions {bare:.0f} steps/s (runs: {b1:.0f}, {b2:.0f})")
    print(f"PPO training: {sps:.0f} steps/s over {steps} steps ({args.iterations} iterations, "
          f"{wall:.1f} s; rollout {rollout:.1f} s = {1e6 * rollout / steps:.0f} us/step, "
          f"update {update:.1f} s = {1e6 * update / steps:.0f} us/step)")
    print(f"ratio training / bare env: {sps / bare:.2f}  (goal >= 0.8)")
    print(f"1M-step run, extrapolated: {1e6 / sps / 60:.1f} min "
          f"(CleanRL, PyTorch on CPU: about 25 min)")
    t = timed_train(args.env, args.iterations)
    n = t["steps"]
    us = lambda sec: 1e6 * sec / n                                       # noqa: E731
    print(f"where a training step goes ({n} steps, env timed): simulator {us(t['env_s']):.0f} us "
          f"(step + reset), rest of the rollout {us(t['rollout_s'] - t['env_s']):.0f} us, "
          f"update {us(t['update_s']):.0f} us, total {us(t['wall_s']):.0f} us")
    replay, started = replay_sps(args.env, t["reset_seed"], t["actions"])
    same = "the same" if started == t["episodes_started"] else f"NOT the same ({started} vs {t['episodes_started']})"
    print(f"bare env replaying those actions: {replay:.0f} steps/s ({1e6 / replay:.0f} us/step; "
          f"{started} episodes, {same} as in training); training / replay: {t['steps'] / t['wall_s'] / replay:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
