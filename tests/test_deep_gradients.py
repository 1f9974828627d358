"""Hand-written gradients of rvf_tabular.deep against central finite differences, in float64."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rvf_tabular.deep.distributions import gaussian_entropy, gaussian_log_prob, gaussian_log_prob_grads
from rvf_tabular.deep.nn import MLP, FusedMLPs, ParamLayout
from rvf_tabular.deep.losses import clipped_surrogate_loss, clipped_value_loss
from rvf_tabular.deep.ppo import PPOConfig, make_agent, ppo_loss_and_grad
from rvf_tabular.deep.rollout import Rollout

from gradcheck import rel_err, num_grad
H = 1e-6


def dense_forward(x, W, b):
    """A dense layer, y = x W + b: the reference the MLP's backward is checked against."""
    return x @ W + b


def dense_backward(x, W, dy):
    """Its backward: (dx = dy W^T, dW = x^T dy, db = sum_batch dy)."""
    return dy @ W.T, x.T @ dy, dy.sum(axis=0)


def tanh_backward(y, dy):
    """Backward of y = tanh(z): dz = dy (1 - y^2)."""
    return dy * (1.0 - y * y)


def test_dense_layer_gradients_match_finite_differences():
    rng = np.random.default_rng(0)
    x, W, b = rng.normal(size=(5, 4)), rng.normal(size=(4, 3)), rng.normal(size=3)
    c = rng.normal(size=(5, 3))                      # L = sum(c * y)
    f = lambda: float(np.sum(c * dense_forward(x, W, b)))
    dx, dW, db = dense_backward(x, W, c)
    assert rel_err(dx, num_grad(f, x)) < 1e-6
    assert rel_err(dW, num_grad(f, W)) < 1e-6
    assert rel_err(db, num_grad(f, b)) < 1e-6


def test_tanh_backward_matches_finite_differences():
    rng = np.random.default_rng(1)
    z, c = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    f = lambda: float(np.sum(c * np.tanh(z)))
    assert rel_err(tanh_backward(np.tanh(z), c), num_grad(f, z)) < 1e-6


@settings(max_examples=8)
@given(st.lists(st.integers(1, 6), min_size=2, max_size=4), st.integers(0, 2**31 - 1))
def test_mlp_backward_matches_finite_differences_for_every_parameter_and_input(sizes, seed):
    rng = np.random.default_rng(seed)
    layout = ParamLayout()
    mlp = MLP(layout, "net", sizes)
    params = layout.allocate(np.float64)
    mlp.bind(params)
    mlp.init(rng, [1.3] * mlp.n_layers)
    params.data[...] = rng.normal(size=params.size)      # biases away from zero too
    x = rng.normal(size=(4, sizes[0]))
    c = rng.normal(size=(4, sizes[-1]))
    f = lambda: float(np.sum(c * mlp.forward(x)[0]))
    y, hs = mlp.forward(x)
    dx = mlp.backward(hs, c, need_dx=True, scale=1.0)
    assert rel_err(params.grad, num_grad(f, params.data)) < 1e-6
    assert rel_err(dx, num_grad(f, x)) < 1e-6


@pytest.mark.bitwise
@pytest.mark.parametrize("n_out", [1, 3])
def test_mlp_backward_is_the_plain_chain_rule_bit_for_bit_in_float32(n_out):
    """The backward pass (with its shortcut for a one-output layer) gives exactly the numbers of
    dense_backward / tanh_backward chained by hand.

    Bit-identical on any machine: the weight gradients are the same products of the same shapes; the
    one-output shortcut replaces a product with inner dimension 1, a single multiplication per entry
    in any kernel, by the same multiplication broadcast.
    """
    rng = np.random.default_rng(4)
    layout = ParamLayout()
    mlp = MLP(layout, "net", [11, 64, 64, n_out])
    params = layout.allocate(np.float32)
    mlp.bind(params)
    mlp.init(rng, [1.0] * mlp.n_layers)
    x = rng.normal(size=(320, 11)).astype(np.float32)
    dy = rng.normal(size=(320, n_out)).astype(np.float32)
    _, hs = mlp.forward(x)
    dx = mlp.backward(hs, dy, need_dx=True)
    g = dy
    for i in range(mlp.n_layers - 1, -1, -1):
        gx, gW, gb = dense_backward(hs[i], mlp.W[i], g)
        np.testing.assert_array_equal(mlp.gW[i], gW)
        np.testing.assert_array_equal(mlp.gb[i], gb)
        g = tanh_backward(hs[i], gx) if i > 0 else gx
    np.testing.assert_array_equal(dx, g)


