"""Root mean squared value error (RMSVE) against Monte Carlo ground truth.

``RMSVE(w) = sqrt(mean_i (V_w(s_i) - V_MC(s_i))^2)`` over the ground-truth states ``s_i``, which are
drawn from the on-policy distribution, so the plain mean is the on-policy weighting ``mu``.

``V^beta`` is not a function of the state but of the path to it, so its error is measured along
trajectories: for each ground-truth state, Eq. (value) is run with the current (theta, omega) over
the last ``L`` states of the on-policy episode that led to it (``OnPolicyStates.history``), starting
with ``V^beta = V`` at the episode start, or at the window's first state when the episode began
earlier (a truncation whose weight, ``prod (1 - beta)`` over the window, is reported).
"""
from __future__ import annotations

import numpy as np

from ..core.stats import mean_and_se

__all__ = ["rmsve", "rmsve_along_paths", "mean_and_stderr"]


def rmsve(weights: np.ndarray, X: np.ndarray, v_true: np.ndarray) -> np.ndarray:
    """``(B, K)`` RMSVE of the linear values ``weights (B, K, F) @ X (N, F).T`` against ``v_true (N,)``."""
    pred = np.einsum("bkf,nf->bkn", weights, X)
    return np.sqrt(np.mean((pred - v_true) ** 2, axis=-1))


def rmsve_along_paths(path_values, out, features, history: np.ndarray, history_valid: np.ndarray, ages: np.ndarray,
                      v_true: np.ndarray, chunk: int = 250):
    """RMSVE of a path learner's prediction (``Learner.path_values``: RTD's ``V^beta``) along the
    trajectories that end at the ground-truth states, at each checkpoint of ``out`` (``(B, K)``).

    ``history (N, L, 4)``, ``history_valid (N, L)``, ``ages (N,)``. Returns ``(rmsve (B, K),
    truncated_weight (B, K))``, the second the mean over states of the weight the prediction puts on a
    window start that is not the episode start.
    """
    B, K, F = out.weights.shape
    N, L = history_valid.shape
    sq = np.zeros((B * K,))
    trunc = np.zeros((B * K,))
    for lo in range(0, N, chunk):
        hi = min(N, lo + chunk)
        vb, w0 = path_values(out, features(history[lo:hi]), history_valid[lo:hi])
        sq += ((vb - v_true[lo:hi]) ** 2).sum(axis=1)
        trunc += (w0 * (ages[lo:hi] >= L)).sum(axis=1)
    return np.sqrt(sq / N).reshape(B, K), (trunc / N).reshape(B, K)


def mean_and_stderr(values: np.ndarray, axis: int = 0):
    """Mean and standard error along ``axis`` (``rvf_tabular.core.stats.mean_and_se``; NaN s.e. below two values)."""
    mean, se = mean_and_se(values, axis=axis)
    mean = np.asarray(mean, dtype=np.float64)
    return mean, (np.full(mean.shape, np.nan) if se is None else np.asarray(se, dtype=np.float64))
