"""Adam with parameter groups over a flat parameter vector, and global gradient-norm clipping.

Both follow PyTorch bit for bit in their formulas (``torch.optim.Adam``, ``clip_grad_norm_``),
since the reference PPO uses them: Adam's eps is added to sqrt(v_hat) after the bias correction,
and the clip factor is max_norm / (norm + 1e-6), applied only when it is below 1.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

__all__ = ["global_norm", "clip_by_global_norm", "ParamGroup", "Adam"]


def global_norm(g: np.ndarray) -> float:
    """||g||_2 over every element of the (flat) gradient."""
    return float(np.sqrt(np.dot(g, g)))


def clip_by_global_norm(g: np.ndarray, max_norm: float) -> float:
    """In place: g <- g * min(1, max_norm / (||g||_2 + 1e-6)). Returns the norm before clipping."""
    norm = global_norm(g)
    coef = max_norm / (norm + 1e-6)
    if coef < 1.0:
        g *= coef
    return norm


@dataclass
class ParamGroup:
    """A contiguous slice of the flat vector with its own learning rate and (optional) grad clip.

    ``lr`` is the current rate; ``base_lr`` the initial one (linear annealing sets lr = frac*base_lr).
    """
    name: str
    sl: slice
    lr: float
    max_grad_norm: Optional[float] = None
    base_lr: Optional[float] = None

    def __post_init__(self):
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
    Before the update each group's gradient slice is clipped to its own global norm (if set).
    """

    def __init__(self, size: int, groups: Sequence[ParamGroup], betas=(0.9, 0.999), eps: float = 1e-5,
                 dtype=np.float32):
        self.groups = list(groups)
        self.b1, self.b2 = float(betas[0]), float(betas[1])
        self.eps = float(eps)
        self.m = np.zeros(size, dtype=dtype)
        self.v = np.zeros(size, dtype=dtype)
        self.t = 0
        self._tmp = [np.empty(g.sl.stop - g.sl.start, dtype=dtype) for g in self.groups]
        covered = np.zeros(size, dtype=int)
        for g in self.groups:
            covered[g.sl] += 1
        if covered.max(initial=0) > 1:
            raise ValueError("groups must not overlap")

    def set_lr_fraction(self, frac: float) -> None:
        """Linear annealing: every group's lr <- frac * base_lr."""
        for g in self.groups:
            g.lr = frac * g.base_lr

    def step(self, params: np.ndarray, grad: np.ndarray) -> dict:
        """Clip each group's gradient, then one Adam step in place. Returns the pre-clip norms."""
        self.t += 1
        bc1 = 1.0 - self.b1 ** self.t
        bc2_sqrt = math.sqrt(1.0 - self.b2 ** self.t)
        norms = {}
        for g, tmp in zip(self.groups, self._tmp):
            sl = g.sl
            gr = grad[sl]
            if g.max_grad_norm is not None:
                norms[g.name] = clip_by_global_norm(gr, g.max_grad_norm)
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
            tmp *= g.lr / bc1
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
