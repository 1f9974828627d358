"""Adam with parameter groups over a flat parameter vector, and global gradient-norm clipping.

Both follow PyTorch bit for bit in their formulas (``torch.optim.Adam``, ``clip_grad_norm_``),
since the reference PPO uses them: Adam's eps is added to sqrt(v_hat) after the bias correction,
and the clip factor is max_norm / (norm + 1e-6), applied only when it is below 1.

Two ways to clip, as the two PPO codes R-PPO is compared with do it:
* per group (``ParamGroup.max_grad_norm``): each group's slice is clipped to its own norm;
* jointly (``Adam(joint_max_grad_norm=...)``): one norm over every group, ||g|| = sqrt(sum_groups
  ||g_group||^2) (torch's ``clip_grad_norm_`` over all parameters), and one factor for all of them.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

__all__ = ["global_norm", "clip_by_global_norm", "ParamGroup", "Adam", "RMSprop", "SCHEDULES"]

SCHEDULES = ("own", "main", "constant")


def global_norm(*parts: np.ndarray) -> float:
    """||g||_2 over every element of the given (flat) gradient slices: sqrt(sum_k <g_k, g_k>).

    Each slice's sum of squares is taken in its own dtype and added in float64, so a slice of exact
    zeros leaves the norm of the others bit for bit unchanged.
    """
    return math.sqrt(sum(float(np.dot(g, g)) for g in parts))


def clip_by_global_norm(*parts: np.ndarray, max_norm: float) -> float:
    """In place: g_k <- g_k * min(1, max_norm / (||g||_2 + 1e-6)) for every slice, one norm over all.

    Returns the norm before clipping.
    """
    norm = global_norm(*parts)
    coef = max_norm / (norm + 1e-6)
    if coef < 1.0:
        for g in parts:
            g *= coef
    return norm


@dataclass
class ParamGroup:
    """A contiguous slice of the flat vector with its own learning rate and (optional) grad clip.

    ``lr`` is the current rate; ``base_lr`` the initial one. ``schedule`` says what linear annealing
    (``Adam.set_lr_fraction``) does to it: ``"own"`` lr = frac * base_lr, ``"main"`` lr = frac *
    (the first group's base_lr), as pytorch-a2c-ppo-acktr's schedule sets every group, ``"constant"``
    leaves it at base_lr.
    """
    name: str
    sl: slice
    lr: float
    max_grad_norm: Optional[float] = None
    base_lr: Optional[float] = None
    schedule: str = "own"

    def __post_init__(self):
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule of group {self.name!r} must be one of {SCHEDULES}, got {self.schedule!r}")
        if not self.lr > 0:
            raise ValueError(f"lr of group {self.name!r} must be > 0, got {self.lr}")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            raise ValueError(f"max_grad_norm of group {self.name!r} must be > 0 or None, "
                             f"got {self.max_grad_norm}")
        if self.base_lr is None:
            self.base_lr = self.lr


class Adam:
    """Adam (Kingma & Ba) over groups of a flat parameter vector, one shared step counter.

    m <- b1 m + (1-b1) g;  v <- b2 v + (1-b2) g^2;
    p <- p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps).
    Before the update the gradient is clipped: first jointly over all groups if
    ``joint_max_grad_norm`` is set, then each group's slice to its own norm (if set).
    """

    state_prefix = "adam"                                  # checkpoint keys adam_m, adam_v, adam_t, adam_lr

    def __init__(self, size: int, groups: Sequence[ParamGroup], betas=(0.9, 0.999), eps: float = 1e-5,
                 dtype=np.float32, joint_max_grad_norm: Optional[float] = None):
        if joint_max_grad_norm is not None and not joint_max_grad_norm > 0:
            raise ValueError(f"joint_max_grad_norm must be > 0 or None, got {joint_max_grad_norm}")
        self.joint_max_grad_norm = joint_max_grad_norm
        self.groups = list(groups)
        self.b1, self.b2 = float(betas[0]), float(betas[1])
        self.eps = float(eps)
        self.m = np.zeros(size, dtype=dtype)
        self.v = np.zeros(size, dtype=dtype)
        self.t = 0
        covered = np.zeros(size, dtype=int)
        for g in self.groups:
            covered[g.sl] += 1
        if covered.max(initial=0) > 1:
            raise ValueError("groups must not overlap")
        self._runs = _runs(covered > 0)                    # the groups' slices, adjacent ones merged
        self._rate = np.zeros(size, dtype=dtype)           # per parameter: its group's lr / (1 - b1^t)
        self._tmp = np.empty(size, dtype=dtype)

    def set_lr_fraction(self, frac: float) -> None:
        """Linear annealing: each group's lr <- frac * base_lr (or as its ``schedule`` says)."""
        main = self.groups[0].base_lr
        for g in self.groups:
            if g.schedule == "own":
                g.lr = frac * g.base_lr
            elif g.schedule == "main":
                g.lr = frac * main


    def step(self, params: np.ndarray, grad: np.ndarray) -> dict:
        """Clip the gradient (jointly, then each group's own clip), then one Adam step in place.

        The moments are updated in one pass over each run of adjacent groups, every parameter scaled
        by its own group's lr (the same numbers as one pass per group, in fewer array operations).
        Returns the pre-clip norms.
        """
        self.t += 1
        bc1 = 1.0 - self.b1 ** self.t
        bc2_sqrt = math.sqrt(1.0 - self.b2 ** self.t)
        norms = {}
        if self.joint_max_grad_norm is not None:
            norms["joint"] = clip_by_global_norm(*(grad[g.sl] for g in self.groups),
                                                 max_norm=self.joint_max_grad_norm)
        for g in self.groups:
            if g.max_grad_norm is not None:
                norms[g.name] = clip_by_global_norm(grad[g.sl], max_norm=g.max_grad_norm)
            self._rate[g.sl] = g.lr / bc1
        for sl in self._runs:
            gr, tmp = grad[sl], self._tmp[sl]
            m, v = self.m[sl], self.v[sl]
            m *= self.b1                                   # m <- b1 m + (1 - b1) g
            np.multiply(gr, 1.0 - self.b1, out=tmp)
            m += tmp
            v *= self.b2                                   # v <- b2 v + (1 - b2) g^2
            np.multiply(gr, gr, out=tmp)
            tmp *= 1.0 - self.b2
            v += tmp
            np.sqrt(v, out=tmp)                            # denom = sqrt(v) / sqrt(1 - b2^t) + eps
            tmp /= bc2_sqrt
            tmp += self.eps
            np.divide(m, tmp, out=tmp)
            tmp *= self._rate[sl]                          # lr / (1 - b1^t)
            params[sl] -= tmp
        return norms

    def state_dict(self) -> dict:
        return {"m": self.m.copy(), "v": self.v.copy(), "t": self.t,
                "lr": [g.lr for g in self.groups]}

    def load_state_dict(self, d: dict) -> None:
        self.m[...] = d["m"]
        self.v[...] = d["v"]
        self.t = int(d["t"])
        for g, lr in zip(self.groups, d["lr"]):
            g.lr = float(lr)


