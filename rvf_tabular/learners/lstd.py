"""LSTD(lambda) (Boyan 2002) as a step learner: the statistics of every episode so far, solved after each.

``z_t = gamma lambda_t z_{t-1} + x_t``, ``A = sum_t z_t (x_t - gamma_{t+1} x_{t+1})^T``,
``b = sum_t z_t r_{t+1}``, ``w = A^+ b`` after each episode (``lam`` per state, as a trace learner's).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["lstd_accumulate", "lstd_lambda_stream"]


@dataclass
class LSTDCarry:
    """The weights ``theta``, the trace ``e`` and the statistics ``A (B, F, F)``, ``b (B, F)``."""

    theta: np.ndarray
    e: np.ndarray
    A: np.ndarray
    b: np.ndarray


def lstd_accumulate(A, b, z, x, r, discount, x_next, decay, active):
    """LSTD(lambda) statistics (Boyan 2002): ``z_t = gamma lambda_t z_{t-1} + x_t``,
    ``A <- A + z_t (x_t - discount x_{t+1})^T``, ``b <- b + z_t r_{t+1}`` on active rows.
    ``A (B, F, F)`` (updated in place), ``b, z (B, F)``, ``decay = gamma lambda_t (B,)``. Returns ``(A, b, z)``."""
    z = decay[:, None] * z + x
    zm = np.where(active[:, None], z, 0.0)
    A += np.einsum("bf,bg->bfg", zm, x - discount[:, None] * x_next)
    return A, b + zm * r[:, None], z


def lstd_lambda_stream(hyper, B, gamma):
    """LSTD(lambda) (``lstd_accumulate``): after each episode ``w = A^+ b`` (minimum-norm least-squares
    solution, ``numpy.linalg.pinv``) of the statistics of all episodes so far; ``w0`` before any."""
    decay, r_ = gamma * hyper["lam"], np.arange(B)

    def init(th, om):
        F = th.shape[1]
        return LSTDCarry(th, np.zeros((B, F)), np.zeros((B, F, F)), np.zeros((B, F)))

    def step(c, x, r, d, xn, start, active, s, end):
        z = np.where(start[:, None], 0.0, c.e)
        c.A, c.b, c.e = lstd_accumulate(c.A, c.b, z, x, r, d, xn, decay[r_, s], active)
        rows = np.flatnonzero(end & active)
        if rows.size:
            c.theta = c.theta.copy()
            c.theta[rows] = np.einsum("bfg,bg->bf", np.linalg.pinv(c.A[rows]), c.b[rows])
        return c
    return init, step
