"""The one training loop of every deep algorithm (PPO and its critics, GRU-policy PPO, A2C / R-A2C).

``train_loop(algo, ...)`` reads top to bottom: start or resume the run folder, then per update
collect, update, record a curve row, check for divergence, checkpoint, stop; at the end evaluate the
deterministic policy. What differs between algorithms is supplied by ``algo`` (the ``Algorithm``
protocol): how a batch is collected and learnt from, the statistics of a curve row and the carried
state of a checkpoint.
"""
from __future__ import annotations

import contextlib
import math
import numbers
import time
from typing import Callable, Optional, Protocol

import numpy as np

from ..core.errors import DivergenceError
from .blas import single_blas_thread
from .common import (ProtocolError, evaluating_text, progress_text, recent_return, return_text, stderr_log,
                     training_result)
from .envs import describe
from .resume import TrainingRun
from .rollout import evaluate_policy

__all__ = ["Algorithm", "train_loop"]


class Algorithm(Protocol):
    """What an algorithm gives ``train_loop`` (built once per run, with its env runner).

      name, env_id, seed, cfg    the run's algorithm name, env, seed and config (``cfg.anneal_lr``)
      signature                  ``common.run_signature`` of the run (checked on resume)
      agent, opt, rngs, runner   the parameters (``agent.params``), the optimiser, the Generators to
                                 checkpoint and the ``rollout.EnvRunner`` (closed by the loop)
      eval_rng                   the Generator of the evaluation (its reset seed, then sensor noise)
      unit                       "iteration" (PPO family) or "update" (A2C): the loop counter's
                                 checkpoint entry and log word ("iter" / "update")
      num_updates, steps_per_update, rows_every
                                 updates in the run, env steps per update, updates per curve row
      time_columns               which of "sps", "rollout_s", "update_s" a curve row holds
      collect(step0) -> batch    one rollout (``batch.rewards``, ``batch.episodes``)
      update(batch) -> float     learn from it (the optimiser steps); returns the loss
      row_stats() -> dict        the algorithm's columns of a curve row (over the row's updates)
      log_text(row) -> str       the end of an iteration line
      state() / load(d)          carried values for a checkpoint

    The loop evaluates ``agent`` (a ``rollout.Policy``) on the runner's first env itself.
    """

    name: str
    unit: str
    num_updates: int
    steps_per_update: int
    rows_every: int
    time_columns: tuple

    def collect(self, step0: int): ...
    def update(self, batch) -> float: ...
    def row_stats(self) -> dict: ...
    def log_text(self, row: dict) -> str: ...
    def state(self) -> dict: ...
    def load(self, d: dict) -> None: ...


class _Clock:
    """Wall-clock time of a run: its total (a resumed run continues its own), this session's start,
    and the current curve row's environment steps, rollout / update seconds and start."""

    def __init__(self, wall_time: float):
        self.last = time.perf_counter()
        self.start, self.session = self.last - wall_time, self.last
        self._new_row()

    def _new_row(self) -> None:
        self.steps, self.times, self.row_start = 0, {"rollout_s": 0.0, "update_s": 0.0}, None

    def begin(self) -> None:
        """An update starts (the row's rate counts from the start of its first)."""
        self.last = time.perf_counter()
        if self.row_start is None:
            self.row_start = self.last

    def lap(self, key: str) -> None:
        """Add the time since the last mark to ``key`` ("rollout_s" or "update_s")."""
        now = time.perf_counter()
        self.times[key] += now - self.last
        self.last = now

    def take_row(self) -> dict:
        """The finished row's {"sps", "rollout_s", "update_s"}; the next row starts."""
        timing = {"sps": self.steps / (self.last - self.row_start), **self.times}
        self._new_row()
        return timing

    def wall_time(self) -> float:
        """The run's wall time so far."""
        return time.perf_counter() - self.start


def _start(run: TrainingRun, algo, resume: bool, log, tag: str) -> dict:
    """``run.start(resume)``, with the algorithm's carried state loaded and the resume logged."""
    st = run.start(resume)
    if st["resumed"]:
        algo.load(st["state"])
        if log:
            log(f"{tag} resumed at {algo.unit} {st[algo.unit]} (step {st['global_step']})"
                + ("" if st["env_exact"] else "; the env episode restarts (not MuJoCo)"))
    return st


@contextlib.contextmanager
def _closing(runner):
    """Close the env runner at the end; quietly if the run is failing (its error is the one to see)."""
    try:
        yield
    except BaseException:
        with contextlib.suppress(Exception):
            runner.close(quiet=True)
        raise
    runner.close()


def _checked_batch(algo, batch):
    """``algo.collect``'s batch, if it has what the loop reads (rewards, an array; episodes, a list of
    (step, return, length)); ProtocolError naming the algorithm otherwise."""
    rewards, episodes = getattr(batch, "rewards", None), getattr(batch, "episodes", None)
    if not (isinstance(rewards, np.ndarray) and rewards.dtype.kind in "fiu" and isinstance(episodes, list)
            and all(isinstance(e, (tuple, list)) and len(e) == 3 for e in episodes)):
        raise ProtocolError(f"{type(algo).__name__}.collect returned {describe(batch)}, expected a batch with "
                            f"rewards (an array of numbers) and episodes (a list of (step, return, length))")
    return batch


