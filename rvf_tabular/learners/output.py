"""What every learner returns, and the check every driver applies to it."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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


def checked_output(name: str, predicts: str, out, B: int, F: int) -> LearnerOutput:
    """A learner's output, checked: a ``LearnerOutput`` whose weights are ``(B, K, F)``; a row that is
    all NaN while the learner predicts from values and did not mark it is marked (episode 0)."""
    if not isinstance(out, LearnerOutput):
        raise TypeError(f"learner {name!r} must return a LearnerOutput, got {type(out).__name__}")
    W = np.asarray(out.weights)
    if W.ndim != 3 or W.shape[0] != B or W.shape[2] != F:
        raise ValueError(f"learner {name!r} returned weights of shape {W.shape}; expected ({B}, K, {F}) "
                         f"(rows, checkpoints, features)")
    d = np.asarray(out.diverged_at)
    if d.shape != (B,):
        raise ValueError(f"learner {name!r} returned diverged_at of shape {d.shape}; expected ({B},)")
    if predicts == "values":
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(W).all(axis=(1, 2)) & (d < 0)
        if bad.any():
            first = np.argmax(~np.isfinite(W).all(axis=2), axis=1)
            out.diverged_at = np.where(bad, np.maximum(first - 1, 0), d)
    return out
