"""Diagonal Gaussian policy with a state-independent log standard deviation.

pi(a | s) = prod_i N(a_i; mu_i(s), sigma_i^2), sigma = exp(log_std) a free parameter vector.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["gaussian_log_prob", "gaussian_log_prob_grads", "gaussian_entropy"]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)   # a Python float: keeps float32 arrays float32


def gaussian_log_prob(a: np.ndarray, mean: np.ndarray, log_std: np.ndarray):
    """log pi(a) = sum_i [ -z_i^2 / 2 - log sigma_i - log sqrt(2 pi) ],  z = (a - mu) / sigma.

    a, mean: [B, A]; log_std: [A]. Returns (log_prob[B], z[B, A]); z is reused by the gradients.
    """
    z = a - mean
    z *= np.exp(-log_std)
    logp = np.add.reduce(z * z, axis=-1)
    logp *= -0.5
    logp -= float(np.add.reduce(log_std)) + a.shape[-1] * _HALF_LOG_2PI
    return logp, z


def gaussian_log_prob_grads(z: np.ndarray, log_std: np.ndarray, dlogp: np.ndarray):
    """Given dL/dlog_pi[B], return dL/dmu[B, A] and dL/dlog_std[A].

    d log_pi / d mu_i = z_i / sigma_i;   d log_pi / d log_sigma_i = z_i^2 - 1.
    """
    dz = z * dlogp[:, None]
    dlog_std = np.add.reduce(dz * z, axis=0)
    dlog_std -= np.add.reduce(dlogp)
    dz *= np.exp(-log_std)
    return dz, dlog_std


def gaussian_entropy(log_std: np.ndarray) -> float:
    """H[pi] = sum_i (1/2 + log sqrt(2 pi) + log sigma_i); d H / d log_sigma_i = 1."""
    return float(np.add.reduce(log_std)) + log_std.shape[-1] * (0.5 + _HALF_LOG_2PI)
