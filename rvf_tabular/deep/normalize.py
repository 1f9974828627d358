"""Running normalisation of observations and rewards, as gymnasium's wrappers do it for CleanRL.

Semantics copied from ``gymnasium.wrappers.NormalizeObservation`` / ``NormalizeReward`` (and the
clipping ``TransformObservation`` / ``TransformReward`` that CleanRL puts after them), with the same
floating-point operations in the same order, so the numbers are bit-identical to the wrappers
(tests/test_deep_normalize.py checks this against gymnasium itself). Written here rather than used
as wrappers so that (a) their statistics are plain arrays that a checkpoint saves and restores,
(b) the per-step cost is a handful of NumPy ops (the reward path is pure Python floats), and
(c) sensor noise can be added after normalisation.

Two quirks of the reference are kept on purpose:
- the observation statistics are updated with every observation the env returns, including the
  final observation of an episode and the first one after a reset;
- the discounted return used for reward scaling is reset by termination only, not by truncation.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["RunningMeanStd", "ObservationNormalizer", "RewardScaler"]


class RunningMeanStd:
    """Mean and variance of a stream (parallel/Chan et al. update), initial count 1e-4.

    Merging a batch (mean_b, var_b, n_b) into (mean, var, n), with d = mean_b - mean, N = n + n_b:
    mean' = mean + d n_b / N;  var' = (var n + var_b n_b + d^2 n n_b / N) / N;  n' = N.
    """

    def __init__(self, shape=(), epsilon: float = 1e-4):
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = float(epsilon)

    def update(self, x: np.ndarray) -> None:
        """Merge a batch x[n, *shape] (gymnasium's ``RunningMeanStd.update``)."""
        x = np.asarray(x, dtype=np.float64)
        b_mean, b_var, b_count = np.mean(x, axis=0), np.var(x, axis=0), x.shape[0]
        delta = b_mean - self.mean
        tot = self.count + b_count
        self.mean = self.mean + delta * b_count / tot
        m2 = self.var * self.count + b_var * b_count + np.square(delta) * self.count * b_count / tot
        self.var = m2 / tot
        self.count = tot

    def update1(self, x: np.ndarray) -> None:
        """Merge one sample: the batch update with n_b = 1, var_b = 0 (same float ops, fewer calls)."""
        tot = self.count + 1.0
        delta = x - self.mean
        self.mean = self.mean + delta / tot
        self.var = (self.var * self.count + np.square(delta) * self.count / tot) / tot
        self.count = tot

    def state(self) -> dict:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load(self, d: dict) -> None:
        self.mean = np.array(d["mean"], dtype=np.float64).reshape(self.mean.shape)
        self.var = np.array(d["var"], dtype=np.float64).reshape(self.var.shape)
        self.count = float(d["count"])


class ObservationNormalizer:
    """o_hat = clip((o - mean) / sqrt(var + 1e-8), -clip, clip), statistics updated with o first."""

    def __init__(self, shape, clip: float = 10.0, epsilon: float = 1e-8):
        self.rms = RunningMeanStd(shape)
        self.clip, self.epsilon = float(clip), float(epsilon)
        self.update = True

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        rms = self.rms
        if self.update:
            rms.update1(obs)
        z = obs - rms.mean
        z /= np.sqrt(rms.var + self.epsilon)
        np.maximum(z, -self.clip, out=z)                 # np.clip, without its Python-level overhead
        return np.minimum(z, self.clip, out=z)


class RewardScaler:
    """r_hat = clip(r / sqrt(Var[G] + 1e-8), -clip, clip), where G <- gamma G (1 - terminated) + r.

    The running variance is of the discounted return G, tracked with RunningMeanStd (scalar, in
    Python floats: identical IEEE operations to the NumPy version, ~20x cheaper per step).
    """

    def __init__(self, gamma: float, clip: float = 10.0, epsilon: float = 1e-8):
        self.gamma, self.clip, self.epsilon = float(gamma), float(clip), float(epsilon)
        self.ret = 0.0
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4
        self.update = True

    def __call__(self, reward: float, terminated: bool) -> float:
        self.ret = self.ret * self.gamma * (1 - terminated) + float(reward)
        if self.update:
            tot = self.count + 1.0
            delta = self.ret - self.mean
            self.mean = self.mean + delta / tot
            self.var = (self.var * self.count + delta * delta * self.count / tot) / tot
            self.count = tot
        r = float(reward) / math.sqrt(self.var + self.epsilon)
        return min(max(r, -self.clip), self.clip)

    def state(self) -> dict:
        return {"ret": self.ret, "mean": self.mean, "var": self.var, "count": self.count}

    def load(self, d: dict) -> None:
        self.ret, self.mean = float(d["ret"]), float(d["mean"])
        self.var, self.count = float(d["var"]), float(d["count"])
