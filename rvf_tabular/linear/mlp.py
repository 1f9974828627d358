"""A small tanh MLP regressor with manual backprop and Adam, for the frozen "pretrained" features.

``y = w3 . h2 + b3``, ``h2 = tanh(h1 W2 + b2)``, ``h1 = tanh(z W1 + b1)``; loss
``L = mean_i (y_i - t_i)^2``. ``gradients`` is checked against central finite differences in the
tests. Parameters are a dict of float64 arrays.
"""
from __future__ import annotations

import numpy as np

__all__ = ["init_params", "hidden", "forward", "loss_and_gradients", "adam_step", "fit"]


def init_params(rng: np.random.Generator, n_in: int, hidden_units: int) -> dict:
    """Glorot-uniform weights, zero biases."""
    def glorot(a, b):
        lim = np.sqrt(6.0 / (a + b))
        return rng.uniform(-lim, lim, (a, b))
    return {"W1": glorot(n_in, hidden_units), "b1": np.zeros(hidden_units),
            "W2": glorot(hidden_units, hidden_units), "b2": np.zeros(hidden_units),
            "w3": glorot(hidden_units, 1)[:, 0], "b3": np.zeros(())}


def hidden(params: dict, z: np.ndarray) -> np.ndarray:
    """Last hidden layer ``h2 (n, H)`` for inputs ``z (n, n_in)``."""
    h1 = np.tanh(z @ params["W1"] + params["b1"])
    return np.tanh(h1 @ params["W2"] + params["b2"])


def forward(params: dict, z: np.ndarray):
    """``(y, cache)`` with ``y (n,)`` the prediction."""
    h1 = np.tanh(z @ params["W1"] + params["b1"])
    h2 = np.tanh(h1 @ params["W2"] + params["b2"])
    return h2 @ params["w3"] + params["b3"], (z, h1, h2)


def loss_and_gradients(params: dict, z: np.ndarray, t: np.ndarray):
    """``L = mean (y - t)^2`` and ``dL/dparams`` by backprop through the two tanh layers."""
    y, (z, h1, h2) = forward(params, z)
    n = z.shape[0]
    dy = 2.0 * (y - t) / n                         # dL/dy
    g = {"w3": h2.T @ dy, "b3": np.asarray(dy.sum())}
    da2 = np.outer(dy, params["w3"]) * (1.0 - h2**2)  # through tanh: d tanh(a) = 1 - tanh(a)^2
    g["W2"], g["b2"] = h1.T @ da2, da2.sum(axis=0)
    da1 = (da2 @ params["W2"].T) * (1.0 - h1**2)
    g["W1"], g["b1"] = z.T @ da1, da1.sum(axis=0)
    return float(np.mean((y - t) ** 2)), g


def adam_step(params, grads, state, lr, b1=0.9, b2=0.999, eps=1e-8):
    """One Adam update (Kingma & Ba 2015), in place on ``params``; ``state`` holds m, v and the count."""
    state["t"] = state.get("t", 0) + 1
    for k in params:
        m = state.setdefault("m_" + k, np.zeros_like(params[k]))
        v = state.setdefault("v_" + k, np.zeros_like(params[k]))
        m *= b1
        m += (1 - b1) * grads[k]
        v *= b2
        v += (1 - b2) * grads[k] ** 2
        mhat = m / (1 - b1 ** state["t"])
        vhat = v / (1 - b2 ** state["t"])
        params[k] = params[k] - lr * mhat / (np.sqrt(vhat) + eps)


def fit(z, t, rng, *, hidden_units: int, steps: int, batch: int, lr: float):
    """Minibatch Adam on ``L``; returns ``(params, losses)`` with the full-data loss before and after."""
    params = init_params(rng, z.shape[1], hidden_units)
    state: dict = {}
    losses = [loss_and_gradients(params, z, t)[0]]
    n = z.shape[0]
    for _ in range(int(steps)):
        idx = rng.integers(0, n, min(batch, n))
        _, g = loss_and_gradients(params, z[idx], t[idx])
        adam_step(params, g, state, lr)
    losses.append(loss_and_gradients(params, z, t)[0])
    return params, losses
