"""PPO and R-PPO loss assembly pinned to hand-computed numbers: advantage normalisation, R-PPO's
advantages G - V^beta with beta < 1, the V^beta window start for N > 1, the real critics' optimiser
groups, and what the joint and the separate gradient clip do to beta's Adam step."""
import math

import numpy as np
import pytest

from rvf_tabular.deep import ppo as P
from rvf_tabular.deep.distributions import gaussian_log_prob
from rvf_tabular.deep.losses import normalize_advantages
from rvf_tabular.deep.rppo import RecurrentCritic, sigmoid

OBS, ACT = 3, 1


def cfg(**kw):
    return P.PPOConfig(total_steps=256, num_steps=8, num_minibatches=2, update_epochs=1, hidden=(4,),
                       dtype="float64", **kw)


def rollout(v, logits, starts, rewards, next_v, T=None):
    """A Rollout whose critic heads are given directly (V, beta's logit)."""
    T = len(v)
    heads = np.stack([v, logits], axis=1).astype(float)
    nxt = np.stack([next_v, np.zeros(T)], axis=1).astype(float)
    z = np.zeros((T, OBS))
    return P.Rollout(z, np.zeros((T, ACT)), np.zeros((T, ACT)), np.zeros(T), np.asarray(rewards, float),
                     np.zeros(T, bool), np.zeros(T, bool), np.asarray(starts, bool), heads, nxt, [])


def test_advantage_normalisation_centres_and_uses_the_bessel_corrected_std():
    a = np.array([1.0, 2.0, 3.0, 6.0])            # mean 3, centred (-2, -1, 0, 3), sum of squares 14
    s = math.sqrt(14.0 / 3.0)                      # unbiased std (torch's Tensor.std)
    np.testing.assert_allclose(normalize_advantages(a, 1e-5), np.array([-2.0, -1.0, 0.0, 3.0]) / (s + 1e-5),
                               rtol=1e-15)
    assert normalize_advantages(a, 1e-8)[3] == pytest.approx(3.0 / (s + 1e-8), rel=1e-15)


