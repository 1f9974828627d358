"""What every learner returns, and the check every driver applies to it."""
from __future__ import annotations

import math

from dataclasses import dataclass, field

import numpy as np

from ..core.errors import beyond_bound
from .registry import learner_fault

__all__ = ["LearnerOutput", "checked_output"]


@dataclass
class LearnerOutput:
    """What every learner returns (every kernel and the step driver alike).

    * ``weights (B, K, F)``: the parameters of V at each checkpoint: ``K = E + 1`` (before the first
      episode and after each, ``unit="episodes"``), or after ``checkpoints[k]`` transitions.
    * ``diverged_at (B,)``: -1 for a row that never diverged; else, in ``unit``, the episode index
      (0-based) during which it diverged (``unit="episodes"``) or the number of transitions after
      which it was found non-finite or too large (``unit="transitions"``). A diverged row is frozen
      at its last good weights and must be reported, never averaged.
    * ``extras``: method-specific arrays (RTD: ``omega``, ``beta_states``, ``vbeta``; path-dependent
      learners: ``probe_predictions (B, K, P, L)``, their prediction along each probe path).
    * ``checkpoints (K,)``: the episode or transition counts of the snapshots; ``unit`` names which.
    """

    weights: np.ndarray
    diverged_at: np.ndarray
    extras: dict = field(default_factory=dict)
    checkpoints: np.ndarray | None = None
    unit: str = "episodes"

    def __post_init__(self):
        if self.checkpoints is None:
            self.checkpoints = np.arange(self.weights.shape[1])

    @property
    def omegas(self):
        """RTD's emphasis weights at the checkpoints, ``extras["omega"]`` (None for other methods)."""
        return self.extras.get("omega")

    def pick(self, idx) -> "LearnerOutput":
        """The parameters at the checkpoints ``idx`` only (weights and ``omega``; per-step extras dropped)."""
        extras = {} if self.omegas is None else {"omega": self.omegas[:, idx]}
        return LearnerOutput(self.weights[:, idx], self.diverged_at, extras, np.asarray(self.checkpoints)[idx],
                             self.unit)


def checked_output(name: str, predicts: str, out, B: int, F: int, probe=None) -> LearnerOutput:
    """A learner's output, checked: a ``LearnerOutput`` whose weights are a ``(B, K, F)`` array of real
    numbers, ``diverged_at`` ``(B,)`` integers and ``extras`` a dict (else a ``registry.LearnerError``
    naming the learner, where it was registered and what was expected); a row that is all NaN while
    the learner predicts from values and did not mark it is marked (episode 0). A path learner given
    ``probe`` paths (``sampling.Paths``) returns ``extras["probe_predictions"] (B, K, P, L)``."""
    if not isinstance(out, LearnerOutput):
        raise learner_fault(name, f"returned {type(out).__name__}; expected a LearnerOutput "
                                  f"(weights ({B}, K, {F}), diverged_at ({B},), extras)")
    W = out.weights
    if not isinstance(W, np.ndarray) or W.dtype.kind not in "iuf" or W.ndim != 3 or W.shape[0] != B \
            or W.shape[2] != F or W.shape[1] < 1:
        got = f"{W.dtype} weights of shape {W.shape}" if isinstance(W, np.ndarray) else f"weights of type {type(W).__name__}"
        raise learner_fault(name, f"returned {got}; expected ({B}, K, {F}) real numbers (rows, checkpoints, features)")
    d = out.diverged_at
    if not isinstance(d, np.ndarray) or d.shape != (B,) or d.dtype.kind not in "iu":
        got = f"{d.dtype} of shape {d.shape}" if isinstance(d, np.ndarray) else type(d).__name__
        raise learner_fault(name, f"returned diverged_at {got}; expected ({B},) integers (-1: never diverged)")
    if not isinstance(out.extras, dict):
        raise learner_fault(name, f"returned extras of type {type(out.extras).__name__}; expected a dict")
    if predicts == "paths" and probe is not None:
        want = (B, W.shape[1]) + probe.states.shape
        got = np.shape(out.extras.get("probe_predictions"))
        if "probe_predictions" not in out.extras or got != want:
            raise learner_fault(name, "predicts along paths and returned " + (
                f"extras['probe_predictions'] of shape {got}" if "probe_predictions" in out.extras else
                "no extras['probe_predictions']") + f"; expected {want} (rows, checkpoints, paths, steps)")
    if predicts == "values":                       # a row of NaN weights the learner did not mark
        out.diverged_at = np.where(d < 0, beyond_bound(W, d, math.inf), d)
    return out