def _runs(mask: np.ndarray) -> list:
    """The maximal runs of True in a boolean vector, as slices in order."""
    edges = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8)))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


class RMSprop:
    """RMSprop over groups of a flat vector, as torch.optim.RMSprop (centered=False, momentum=0).

    Checkpoint keys rms_v, rms_t, rms_lr (``state_prefix``).

    v <- alpha v + (1 - alpha) g^2;   p <- p - lr g / (sqrt(v) + eps).
    The gradient is first clipped jointly over all groups if ``joint_max_grad_norm`` is set (torch's
    ``clip_grad_norm_``), then each group to its own ``max_grad_norm`` if set.
    """

    def __init__(self, size: int, groups: Sequence[ParamGroup], alpha: float = 0.99, eps: float = 1e-5,
                 dtype=np.float32, joint_max_grad_norm: Optional[float] = None):
        if not 0.0 <= alpha < 1.0:
            raise ValueError(f"alpha must be in [0, 1), got {alpha!r}")
        if not eps > 0:
            raise ValueError(f"eps must be > 0, got {eps!r}")
        if joint_max_grad_norm is not None and not joint_max_grad_norm > 0:
            raise ValueError(f"joint_max_grad_norm must be > 0 or None, got {joint_max_grad_norm}")
        self.groups, self.alpha, self.eps = list(groups), float(alpha), float(eps)
        self.joint_max_grad_norm = joint_max_grad_norm
        self.v = np.zeros(size, dtype=dtype)
        self.t = 0

    set_lr_fraction = Adam.set_lr_fraction        # the same linear schedule as Adam's

    def step(self, params: np.ndarray, grad: np.ndarray) -> dict:
        """Clip, then one RMSprop step in place. Returns the pre-clip norms ("joint" / group names)."""
        self.t += 1
        norms = {}
        if self.joint_max_grad_norm is not None:
            norms["joint"] = clip_by_global_norm(*(grad[g.sl] for g in self.groups),
                                                 max_norm=self.joint_max_grad_norm)
        for g in self.groups:
            gr = grad[g.sl]
            if g.max_grad_norm is not None:
                norms[g.name] = clip_by_global_norm(gr, max_norm=g.max_grad_norm)
            v = self.v[g.sl]
            v *= self.alpha
            v += (1.0 - self.alpha) * (gr * gr)
            params[g.sl] -= g.lr * (gr / (np.sqrt(v) + self.eps))
        return norms

    state_prefix = "rms"

    def state_dict(self) -> dict:
        return {"v": self.v.copy(), "t": self.t, "lr": [g.lr for g in self.groups]}

    def load_state_dict(self, d: dict) -> None:
        self.v[...] = d["v"]
        self.t = int(d["t"])
        for g, lr in zip(self.groups, d["lr"]):
            g.lr = float(lr)
