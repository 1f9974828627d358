"""The paper's CartPole protocol (appendix "Policy Evaluation"), as library functions: the Monte Carlo
ground truth of on-policy states, the pretrained network features, and the step-size rule that
carries the paper's rates to other feature bases. ``experiments.cartpole`` and
``experiments.cartpole_po`` are built from them."""
from __future__ import annotations

import time

import numpy as np

from .cartpole import mc_horizon, monte_carlo_values, sample_on_policy_states
from .features import REFERENCE_SQUARED_NORM, mean_squared_norm, train_mlp_features

__all__ = ["ground_truth", "mlp_training_data", "fit_network_features", "step_scale"]


def ground_truth(policy, gamma, n_states, rollouts, window, tail, ss_states, ss_mc, logger, progress=None):
    """On-policy states (with their trajectory windows) and their Monte Carlo values; ``logger(line)``
    reports the steps, ``progress(done, total)`` the rollouts."""
    t = time.perf_counter()
    ops = sample_on_policy_states(policy, np.random.default_rng(ss_states), n_states, window=window)
    logger(f"ground truth: {n_states} on-policy states x {rollouts} rollouts, horizon {mc_horizon(gamma, tail)} ...")
    mc = monte_carlo_values(policy, ops.states, rollouts, gamma, np.random.default_rng(ss_mc), tail_tol=tail,
                            progress=progress)
    logger(f"ground truth done in {time.perf_counter() - t:.1f} s: values {mc.values.min():.2f}..{mc.values.max():.2f}, "
           f"RMS standard error {np.sqrt(np.mean(mc.stderr ** 2)):.4f}")
    return ops, mc, time.perf_counter() - t


def mlp_training_data(policy, gamma, n_states, rollouts, ss):
    """On-policy states and their Monte Carlo returns for fitting the network features (its own seeds)."""
    ss_states, ss_mc = ss.spawn(2)
    ops = sample_on_policy_states(policy, np.random.default_rng(ss_states), n_states, window=1)
    mc = monte_carlo_values(policy, ops.states, rollouts, gamma, np.random.default_rng(ss_mc))
    return ops.states, mc.values


def fit_network_features(states, targets, observation, hidden, ss, steps=3000, logger=print):
    """The pretrained network on what the learner observes: fit to Monte Carlo returns of the true
    states from ``observation(states)``, then frozen."""
    t = time.perf_counter()
    ss_obs, ss_fit = ss.spawn(2)
    obs = observation(states, np.random.default_rng(ss_obs))
    feats = train_mlp_features(obs, targets, np.random.default_rng(ss_fit), hidden=hidden, steps=steps)
    logger(f"network features ({observation.name}): trained on {states.shape[0]} states in "
           f"{time.perf_counter() - t:.1f} s, loss {feats.training['initial_loss']:.3f} -> "
           f"{feats.training['final_loss']:.3f}")
    return feats


def step_scale(rule, features, states):
    """``(scale, note, E||x||^2)``: rates are multiplied by ``scale`` = 1 (raw) or
    ``min(1, REFERENCE_SQUARED_NORM / E||x||^2)`` (norm), the mean taken over ``states``: a basis
    with a larger squared norm than the network features gets proportionally smaller rates, one
    with a smaller norm keeps the paper's rates (scaling them up made RTD diverge on tiles)."""
    msn = mean_squared_norm(features, states)
    if rule == "raw":
        return 1.0, f"rates used as given (E||x||^2 = {msn:.4g} on the search samples)", msn
    return min(1.0, REFERENCE_SQUARED_NORM / msn), (
        f"rates x min(1, {REFERENCE_SQUARED_NORM:g} / E||x||^2), E||x||^2 = {msn:.4g} on the search samples"), msn