def _checked_loss(algo, loss):
    """``algo.update``'s loss, if it is a real number; ProtocolError naming the algorithm otherwise."""
    if not isinstance(loss, numbers.Real) or isinstance(loss, bool):
        raise ProtocolError(f"{type(algo).__name__}.update returned {describe(loss)}, expected a real number "
                            f"(the update's loss)")
    return loss


def _checked_row(algo, stats):
    """``algo.row_stats()``, if it is a dict; ProtocolError naming the algorithm otherwise."""
    if not isinstance(stats, dict):
        raise ProtocolError(f"{type(algo).__name__}.row_stats returned {describe(stats)}, expected a dict of "
                            f"the curve row's columns")
    return stats


def _divergence(algo, episodes: list, what: str) -> DivergenceError:
    """The error of a run that diverged: ``what`` went non-finite, where (``what``) in which env."""
    return DivergenceError(algo.name, algo.seed, len(episodes), f"{what} of {algo.env_id}")


def _curve_row(algo, i: int, global_step: int, episodes: list, timing: dict, wall_time: float) -> dict:
    """A curve row: the loop's counters, the algorithm's timing columns, the learning rate, the
    episodes so far and the mean of the last 10, then the algorithm's own statistics."""
    return {"iteration": i, "global_step": global_step, "wall_time": wall_time,
            **{k: timing[k] for k in algo.time_columns}, "lr": algo.opt.groups[0].lr,
            "episodes": len(episodes), "return_recent": recent_return(episodes), **_checked_row(algo, algo.row_stats())}


def _evaluate(algo, episodes: int, log, tag: str) -> tuple:
    """(returns, lengths) of the deterministic policy on the runner's first env (``evaluate_policy``),
    its reset seed and sensor noise from the algorithm's evaluation stream."""
    if log:
        log(f"{tag} {evaluating_text(episodes)}")
    rng = algo.eval_rng
    return evaluate_policy(algo.runner.env, algo.agent, algo.runner.obs_norm, episodes,
                           int(rng.integers(2**31 - 1)), algo.cfg.noise, rng)


@single_blas_thread
def train_loop(algo, *, run_dir=None, resume: bool = False, checkpoint_every: int = 1, eval_episodes: int = 0,
               log: Optional[Callable[[str], None]] = stderr_log, stop_after: Optional[int] = None) -> dict:
    """Train ``algo`` (an ``Algorithm``) to its end; returns ``common.training_result``'s dict.

    With ``run_dir`` the run checkpoints into RUN_DIR/checkpoint.npz every ``checkpoint_every`` curve
    rows and at the end, keeps RUN_DIR/curve.csv and episodes.csv current and holds the folder's lock
    (``resume.TrainingRun``); ``resume`` continues from the checkpoint bit for bit. ``stop_after``
    ends after that many updates, as if killed (updates after the last checkpoint are lost); only a
    finished run is evaluated (``eval_episodes``).
    """
    unit, n = algo.unit, algo.num_updates
    tag, word = f"[{algo.name} {algo.env_id} seed {algo.seed}]", "iter" if unit == "iteration" else unit
    with contextlib.ExitStack() as cleanup:
        cleanup.enter_context(_closing(algo.runner))
        run = cleanup.enter_context(TrainingRun(run_dir, signature=algo.signature, opt=algo.opt,
                                                params=algo.agent.params.data, rngs=algo.rngs, runner=algo.runner,
                                                counters=(unit, "global_step", "wall_time")))
        st = _start(run, algo, resume, log, tag)                        # start or resume
        curve, episodes, first, global_step = st["curve"], st["episodes"], st[unit], st["global_step"]
        clock = _Clock(st["wall_time"])
        for i in range(first + 1, n + 1):
            clock.begin()
            if algo.cfg.anneal_lr:
                algo.opt.set_lr_fraction(1.0 - (i - 1.0) / n)
            batch = _checked_batch(algo, algo.collect(global_step))    # collect
            global_step += algo.steps_per_update
            clock.steps += algo.steps_per_update
            episodes.extend(batch.episodes)
            clock.lap("rollout_s")
            if not np.isfinite(batch.rewards).all():
                raise _divergence(algo, episodes, f"non-finite reward in the rollout of {unit} {i} "
                                                  f"(step {global_step})")
            loss = _checked_loss(algo, algo.update(batch))              # update
            clock.lap("update_s")
            if not (np.isfinite(algo.agent.params.data).all() and math.isfinite(loss)):   # divergence
                raise _divergence(algo, episodes, f"non-finite parameters or loss at {unit} {i} "
                                                  f"(step {global_step})")
            if i % algo.rows_every == 0 or i == n:                      # record the row
                row = _curve_row(algo, i, global_step, episodes, clock.take_row(), clock.wall_time())
                curve.append(row)
                if log:
                    log(f"{tag} {word} {i}/{n} step {global_step} sps {row['sps']:.0f} "
                        f"{progress_text(row['wall_time'], clock.session, i - first, n - i)} "
                        f"return(last10) {return_text(row['return_recent'])} {algo.log_text(row)}")
                if len(curve) % checkpoint_every == 0 or i == n:          # checkpoint
                    run.save({unit: i, "global_step": global_step, "wall_time": row["wall_time"]},
                             curve, episodes, algo.state())
            if stop_after is not None and i >= stop_after:              # stop
                break
        finished = bool(curve) and curve[-1]["iteration"] == n
        evaluation = _evaluate(algo, eval_episodes, log, tag) if eval_episodes > 0 and finished else ([], [])
    return training_result(algo.signature, curve, episodes, finished, evaluation, algo.agent,
                           algo.runner.obs_norm)