@pytest.mark.parametrize("mode", ["batch", "minibatch", "none"])
def test_the_policy_loss_uses_the_advantages_normalised_as_configured(mode):
    c = cfg(adv_norm=mode)
    agent = P.make_agent(OBS, ACT, c, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    T = 8
    obs = rng.standard_normal((T, OBS))
    mean, _ = agent.actor.mean.forward(obs)
    acts = mean + 0.3 * rng.standard_normal((T, ACT))
    logp, _ = gaussian_log_prob(acts, mean, agent.actor.log_std)
    ro = P.Rollout(obs, acts, mean, logp, np.zeros(T), np.zeros(T, bool), np.zeros(T, bool), np.zeros(T, bool),
                   np.zeros((T, 1)), np.zeros((T, 1)), [])
    adv = np.array([1.0, 2.0, 3.0, 6.0, -1.0, 0.5, 2.5, 4.0])
    idx = np.arange(4)                                            # one minibatch, first 4 steps
    batch = normalize_advantages(adv, 1e-5)
    given = {"batch": batch[idx], "minibatch": adv[idx], "none": adv[idx]}[mode]
    info = P.ppo_loss_and_grad(agent, ro, idx, given, np.zeros(4), np.zeros(4), c)
    # ratio = 1 before any update, so L^CLIP = -mean(A used)
    used = {"batch": batch[idx], "minibatch": normalize_advantages(adv[idx], 1e-8), "none": adv[idx]}[mode]
    assert info["policy_loss"] == pytest.approx(-used.mean(), abs=1e-12)
    if mode == "minibatch":
        assert info["policy_loss"] == pytest.approx(0.0, abs=1e-12)          # centred per minibatch


def test_rppo_advantages_are_the_lambda_return_minus_vbeta_with_beta_below_one():
    c = cfg(gamma=0.5, gae_lambda=0.5, truncation="bootstrap")
    agent = P.make_agent(OBS, ACT, c, np.random.default_rng(0), RecurrentCritic, backprop_steps=2)
    ro = rollout(v=[1.0, 2.0, 3.0], logits=[0.0, 0.0, 0.0], starts=[True, False, False],
                 rewards=[1.0, 1.0, 1.0], next_v=[2.0, 3.0, 4.0])
    adv, ret, pred = agent.critic.targets(ro, c)
    # beta = 0.5: V^beta = 1, .5*2 + .5*1 = 1.5, .5*3 + .5*1.5 = 2.25
    np.testing.assert_allclose(pred, [1.0, 1.5, 2.25], rtol=1e-15)
    # delta = (1, .5, 0); GAE (gamma*lambda = .25): A = (1.125, .5, 0); G = A + V = (2.125, 2.5, 3)
    np.testing.assert_allclose(ret, [2.125, 2.5, 3.0], rtol=1e-15)
    np.testing.assert_allclose(adv, [1.125, 1.0, 0.75], rtol=1e-15)       # G - V^beta, not GAE(V)
    stats = agent.critic.iteration_stats()
    assert stats["beta_mean"] == 0.5 and stats["beta_std"] == 0.0
    assert stats["vbeta_minus_v_abs"] == pytest.approx((0 + 0.5 + 0.75) / 3, rel=1e-15)


def test_the_vbeta_window_of_n_steps_starts_from_the_stored_vbeta_n_steps_back():
    c = cfg()
    n = 3
    agent = P.make_agent(OBS, ACT, c, np.random.default_rng(2), RecurrentCritic, backprop_steps=n)
    rng = np.random.default_rng(3)
    T = 8
    obs = rng.standard_normal((T, OBS))
    v = agent.critic.v.forward(obs)[0][:, 0]
    logit = agent.critic.beta.forward(obs)[0][:, 0]
    starts = np.zeros(T, bool)
    stored = np.array([0.7, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0])   # V^beta_{-1}, V^beta_0.. (made up)
    idx = np.array([5, 1])
    from rvf_tabular.deep.losses import clipped_value_loss

    clipped = lambda vb: clipped_value_loss(vb, np.zeros(2), np.zeros(2), c.clip_coef, c.clip_vloss)   # noqa: E731
    _, vb = agent.critic.window_loss_and_grads(obs, starts, stored, idx, clipped, 1.0)
    b = sigmoid(logit)
    # t = 5: from the stored V^beta_2 (= stored[3] = 30) through steps 3, 4, 5
    x = 30.0
    for k in (3, 4, 5):
        x = b[k] * v[k] + (1 - b[k]) * x
    assert vb[0] == pytest.approx(x, rel=1e-13)
    # t = 1: the window reaches before the rollout: it starts from the carried V^beta_{-1} = 0.7
    x = 0.7
    for k in (0, 1):
        x = b[k] * v[k] + (1 - b[k]) * x
    assert vb[1] == pytest.approx(x, rel=1e-13)


@pytest.mark.parametrize("clip", ["joint", "separate"])
def test_the_real_rppo_critic_builds_the_optimiser_groups_of_its_clip_mode(clip):
    c = cfg()
    agent = P.make_agent(OBS, ACT, c, np.random.default_rng(0), RecurrentCritic, clip=clip, beta_lr=1e-3)
    opt = P.make_optimizer(agent, c)
    main, beta = opt.groups
    assert (main.name, beta.name) == ("main", "beta") and beta.lr == 1e-3 and beta.schedule == "main"
    assert beta.sl == agent.params.group_slices["beta"]
    if clip == "joint":
        assert opt.joint_max_grad_norm == 0.5 and main.max_grad_norm is None and beta.max_grad_norm is None
    else:
        assert opt.joint_max_grad_norm is None and main.max_grad_norm == 0.5 and beta.max_grad_norm == 0.5
    opt.set_lr_fraction(0.5)
    assert beta.lr == pytest.approx(0.5 * c.lr)      # the authors' schedule: beta follows the main group


@pytest.mark.parametrize("clip", ["joint", "separate"])
def test_the_clip_mode_sets_beta_s_first_adam_step_to_the_hand_computed_value(clip):
    c = cfg()
    agent = P.make_agent(OBS, ACT, c, np.random.default_rng(0), RecurrentCritic, clip=clip, beta_lr=1e-3)
    opt = P.make_optimizer(agent, c)
    main_sl, beta_sl = opt.groups[0].sl, opt.groups[1].sl
    g = np.zeros(agent.params.size)
    g[main_sl] = 10.0                                     # actor + V: a large gradient
    g[beta_sl] = 1e-5                                     # beta: tiny, comparable to Adam's eps
    before = agent.params.data.copy()
    opt.step(agent.params.data, g.copy())
    step = before - agent.params.data
    n_main, n_beta = main_sl.stop - main_sl.start, beta_sl.stop - beta_sl.start
    eps = 1e-5
    if clip == "joint":
        k = 0.5 / (math.sqrt(100.0 * n_main + 1e-10 * n_beta) + 1e-6)
        want_beta = 1e-3 * (k * 1e-5) / (k * 1e-5 + eps)   # first Adam step: lr * g / (|g| + eps)
        want_main = c.lr * (k * 10.0) / (k * 10.0 + eps)
    else:
        k = 0.5 / (math.sqrt(100.0 * n_main) + 1e-6)
        want_beta = 1e-3 * 1e-5 / (1e-5 + eps)            # beta's own norm is below 0.5: unclipped
        want_main = c.lr * (k * 10.0) / (k * 10.0 + eps)
    np.testing.assert_allclose(step[beta_sl], want_beta, rtol=1e-9)
    np.testing.assert_allclose(step[main_sl], want_main, rtol=1e-9)
    if clip == "joint":
        assert want_beta < 0.1 * 1e-3 * 0.5                # the joint clip slows beta by > 10x here


def test_the_separate_clip_binds_on_a_large_beta_gradient():
    c = cfg()
    agent = P.make_agent(OBS, ACT, c, np.random.default_rng(0), RecurrentCritic, clip="separate")
    opt = P.make_optimizer(agent, c)
    g = np.zeros(agent.params.size)
    g[opt.groups[1].sl] = 3.0
    norms = opt.step(agent.params.data, g)
    n_beta = opt.groups[1].sl.stop - opt.groups[1].sl.start
    assert norms["beta"] == pytest.approx(3.0 * math.sqrt(n_beta), rel=1e-12)
    np.testing.assert_allclose(np.linalg.norm(g[opt.groups[1].sl]), 0.5, rtol=1e-6)   # clipped in place
