"""PPO's maths as small pure functions: advantage normalisation, the clipped losses and A2C's
squared error (each returning (loss, gradient)), explained variance. The returns (GAE with time
limits, the n-step return) are ``rvf_tabular.core.returns``'s ``gae`` and ``n_step_returns``.

Nothing here knows about networks or environments; ``ppo`` and the critics call these.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.returns import TRUNCATIONS

__all__ = ["TRUNCATIONS", "normalize_advantages", "clipped_surrogate_loss",
           "clipped_value_loss", "squared_error_loss", "explained_variance"]


def normalize_advantages(adv: np.ndarray, eps: float) -> np.ndarray:
    """(A - mean A) / (std A + eps), std with Bessel's correction (torch's ``Tensor.std``)."""
    n = adv.shape[0]
    centred = adv - float(np.add.reduce(adv)) / n
    return centred * (1.0 / (math.sqrt(float(np.dot(centred, centred)) / (n - 1)) + eps))


def clipped_surrogate_loss(ratio: np.ndarray, adv: np.ndarray, clip: float):
    """PPO's clipped surrogate, as a loss: L = mean_i max(-A_i r_i, -A_i clip(r_i, 1-eps, 1+eps)).

    Returns (L, dL/dr). Equivalently L = -mean min(A r, A clip(r)); the gradient -A_i/n flows where
    the unclipped term is the min (which includes every r inside [1-eps, 1+eps], where both are
    equal) and is 0 where the clipped term is strictly smaller (r outside the range).
    """
    n = ratio.shape[0]
    ar = adv * ratio
    ac = adv * np.minimum(np.maximum(ratio, 1.0 - clip), 1.0 + clip)
    flows = ar <= ac
    loss = -float(np.add.reduce(np.minimum(ar, ac))) / n
    return loss, adv * flows * (-1.0 / n)


def clipped_value_loss(v: np.ndarray, v_old: np.ndarray, ret: np.ndarray, clip: float,
                       clip_vloss: bool = True):
    """PPO's clipped value loss: L = 1/2 mean_i max((v_i - R_i)^2, (v_old_i + clip(v_i - v_old_i, -eps, eps) - R_i)^2).

    Without clipping L = 1/2 mean (v - R)^2. Returns (L, dL/dv): (v - R)/n where the unclipped
    term is the max, (v_clip - R)/n where the clipped one is and v - v_old is inside [-eps, eps], else 0.
    """
    n = v.shape[0]
    err = v - ret
    if not clip_vloss:
        return 0.5 * float(np.dot(err, err)) / n, err * (1.0 / n)
    dv = v - v_old
    err_c = v_old + np.minimum(np.maximum(dv, -clip), clip) - ret
    l1, l2 = err * err, err_c * err_c
    use1 = l1 >= l2
    loss = 0.5 * float(np.add.reduce(np.maximum(l1, l2))) / n
    grad = np.where(use1, err, err_c * (np.abs(dv) <= clip))
    grad *= 1.0 / n
    return loss, grad


def squared_error_loss(pred: np.ndarray, target: np.ndarray):
    """A2C's value loss L = mean_i (pred_i - R_i)^2 (no 1/2, as pytorch-a2c-ppo-acktr), ``target`` cast
    to ``pred``'s dtype. Returns (L, dL/dpred = 2 (pred - R) / n)."""
    n = pred.shape[0]
    err = pred - np.asarray(target).astype(pred.dtype)
    return float(np.dot(err, err)) / n, err * (2.0 / n)


def explained_variance(pred: np.ndarray, target: np.ndarray):
    """1 - Var[R - V] / Var[R]; None when Var[R] = 0 (undefined)."""
    var = np.var(target)
    return None if var == 0 else float(1.0 - np.var(target - pred) / var)
