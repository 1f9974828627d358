"""Fixed features of the CartPole state for a linear value function ``V(s) = theta . x(s)``.

Every feature map is a frozen dataclass, called on ``(..., 4)`` float64 states and returning
``(..., F)`` float64 features, with ``n_features`` and ``config()``. All start from the normalised
state ``z = clip((s + b) / 2b, 0, 1)`` in ``[0, 1]^4`` (``normalise_state``), with half-widths ``b``
(``STATE_BOUNDS``): the track and angle limits at which CartPole terminates for ``x`` and
``theta``, and for the velocities about the 0.1% / 99.9% quantiles of the default policy's
on-policy states (beyond them the state is clipped).

* ``FourierBasis(order)``: ``x_c(s) = cos(pi c . z)`` for every ``c`` in ``{0..order}^4`` (Konidaris
  et al. 2011), ``(order + 1)^4`` features in ``[-1, 1]``, the first (``c = 0``) the constant 1.
* ``TileCoding(tilings, tiles)``: ``tilings`` grids of ``tiles`` intervals per dimension, offset by
  ``(1, 3, 5, 7) / tilings`` of a tile (Sutton & Barto, section 9.5.4); binary, exactly ``tilings``
  ones per state, ``tilings (tiles + 1)^4`` features.
* ``MLPFeatures``: the last hidden layer (plus a constant 1) of a small tanh MLP trained to regress
  Monte Carlo returns on separate data and then frozen (``train_mlp_features``), in the spirit of the
  paper's "pretrained network"; features in ``(-1, 1)``.

Partial observability (``Observation``): the learner sees ``o = observe(s)`` instead of ``s``, with
the velocities hidden (set to 0, so every feature is a function of ``(x, theta)`` alone) or with
Gaussian sensor noise of standard deviation ``sigma`` added to the normalised state ``z`` (then
clipped to ``[0, 1]``). ``observe_stream`` gives a whole ``TransitionStream`` one observation per
time step, so ``x_{t+1}`` of one transition is ``x_t`` of the next.

Step sizes (``mean_squared_norm``): what sets the speed and the stability of a linear TD update is
``alpha * ||x||^2`` (Sutton & Barto, eq. 9.19). The paper's rates were tuned on the network features,
whose 32 tanh units sit near +-1 (``E_mu ||x||^2`` about 29 here); on another basis they are used as
``alpha * min(1, REFERENCE_SQUARED_NORM / E_mu ||x||^2)`` (``REFERENCE_SQUARED_NORM = 32``), so that
no rate of the grid moves the value more per step than it does on the network features: a quarter
of the rate on the order-3 Fourier basis (``E ||x||^2`` = 128), the rate itself on 8 tilings
(exactly 8; scaling it up fourfold made RTD diverge there).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from . import mlp as mlp_lib
from ..processes.sampling import TransitionStream

__all__ = ["STATE_BOUNDS", "MAX_FEATURES", "FEATURE_KINDS", "normalise_state", "FourierBasis",
           "TileCoding", "MLPFeatures", "train_mlp_features",
           "Observation", "observe_stream", "mean_squared_norm", "REFERENCE_SQUARED_NORM"]

STATE_BOUNDS = (2.4, 2.5, 12 * 2 * np.pi / 360, 2.0)  # half-widths for x, x_dot, theta, theta_dot
MAX_FEATURES = 8192  # beyond this the dense (samples, F) learner updates get slow and memory-hungry
FEATURE_KINDS = ("fourier", "tiles", "mlp")
_TILE_DISPLACEMENT = np.array([1, 3, 5, 7])
REFERENCE_SQUARED_NORM = 32.0  # the squared norm the paper's rates are taken to be tuned for (network features)


def normalise_state(states: np.ndarray, bounds=STATE_BOUNDS) -> np.ndarray:
    """``z = clip((s + b) / (2 b), 0, 1)`` per state variable: ``(..., 4)`` -> ``(..., 4)`` in ``[0, 1]``."""
    states = np.asarray(states, dtype=np.float64)
    if states.shape[-1] != 4:
        raise ValueError(f"states must have a last axis of length 4, got shape {states.shape}")
    b = np.asarray(bounds, dtype=np.float64)
    return np.clip((states + b) / (2.0 * b), 0.0, 1.0)


def _check_int(name, value, lo, hi=None):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo or (hi is not None and value > hi):
        rng = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValueError(f"{name} must be an integer in {rng}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class FourierBasis:
    """Full Fourier basis of order ``n``: ``x_c(s) = cos(pi c . z(s))``, ``c in {0..n}^4``."""

    order: int = 3
    coefficients: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        max_order = 1
        while (max_order + 2) ** 4 <= MAX_FEATURES:
            max_order += 1
        if isinstance(self.order, bool) or not isinstance(self.order, (int, np.integer)) \
                or not 1 <= self.order <= max_order:
            raise ValueError(f"order must be an integer in [1, {max_order}] (the Fourier basis has "
                             f"(order + 1)^4 features, at most {MAX_FEATURES}), got {self.order!r}")
        C = np.array(list(itertools.product(range(self.order + 1), repeat=4)), dtype=np.float64)
        object.__setattr__(self, "coefficients", C)

    @property
    def n_features(self) -> int:
        return self.coefficients.shape[0]

    def __call__(self, states):
        return np.cos(np.pi * (normalise_state(states) @ self.coefficients.T))

    def config(self) -> dict:
        return {"kind": "fourier", "order": self.order, "n_features": self.n_features,
                "state_bounds": list(STATE_BOUNDS)}


@dataclass(frozen=True)
class TileCoding:
    """``tilings`` offset grids over ``z in [0, 1]^4``; one active (binary) tile per tiling.

    Tiling ``i`` is the grid of width ``w = 1 / tiles`` shifted by ``-(i d mod tilings) w / tilings``
    with ``d = (1, 3, 5, 7)`` per dimension; each needs ``tiles + 1`` cells per dimension to cover
    the shift. Feature ``i (tiles + 1)^4 + flat(cell)`` is 1 when the state is in that cell.
    """

    tilings: int = 8
    tiles: int = 4

    def __post_init__(self):
        _check_int("tilings", self.tilings, 1)
        _check_int("tiles", self.tiles, 1)
        n = self.tilings * (self.tiles + 1) ** 4
        if n > MAX_FEATURES:
            raise ValueError(f"tilings * (tiles + 1)^4 must be at most {MAX_FEATURES} features, got "
                             f"tilings={self.tilings}, tiles={self.tiles}: {n}")

    @property
    def n_features(self) -> int:
        return self.tilings * (self.tiles + 1) ** 4

    def active_tiles(self, states) -> np.ndarray:
        """``(..., tilings)`` index of the active feature of each tiling."""
        z = normalise_state(states)
        i = np.arange(self.tilings)
        offsets = ((i[:, None] * _TILE_DISPLACEMENT[None, :]) % self.tilings) / (self.tilings * self.tiles)
        cells = np.floor((z[..., None, :] + offsets) * self.tiles).astype(np.int64)   # (..., tilings, 4)
        cells = np.clip(cells, 0, self.tiles)
        side = self.tiles + 1
        flat = ((cells[..., 0] * side + cells[..., 1]) * side + cells[..., 2]) * side + cells[..., 3]
        return i * side**4 + flat

    def __call__(self, states):
        idx = self.active_tiles(states)
        out = np.zeros(idx.shape[:-1] + (self.n_features,))
        np.put_along_axis(out, idx, 1.0, axis=-1)
        return out

    def config(self) -> dict:
        return {"kind": "tiles", "tilings": self.tilings, "tiles": self.tiles,
                "n_features": self.n_features, "state_bounds": list(STATE_BOUNDS)}


@dataclass(frozen=True, eq=False)
class MLPFeatures:
    """``x(s) = (h_L(s), 1)``: the last hidden layer of a frozen tanh MLP on ``2 z(s) - 1``, and a 1."""

    params: dict
    training: dict = field(default_factory=dict)

    @property
    def n_features(self) -> int:
        return self.params["b2"].shape[0] + 1

    def __call__(self, states):
        z = 2.0 * normalise_state(states) - 1.0
        flat = z.reshape(-1, 4)
        h = mlp_lib.hidden(self.params, flat)
        out = np.concatenate([h, np.ones((flat.shape[0], 1))], axis=1)
        return out.reshape(z.shape[:-1] + (self.n_features,))

    def config(self) -> dict:
        return {"kind": "mlp", "hidden": [int(self.params["b1"].shape[0]), int(self.params["b2"].shape[0])],
                "n_features": self.n_features, "state_bounds": list(STATE_BOUNDS),
                "training": dict(self.training)}


def train_mlp_features(states: np.ndarray, targets: np.ndarray, rng: np.random.Generator, *,
                       hidden: int = 32, steps: int = 3000, batch: int = 256, lr: float = 3e-3) -> MLPFeatures:
    """Fit a 4 -> hidden -> hidden -> 1 tanh MLP to ``targets`` (Monte Carlo returns) by minibatch
    Adam on the squared error (manual backprop, ``rvf_tabular.linear.mlp``), then freeze its hidden
    layers as features. Targets are standardised for training; the head is discarded."""
    states = np.asarray(states, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 4 or targets.shape != (states.shape[0],):
        raise ValueError(f"states must be (n, 4) and targets (n,), got {states.shape} and {targets.shape}")
    _check_int("hidden", hidden, 1)
    z = 2.0 * normalise_state(states) - 1.0
    mu, sd = targets.mean(), targets.std() + 1e-12
    params, losses = mlp_lib.fit(z, (targets - mu) / sd, rng, hidden_units=hidden, steps=steps,
                                 batch=batch, lr=lr)
    training = {"n_states": int(states.shape[0]), "steps": steps, "batch": batch, "lr": lr,
                "initial_loss": float(losses[0]), "final_loss": float(losses[-1]),
                "loss": "mean squared error on standardised Monte Carlo returns (fraction of variance)"}
    return MLPFeatures(params, training)


@dataclass(frozen=True)
class Observation:
    """What the learner sees of a state: ``o(s) = z^-1(clip(z(s) + sigma eps, 0, 1))``, ``eps ~ N(0, I)``,
    with ``o_xdot = o_thetadot = 0`` when ``hide_velocities`` (``z`` is ``normalise_state``).

    Observations are in state units, so every feature map applies to them unchanged; the noise is
    drawn per call from the generator passed in. ``Observation()`` is the identity.
    """

    noise: float = 0.0
    hide_velocities: bool = False

    def __post_init__(self):
        sigma = float(self.noise)
        if not (np.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"noise must be a finite standard deviation >= 0, got {self.noise!r}")
        if not isinstance(self.hide_velocities, (bool, np.bool_)):
            raise ValueError(f"hide_velocities must be True or False, got {self.hide_velocities!r}")
        object.__setattr__(self, "noise", sigma)

    @property
    def name(self) -> str:
        parts = (["velocities hidden"] if self.hide_velocities else []) + \
                ([f"noise sigma={self.noise:g}"] if self.noise > 0 else [])
        return ", ".join(parts) or "full state"

    def __call__(self, states: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        if states.shape[-1] != 4:
            raise ValueError(f"states must have a last axis of length 4, got shape {states.shape}")
        out = states.copy()
        if self.noise > 0.0:
            if rng is None:
                raise ValueError("an Observation with noise needs rng (a numpy.random.Generator)")
            b = np.asarray(STATE_BOUNDS)
            z = np.clip(normalise_state(states) + self.noise * rng.standard_normal(states.shape), 0.0, 1.0)
            out = z * 2.0 * b - b
        if self.hide_velocities:
            out[..., [1, 3]] = 0.0
        return out

    def config(self) -> dict:
        return {"name": self.name, "noise_sigma_on_normalised_state": self.noise,
                "hide_velocities": bool(self.hide_velocities)}


def observe_stream(stream: TransitionStream, observation: Observation, rngs) -> TransitionStream:
    """``stream`` with every state replaced by its observation, one observation per time step.

    ``next_states[b, t]`` is ``states[b, t + 1]`` inside an episode, so it gets the same observation
    (the same noise); only the last transition's and the terminal next states get their own draw
    (terminal ones have zero features in the learners anyway). Sample ``b`` draws from ``rngs[b]``.
    """
    if not isinstance(stream, TransitionStream):
        raise TypeError(f"stream must be a TransitionStream, got {type(stream).__name__}")
    B, T = stream.shape
    if len(rngs) != B:
        raise ValueError(f"rngs must hold one generator per sample ({B}), got {len(rngs)}")
    obs = np.empty_like(stream.states)
    nxt = np.empty_like(stream.next_states)
    for b, rng in enumerate(rngs):   # per-sample draws: a sample's noise does not depend on the batch
        obs[b] = observation(stream.states[b], rng)
        own = np.r_[stream.terminated[b, :-1], True]          # next state not the next row's state
        nxt[b, :-1] = obs[b, 1:]
        nxt[b, own] = observation(stream.next_states[b, own], rng)
    return TransitionStream(obs, nxt, stream.rewards, stream.terminated, stream.starts, stream.valid)


def mean_squared_norm(features, states: np.ndarray) -> float:
    """``E ||x(s)||^2`` over ``states (..., 4)``: the step-size scale of a feature map (eq. 9.19 of
    Sutton & Barto: ``alpha = 1 / (tau E[x^T x])`` learns in about ``tau`` visits)."""
    X = features(np.asarray(states, dtype=np.float64).reshape(-1, 4))
    return float(np.mean(np.sum(X * X, axis=1)))
