"""What every deep trainer shares: random streams, the run signature, the log lines, the result dict
and the frozen observation normaliser used for evaluation.

``loop.train_loop`` and the algorithms (``ppo``, ``recurrent_policy``, ``a2c``) import these from
here; no algorithm module re-exports them.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from typing import Optional

import numpy as np

from ..toolkit.cli import clock_text
from .normalize import ObservationNormalizer

__all__ = ["ProtocolError", "SettingError", "is_library_object", "STREAMS", "training_streams", "LATER_FIELDS",
           "signature_config", "run_signature", "recent_return", "return_text", "stderr_log", "evaluating_text", "progress_text", "training_result",
           "frozen_normalizer", "frozen_copy"]

STREAMS = ("init", "act", "noise", "shuffle", "env", "eval")


class ProtocolError(RuntimeError):
    """An algorithm's or a critic's code (a plugin's, usually) did not do what training asks of it
    (``loop.Algorithm``, ``critics.Critic``): it returned something of another type or shape, non-finite
    numbers from finite inputs, or raised. One line naming it, the method and what was expected,
    instead of an IndexError deep in an update (``algos.train`` adds the algorithm and its plugin)."""


class SettingError(ValueError):
    """A setting a run may not have (the one validator of each setting: ``runs.check_settings``, a
    critic's argument check): ``name`` is the setting as a command line spells its flag without the
    dashes (env, seed, steps, noise, observe, backprop_steps, ...), ``detail`` what it must be, and
    ``str()`` is "NAME DETAIL"; ``flag()`` the command line's wording, "--NAME DETAIL"."""

    def __init__(self, name: str, detail: str):
        super().__init__(f"{name} {detail}")
        self.name, self.detail = name, detail

    def flag(self) -> str:
        return f"--{self.name.replace('_', '-')} {self.detail}"


def is_library_object(obj) -> bool:
    """True if ``obj``'s class is this library's own (a built-in critic or algorithm), not a user's."""
    return type(obj).__module__.split(".")[0] == __name__.split(".")[0]


def training_streams(seed: int) -> dict:
    """A training run's random streams: one independent Generator per use (``STREAMS``), from
    ``SeedSequence(seed).spawn``. (``sampling.seed_streams`` is another thing: one generator per seed.)"""
    return dict(zip(STREAMS, map(np.random.default_rng, np.random.SeedSequence(int(seed)).spawn(len(STREAMS)))))


# Config fields added after the first runs were recorded, with the value those runs had: a field at
# that value is left out of the signature, so earlier checkpoints still resume and earlier
# summaries still rebuild their config.
LATER_FIELDS = {"observe": "all"}


def signature_config(cfg) -> dict:
    """A config (any dataclass with a ``hidden`` tuple) as a run signature records it: JSON types,
    ``LATER_FIELDS`` at their old value left out."""
    c = dataclasses.asdict(cfg)
    c["hidden"] = list(c["hidden"])
    for k, old in LATER_FIELDS.items():
        if c.get(k, old) == old:
            c.pop(k, None)
    return c


def run_signature(env_id: str, algo: str, seed: int, cfg, critic=None) -> dict:
    """What must be identical for a checkpoint to be resumed: env, algorithm, seed, the config
    (``signature_config``) and, if given, the critic's ``config()``."""
    sig = {"env_id": env_id, "algo": algo, "seed": int(seed), "config": signature_config(cfg)}
    if critic is not None:
        sig["critic"] = critic.config()
    return sig


def recent_return(episodes: list, n: int = 10) -> Optional[float]:
    """Mean raw return of the last ``n`` finished episodes ((step, return, length) tuples); None if none."""
    recent = [e[1] for e in episodes[-n:]]
    return float(np.mean(recent)) if recent else None


def return_text(value: Optional[float]) -> str:
    """An iteration line's return: one decimal, or "n/a" before the first finished episode."""
    return "n/a" if value is None else f"{value:.1f}"


def stderr_log(msg: str) -> None:
    """The trainers' default ``log``: one line to stderr, flushed."""
    print(msg, file=sys.stderr, flush=True)


def evaluating_text(episodes: int) -> str:
    """The line a trainer logs before evaluating its deterministic policy."""
    return f"evaluating the deterministic policy on {episodes} episode{'s' if episodes != 1 else ''} ..."


def progress_text(wall_time: float, session_start: float, done_in_session: int, remaining: int) -> str:
    """"elapsed M:SS eta M:SS" for an iteration line: the run's total wall time so far, and the time
    left at this session's rate (``session_start`` from ``time.perf_counter()``)."""
    rate = (time.perf_counter() - session_start) / max(done_in_session, 1)
    return f"elapsed {clock_text(wall_time)} eta {clock_text(rate * remaining)}"


def training_result(signature: dict, curve: list, episodes: list, finished: bool, evaluation: tuple,
                    agent, obs_norm) -> dict:
    """The dict every trainer returns; ``evaluation`` is (returns, lengths), empty if not evaluated."""
    eval_returns, eval_lengths = evaluation
    return {"signature": signature, "curve": curve, "episodes": episodes, "finished": finished,
            "eval_returns": eval_returns, "eval_lengths": eval_lengths, "agent": agent,
            "obs_norm": obs_norm, "wall_time": curve[-1]["wall_time"] if curve else 0.0}


def frozen_normalizer(state: dict, clip: float) -> ObservationNormalizer:
    """An observation normaliser with the running statistics ``state`` (mean, var, count), frozen
    (update=False): what evaluation and analysis of a trained policy normalise with."""
    norm = ObservationNormalizer(np.shape(state["mean"]), clip=clip)
    norm.rms.load(state)
    norm.update = False
    return norm


def frozen_copy(obs_norm: ObservationNormalizer) -> ObservationNormalizer:
    """A copy of an observation normaliser with its statistics frozen (``frozen_normalizer``)."""
    return frozen_normalizer(obs_norm.rms.state(), obs_norm.clip)