def test_fused_forward_equals_the_separate_networks():
    rng = np.random.default_rng(2)
    layout = ParamLayout()
    nets = [MLP(layout, "a", [5, 7, 7, 2]), MLP(layout, "b", [5, 7, 7, 1]), MLP(layout, "c", [5, 7, 7, 3])]
    params = layout.allocate(np.float64)
    for m in nets:
        m.bind(params)
        m.init(rng, [1.0, 1.0, 1.0], bias=0.3)
    fused = FusedMLPs(nets)
    x = rng.normal(size=5)
    out = fused.forward1(x)
    ends = np.cumsum([0] + [m.sizes[-1] for m in nets])   # the networks' outputs, in order
    for m, a, b in zip(nets, ends[:-1], ends[1:]):
        np.testing.assert_allclose(out[a:b], m.forward(x[None])[0][0], rtol=1e-13, atol=1e-13)


def test_gaussian_log_prob_and_its_gradients_match_finite_differences():
    rng = np.random.default_rng(3)
    a, mean, log_std = rng.normal(size=(6, 3)), rng.normal(size=(6, 3)), rng.normal(size=3) * 0.3
    # against the closed form via scipy-free formula
    sig = np.exp(log_std)
    ref = np.sum(-0.5 * ((a - mean) / sig) ** 2 - np.log(sig) - 0.5 * math.log(2 * math.pi), axis=1)
    logp, z = gaussian_log_prob(a, mean, log_std)
    np.testing.assert_allclose(logp, ref, rtol=1e-13)
    c = rng.normal(size=6)
    f = lambda: float(np.dot(c, gaussian_log_prob(a, mean, log_std)[0]))
    dmean, dlog_std = gaussian_log_prob_grads(z, log_std, c)
    assert rel_err(dmean, num_grad(f, mean)) < 1e-6
    assert rel_err(dlog_std, num_grad(f, log_std)) < 1e-6
    fe = lambda: gaussian_entropy(log_std)
    np.testing.assert_allclose(num_grad(fe, log_std), np.ones(3), rtol=1e-7)
    # entropy of N(mu, sigma^2) per dimension: 0.5 log(2 pi e sigma^2)
    np.testing.assert_allclose(gaussian_entropy(log_std), np.sum(0.5 * np.log(2 * np.pi * np.e * sig**2)))


def test_clipped_surrogate_gradient_away_from_kinks():
    rng = np.random.default_rng(4)
    # ratios inside, below and above [0.8, 1.2], at least 0.02 from the kinks; advantages of both signs
    ratio = np.array([0.9, 1.1, 1.0, 0.5, 0.7, 1.5, 1.35, 0.95, 1.25, 0.75])
    adv = np.array([1.0, -1.0, 0.5, 1.0, -1.0, 1.0, -1.0, -0.3, -2.0, 2.0]) * rng.uniform(0.5, 1.5, 10)
    f = lambda: clipped_surrogate_loss(ratio, adv, 0.2)[0]
    loss, g = clipped_surrogate_loss(ratio, adv, 0.2)
    assert rel_err(g, num_grad(f, ratio)) < 1e-6
    ref = np.mean(np.maximum(-adv * ratio, -adv * np.clip(ratio, 0.8, 1.2)))
    assert loss == pytest.approx(ref, rel=1e-14)
    # the clipped elements with a "profitable" direction carry no gradient
    assert g[5] == 0 and g[4] == 0 and g[3] != 0


