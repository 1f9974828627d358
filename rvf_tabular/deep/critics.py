"""Critics: the one piece in which PPO's variants differ, and their protocol.

A PPO-family algorithm is a name plus a critic class: ``ppo`` -> ``MLPCritic``, ``rppo`` ->
``rppo.RecurrentCritic`` (the table ``algos``). A run's checkpoint records the name, and
``algos.critic_class`` gives the class back from it, so ``algos.restore_agent(checkpoint)`` needs
nothing else. ``algos.register_critic`` adds an algorithm of your own; ``algos.train(NAME, ...)``
and ``experiments.mujoco --algo NAME`` then train it.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from ..core.returns import gae
from .losses import clipped_value_loss
from .nn import MLP, SQRT2, FlatParams, ParamLayout

__all__ = ["Critic", "MLPCritic"]


class Critic(Protocol):
    """What PPO asks of a critic. ``cfg`` is a ``ppo.PPOConfig``; ``ro`` a ``rollout.Rollout``.

      __init__(layout, obs_dim, cfg, **kwargs)
                        declare parameters in ``layout``: group "main" shares the actor's Adam
                        group; a critic may declare groups of its own (``param_groups``)
      bind(params), init(rng)
                        attach views into the flat vector / initialise
      nets              MLPs evaluated once per rollout step with the actor; their outputs ("heads",
                        concatenated) are stored in ``Rollout.heads`` (at s_t) and
                        ``Rollout.next_heads`` (at s'_t)
      param_groups(params, cfg) -> list[optim.ParamGroup]
                        the critic's extra Adam groups
      clip              "joint" (one gradient-norm clip over all groups) or "separate"
      targets(ro, cfg) -> (advantages[T], returns[T], predictions[T])
                        once per rollout, before the update; may update carried state
      value_loss_and_grad(ro, idx, obs_mb, ret_mb, pred_old_mb, cfg, scale) -> float
                        the value loss of minibatch ``idx``; writes scale * dL/dtheta into all of
                        the critic's grad views
      stream_loss_and_grad(obs, starts, carry, loss_fn, scale) -> (loss, predictions, stats)
                        A2C's: the loss ``loss_fn(pred) -> (L, dL/dpred)`` of the critic's
                        predictions at all T x N states of a rollout of N streams (``obs`` [T N, D]
                        time-major, ``starts`` [T, N], ``carry`` what the critic carries between
                        rollouts or None); writes scale * dL/dtheta
      iteration_stats() -> dict   extra columns of the per-iteration curve
      state() / load(d) carried state for checkpoints (floats, lists, arrays)
      config() -> dict  the constructor's keyword arguments (must match on resume)
      check_args(**kwargs) (optional, a staticmethod)
                        ``common.SettingError`` naming the first keyword argument out of range:
                        the check ``runs.check_settings`` makes of a command line's or a recorded
                        run's critic settings before anything is built
    """

    nets: list
    clip: str

    def bind(self, params: FlatParams) -> None: ...
    def init(self, rng: np.random.Generator) -> None: ...
    def param_groups(self, params: FlatParams, cfg) -> list: ...
    def targets(self, ro, cfg): ...
    def value_loss_and_grad(self, ro, idx, obs_mb, ret_mb, pred_old_mb, cfg, scale: float) -> float: ...
    def iteration_stats(self) -> dict: ...
    def state(self) -> dict: ...
    def load(self, d: dict) -> None: ...
    def config(self) -> dict: ...


class MLPCritic:
    """PPO's critic V(s): a tanh MLP (gains sqrt2, sqrt2, 1), trained with the clipped value loss."""

    clip = "joint"

    def __init__(self, layout: ParamLayout, obs_dim: int, cfg):
        self.v = MLP(layout, "critic", [obs_dim, *cfg.hidden, 1], group="main")

    def bind(self, params: FlatParams):
        self.v.bind(params)

    def init(self, rng: np.random.Generator):
        self.v.init(rng, [SQRT2] * (self.v.n_layers - 1) + [1.0])

    @property
    def nets(self) -> list:
        return [self.v]

    def param_groups(self, params: FlatParams, cfg) -> list:
        return []

    def targets(self, ro, cfg):
        """A = GAE over V; R = A + V; the value loss is clipped around the rollout's V."""
        v = ro.heads[:, 0].astype(np.float64)
        adv = gae(ro.rewards, v, ro.next_heads[:, 0], ro.terminated, ro.truncated,
                  cfg.gamma, cfg.gae_lambda, cfg.truncation)
        return adv, adv + v, v

    def loss_and_grad(self, obs, loss_fn, scale: float):
        """``loss_fn(V(obs)) -> (L, dL/dV)``; writes scale * dL/dtheta_V. Returns (L, V(obs))."""
        out, hs = self.v.forward(obs)
        loss, dv = loss_fn(out[:, 0])
        self.v.backward(hs, dv[:, None], scale=scale)
        return loss, out[:, 0]

    def value_loss_and_grad(self, ro, idx, obs_mb, ret_mb, pred_old_mb, cfg, scale: float):
        """L^V of the minibatch (``clipped_value_loss`` on V(s)); grads scale * dL^V/dtheta_V."""
        clipped = lambda v: clipped_value_loss(v, pred_old_mb, ret_mb, cfg.clip_coef, cfg.clip_vloss)  # noqa: E731
        return self.loss_and_grad(obs_mb, clipped, scale)[0]

    def stream_loss_and_grad(self, obs, starts, carry, loss_fn, scale: float):
        """A2C's value loss on V at every state (``loss_and_grad``); no carried state, no statistics."""
        loss, pred = self.loss_and_grad(obs, loss_fn, scale)
        return loss, pred, {}

    def iteration_stats(self) -> dict:
        return {}

    def state(self) -> dict:
        return {}

    def load(self, d: dict) -> None:
        pass

    def config(self) -> dict:
        return {}
