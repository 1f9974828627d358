"""Dense tanh MLPs with hand-written backpropagation, living in one flat parameter vector.

Every parameter of an agent (actor, log std, critic, ...) is a view into one contiguous vector
``FlatParams.data``; every gradient a view into ``FlatParams.grad`` with the same layout. That makes
Adam, global-norm clipping and checkpoints one array operation each, and lets a parameter *group*
(an Adam group with its own learning rate and clip) be a contiguous slice.

Shapes: a batch is ``x[B, n_in]``; a dense layer is ``y = x @ W + b`` with ``W[n_in, n_out]``.
The code is dtype-generic: training runs in float32 (as the PyTorch reference), gradient checks in
float64 with the same functions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

SQRT2 = math.sqrt(2.0)          # orthogonal-init gain of tanh hidden layers

__all__ = ["orthogonal_init", "ParamLayout", "FlatParams", "MLP", "FusedMLPs"]


# ----------------------------------------------------------------------------------------- init
def orthogonal_init(rng: np.random.Generator, n_in: int, n_out: int, gain: float,
                    dtype=np.float64) -> np.ndarray:
    """Orthogonal weights W[n_in, n_out] scaled by ``gain`` (torch.nn.init.orthogonal_ semantics).

    Q from the QR decomposition of a standard normal (n_out, n_in) matrix (transposed when it is wide),
    with columns sign-corrected by sign(diag(R)) so that Q is Haar-distributed; W = gain * Q^T.
    """
    rows, cols = n_out, n_in
    a = rng.standard_normal((rows, cols))
    if rows < cols:
        a = a.T
    q, r = np.linalg.qr(a)
    q = q * np.sign(np.diag(r))
    if rows < cols:
        q = q.T
    return (gain * q).T.astype(dtype)


# ------------------------------------------------------------------------------ flat parameters
@dataclass
class ParamLayout:
    """Declares named parameter arrays (in order) and the Adam group each belongs to.

    Groups must be contiguous runs of declarations, so a group is one slice of the flat vector.
    """
    entries: list = field(default_factory=list)   # (name, shape, group)

    def add(self, name: str, shape: Sequence[int], group: str = "main") -> str:
        if any(e[0] == name for e in self.entries):
            raise ValueError(f"name must be unique in the layout, got duplicate {name!r}")
        self.entries.append((name, tuple(int(s) for s in shape), group))
        return name

    def allocate(self, dtype=np.float32) -> "FlatParams":
        return FlatParams(self, dtype)


class FlatParams:
    """One flat parameter vector ``data`` and its gradient ``grad``, with named reshaped views.

    Views stay valid for the object's lifetime: load new values with ``data[...] = x``, never by
    rebinding ``data``.
    """

    def __init__(self, layout: ParamLayout, dtype=np.float32):
        self.dtype = np.dtype(dtype)
        self.names: list[str] = []
        self.slices: dict[str, slice] = {}
        self.shapes: dict[str, tuple] = {}
        self.group_slices: dict[str, slice] = {}
        offset, seen_groups, current = 0, [], None
        for name, shape, group in layout.entries:
            size = int(np.prod(shape)) if shape else 1
            if group != current:
                if group in seen_groups:
                    raise ValueError(f"parameter group {group!r} must be contiguous in the layout "
                                     f"(declare all of its parameters one after another)")
                seen_groups.append(group)
                current = group
                self.group_slices[group] = slice(offset, offset)
            self.names.append(name)
            self.slices[name] = slice(offset, offset + size)
            self.shapes[name] = shape
            offset += size
            g = self.group_slices[group]
            self.group_slices[group] = slice(g.start, offset)
        self.size = offset
        self.data = np.zeros(offset, dtype=self.dtype)
        self.grad = np.zeros(offset, dtype=self.dtype)

    def view(self, name: str) -> np.ndarray:
        """The parameter ``name`` as a reshaped view into ``data``."""
        return self.data[self.slices[name]].reshape(self.shapes[name])

    def grad_view(self, name: str) -> np.ndarray:
        """The gradient of ``name`` as a reshaped view into ``grad``."""
        return self.grad[self.slices[name]].reshape(self.shapes[name])

    def prefix_slice(self, prefix: str) -> slice:
        """The contiguous slice covering every parameter whose name starts with ``prefix``."""
        sl = [self.slices[n] for n in self.names if n.startswith(prefix)]
        if not sl:
            raise ValueError(f"prefix must match a parameter name, got {prefix!r}")
        return slice(min(s.start for s in sl), max(s.stop for s in sl))


# ----------------------------------------------------------------------------------------- MLP
class MLP:
    """Tanh MLP ``sizes[0] -> ... -> sizes[-1]``, linear output, weights as views into FlatParams.

    Forward: h_0 = x, h_{l+1} = tanh(h_l W_l + b_l) for hidden layers, y = h_L W_L + b_L.
    Backward by the chain rule (a dense layer: dW = h^T dy, db = sum dy, dh = dy W^T; tanh:
    dz = dh (1 - h^2)); gradients are *written* (not accumulated) into the grad views.
    """

    def __init__(self, layout: ParamLayout, prefix: str, sizes: Sequence[int], group: str = "main"):
        if len(sizes) < 2 or any(int(s) < 1 for s in sizes):
            raise ValueError(f"sizes must be >= 2 positive layer widths, got {list(sizes)}")
        self.prefix, self.sizes = prefix, [int(s) for s in sizes]
        self.n_layers = len(self.sizes) - 1
        for i in range(self.n_layers):
            layout.add(f"{prefix}/W{i}", (self.sizes[i], self.sizes[i + 1]), group)
            layout.add(f"{prefix}/b{i}", (self.sizes[i + 1],), group)
        self.W = self.b = self.gW = self.gb = None

    def bind(self, params: FlatParams) -> "MLP":
        """Attach to the allocated flat vector (views for weights and gradients)."""
        n = range(self.n_layers)
        self.W = [params.view(f"{self.prefix}/W{i}") for i in n]
        self.b = [params.view(f"{self.prefix}/b{i}") for i in n]
        self.gW = [params.grad_view(f"{self.prefix}/W{i}") for i in n]
        self.gb = [params.grad_view(f"{self.prefix}/b{i}") for i in n]
        self.slice = params.prefix_slice(self.prefix + "/")
        return self

    def init(self, rng: np.random.Generator, gains: Sequence[float], bias: float = 0.0) -> None:
        """Orthogonal weights with one gain per layer, constant biases (CleanRL's ``layer_init``)."""
        if len(gains) != self.n_layers:
            raise ValueError(f"gains must have one entry per layer ({self.n_layers}), got {list(gains)}")
        for i, g in enumerate(gains):
            self.W[i][...] = orthogonal_init(rng, self.sizes[i], self.sizes[i + 1], g, self.W[i].dtype)
            self.b[i][...] = bias

    def forward(self, x: np.ndarray):
        """y = MLP(x) for x[B, n_in]; returns (y[B, n_out], cache of layer inputs for backward)."""
        hs = [x]
        h = x
        for i in range(self.n_layers - 1):
            h = h @ self.W[i]
            h += self.b[i]
            np.tanh(h, out=h)
            hs.append(h)
        y = h @ self.W[-1]
        y += self.b[-1]
        return y, hs

    def backward(self, hs: list, dy: np.ndarray, need_dx: bool = False, scale: float = 1.0):
        """Write scale * dL/dparams into the grad views given dy = dL/dy[B, n_out]; return dL/dx or None."""
        if scale != 1.0:
            dy = dy * scale
        for i in range(self.n_layers - 1, -1, -1):
            np.matmul(hs[i].T, dy, out=self.gW[i])
            np.add.reduce(dy, axis=0, out=self.gb[i])
            if i == 0 and not need_dx:
                return None
            if dy.shape[1] == 1:           # an outer product: the same numbers as the matmul, 3x faster
                dh = dy * self.W[i].T
            else:
                dh = dy @ self.W[i].T
            if i > 0:
                d = np.multiply(hs[i], hs[i])
                np.subtract(1.0, d, out=d)
                dh *= d                    # tanh'(z) = 1 - tanh(z)^2
            dy = dh
        return dy


class FusedMLPs:
    """Several same-depth tanh MLPs on the same input, evaluated as one block MLP.

    During a rollout the parameters are fixed, so the actor and the critic's networks are packed
    once per iteration into block matrices (first layer side by side, deeper layers block-diagonal):
    one matmul chain per environment step instead of one per network. ``forward1`` returns the
    concatenated outputs, the networks' in the given order.
    """

    def __init__(self, mlps: Sequence[MLP]):
        depth = {m.n_layers for m in mlps}
        inputs = {m.sizes[0] for m in mlps}
        if len(depth) != 1 or len(inputs) != 1:
            raise ValueError(f"mlps must share depth and input size, got sizes {[m.sizes for m in mlps]}")
        self.mlps = list(mlps)
        self.n_layers = depth.pop()
        self.refresh()

    def refresh(self) -> None:
        """Rebuild the block matrices from the current parameters (call after each update)."""
        self.W, self.b = [], []
        for i in range(self.n_layers):
            b = np.concatenate([m.b[i] for m in self.mlps])
            if i == 0:
                W = np.concatenate([m.W[0] for m in self.mlps], axis=1)
            else:
                rows = sum(m.sizes[i] for m in self.mlps)
                cols = sum(m.sizes[i + 1] for m in self.mlps)
                W = np.zeros((rows, cols), dtype=self.mlps[0].W[i].dtype)
                r = c = 0
                for m in self.mlps:
                    W[r:r + m.sizes[i], c:c + m.sizes[i + 1]] = m.W[i]
                    r, c = r + m.sizes[i], c + m.sizes[i + 1]
            self.W.append(W)
            self.b.append(b)

    def forward1(self, x: np.ndarray) -> np.ndarray:
        """Concatenated outputs of all networks for one observation x[n_in] (or a batch)."""
        h = x
        for i in range(self.n_layers - 1):
            h = h @ self.W[i]
            h += self.b[i]
            np.tanh(h, out=h)
        y = h @ self.W[-1]
        y += self.b[-1]
        return y