def test_clipped_value_loss_gradient_away_from_kinks():
    v_old = np.array([0.0, 0.0, 1.0, 1.0, -1.0, 2.0])
    v = np.array([0.1, 0.5, 1.6, 0.9, -1.5, 1.0])
    ret = np.array([1.0, -1.0, 3.0, 0.0, 2.0, 1.7])
    for clip in (True, False):
        f = lambda: clipped_value_loss(v, v_old, ret, 0.2, clip)[0]
        loss, g = clipped_value_loss(v, v_old, ret, 0.2, clip)
        assert rel_err(g, num_grad(f, v)) < 1e-6
    v_clip = v_old + np.clip(v - v_old, -0.2, 0.2)
    ref = 0.5 * np.mean(np.maximum((v - ret) ** 2, (v_clip - ret) ** 2))
    assert clipped_value_loss(v, v_old, ret, 0.2)[0] == pytest.approx(ref, rel=1e-14)


def _tiny_problem(seed, ent_coef=0.0):
    """A small agent in float64 and a minibatch whose ratios and value changes avoid the kinks."""
    cfg = PPOConfig(hidden=(5, 4), dtype="float64", ent_coef=ent_coef, num_steps=16, total_steps=16,
                    num_minibatches=1)
    rng = np.random.default_rng(seed)
    obs_dim, act_dim, B = 3, 2, 12
    agent = make_agent(obs_dim, act_dim, cfg, rng)
    agent.params.data[...] += 0.3 * rng.normal(size=agent.params.size)
    obs = rng.normal(size=(B, obs_dim))
    mean = agent.actor.mean.forward(obs)[0]
    act = mean + np.exp(agent.actor.log_std) * rng.normal(size=(B, act_dim))
    logp_now = gaussian_log_prob(act, mean, agent.actor.log_std)[0]
    # old log-probs chosen so that r = pi/pi_old lands inside or well outside [0.8, 1.2]
    target_ratio = np.array([1.0, 0.9, 1.1, 0.5, 1.6, 0.95, 1.05, 0.6, 1.4, 1.0, 0.85, 1.15])
    logp_old = logp_now - np.log(target_ratio)
    v_now = agent.critic.v.forward(obs)[0][:, 0]
    v_old = v_now - np.array([0.0, 0.1, -0.1, 0.5, -0.5, 0.05, 0.3, -0.3, 0.0, 0.15, -0.6, 0.6])
    ret = v_now + rng.normal(size=B)
    adv = rng.normal(size=B)
    ro = Rollout(obs, act, None, logp_old, None, None, None, None, None, None)
    idx = np.arange(B)
    return agent, ro, idx, adv, ret, v_old, cfg


@pytest.mark.parametrize("ent_coef", [0.0, 0.01])
def test_full_ppo_loss_gradient_matches_finite_differences(ent_coef):
    agent, ro, idx, adv, ret, v_old, cfg = _tiny_problem(5, ent_coef)
    p = agent.params

    def f():
        return ppo_loss_and_grad(agent, ro, idx, adv, ret, v_old, cfg)["loss"]

    info = ppo_loss_and_grad(agent, ro, idx, adv, ret, v_old, cfg)
    analytic = p.grad.copy()
    numeric = num_grad(f, p.data)
    assert 0.0 < info["clipfrac"] < 1.0             # the batch exercises both clipped and unclipped terms
    assert rel_err(analytic, numeric) < 1e-6
    # every block of parameters gets a non-trivial gradient
    for name in ("actor/", "critic/"):
        sl = p.prefix_slice(name)
        assert np.linalg.norm(analytic[sl]) > 1e-3
        assert rel_err(analytic[sl], numeric[sl]) < 1e-6
    ls = p.slices["actor_log_std"]
    assert rel_err(analytic[ls], numeric[ls]) < 1e-6
