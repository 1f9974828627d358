"""R-PPO's critic: truncated-BPTT gradients, beta = 1 reduces to PPO bit for bit, the online V^beta, CLI errors."""
import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rvf_tabular.deep import algos, ppo as P
from rvf_tabular.deep.distributions import gaussian_log_prob
from rvf_tabular.deep.rppo import (RecurrentCritic, check_rppo_args, rvf_online, rvf_window_backward,
                                   rvf_window_coefficients, rvf_window_forward, sigmoid, window_indices)

from gradcheck import rel_err
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OBS, ACT = 4, 2


def synthetic_rollout(agent, rng, T, start_prob=0.08, first_start=False):
    """A Rollout with random observations, rewards and episode boundaries, heads from the agent's nets."""
    obs = rng.standard_normal((T, OBS)).astype(agent.params.dtype)
    starts = rng.random(T) < start_prob
    starts[0] = first_start
    out = agent.fused.forward1(obs)
    nxt = agent.fused.forward1(rng.standard_normal((T, OBS)).astype(agent.params.dtype))
    mean = out[:, :ACT]
    actions = mean + rng.standard_normal((T, ACT)).astype(agent.params.dtype)
    logp, _ = gaussian_log_prob(actions, mean, agent.actor.log_std)
    term = np.zeros(T, bool)
    term[np.flatnonzero(starts[1:])] = True          # the step before a start ended its episode
    return P.Rollout(obs, actions, mean, logp, rng.standard_normal(T), term, np.zeros(T, bool), starts,
                     out[:, ACT:], nxt[:, ACT:], [])


def small_cfg(**kw):
    return P.PPOConfig(total_steps=4 * 128, num_steps=128, num_minibatches=4, update_epochs=2,
                       hidden=(8, 8), **kw)


# ------------------------------------------------------------------------------ pure functions
def test_rvf_online_matches_hand_computed_values_with_reset_and_carry():
    v = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    beta = np.array([0.5, 0.25, 0.5, 0.9, 0.5])
    start = np.array([False, False, True, False, False])
    vb = rvf_online(v, beta, start, vb_prev=3.0)
    # t0: .5*1 + .5*3 = 2; t1: .25*2 + .75*2 = 2; t2 reset -> 3; t3: .9*4 + .1*3 = 3.9; t4: .5*5 + .5*3.9
    np.testing.assert_allclose(vb, [2.0, 2.0, 3.0, 3.9, 4.45], rtol=0, atol=1e-15)
    vb0 = rvf_online(v, beta, np.r_[True, start[1:]], vb_prev=123.0)
    assert vb0[0] == 1.0                                  # a start ignores the carried value


def test_window_recursion_equals_the_online_recursion_with_the_same_parameters():
    rng = np.random.default_rng(3)
    T, n = 40, 5
    v, beta = rng.normal(size=T), rng.uniform(0.05, 0.95, T)
    start = rng.random(T) < 0.15
    vb = rvf_online(v, beta, start, 0.7)
    vb_ext = np.r_[0.7, vb]
    idx = np.arange(T)
    K, active = window_indices(idx, n)
    a, c = rvf_window_coefficients(beta[K], start[K], active)
    out, _ = rvf_window_forward(v[K], a, c, vb_ext[np.maximum(idx - (n - 1), 0)])
    np.testing.assert_allclose(out, vb, rtol=0, atol=1e-14)


def test_window_backward_matches_hand_computed_two_step_derivatives():
    # window of 2, no start: vb = b1 V1 + (1-b1)(b0 V0 + (1-b0) x)
    V = np.array([[2.0], [3.0]])
    b = np.array([[0.25], [0.5]])
    x = np.array([1.0])
    st_, act = np.zeros((2, 1), bool), np.ones((2, 1), bool)
    a, c = rvf_window_coefficients(b, st_, act)
    vb, prev = rvf_window_forward(V, a, c, x)
    assert vb[0] == 0.5 * 3 + 0.5 * (0.25 * 2 + 0.75 * 1)
    dv, db = rvf_window_backward(np.array([1.0]), V, a, c, b, st_, act, prev)
    np.testing.assert_allclose(dv[:, 0], [0.5 * 0.25, 0.5])
    np.testing.assert_allclose(db[:, 0], [0.5 * (2 - 1), 3 - (0.25 * 2 + 0.75 * 1)])
    # a start at step 1 cuts the window: nothing reaches step 0
    st_[1] = True
    a, c = rvf_window_coefficients(b, st_, act)
    vb, prev = rvf_window_forward(V, a, c, x)
    dv, db = rvf_window_backward(np.array([1.0]), V, a, c, b, st_, act, prev)
    assert vb[0] == 3.0 and dv[:, 0].tolist() == [0.0, 1.0] and db[:, 0].tolist() == [0.0, 0.0]


# ---------------------------------------------------------------------------- gradient check
@settings(max_examples=4)
@given(st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_truncated_bptt_value_loss_gradient_matches_finite_differences(n, seed):
    rng = np.random.default_rng(seed)
    cfg = small_cfg(dtype="float64")
    agent = P.make_agent(OBS, ACT, cfg, rng, RecurrentCritic, backprop_steps=n)
    c = agent.critic
    ro = synthetic_rollout(agent, rng, 128, start_prob=0.1)
    c.vb_last = float(rng.normal())
    adv, ret, vb_old = c.targets(ro, cfg)
    # indices at the rollout start, right after episode starts, and random ones
    starts = np.flatnonzero(ro.episode_start)
    idx = np.unique(np.r_[0, 1, 2, starts, np.minimum(starts + 1, 127), rng.integers(0, 128, 20)])
    # old predictions offset so that some items are clipped, none within 0.02 of the clip kink
    off = rng.uniform(0.0, 0.45, idx.size)
    off = np.where(np.abs(off - cfg.clip_coef) < 0.02, off + 0.05, off) * rng.choice([-1, 1], idx.size)
    pred_old = vb_old[idx] + off
    ret_mb = ret[idx]
    p = agent.params

    def loss():
        p.grad[:] = 0.0
        return c.value_loss_and_grad(ro, idx, ro.obs[idx], ret_mb, pred_old, cfg, 1.0)

    loss()
    g = p.grad.copy()
    for prefix in ("critic/", "beta/"):
        sl = p.prefix_slice(prefix)
        coords = rng.choice(np.arange(sl.start, sl.stop), 60, replace=False)
        num = np.empty(coords.size)
        for k, i in enumerate(coords):
            x0 = p.data[i]
            p.data[i] = x0 + 1e-6
            lp = loss()
            p.data[i] = x0 - 1e-6
            lm = loss()
            p.data[i] = x0
            num[k] = (lp - lm) / 2e-6
        assert np.linalg.norm(num) > 0
        assert rel_err(g[coords], num) < 1e-6, prefix
    # the actor's gradient is not touched by the critic
    assert not np.any(g[p.prefix_slice("actor")])


def test_window_of_one_step_recomputes_only_the_current_mix():
    rng = np.random.default_rng(0)
    cfg = small_cfg(dtype="float64")
    agent = P.make_agent(OBS, ACT, cfg, rng, RecurrentCritic, backprop_steps=1)
    ro = synthetic_rollout(agent, rng, 128)
    _, ret, vb_old = agent.critic.targets(ro, cfg)
    idx = np.arange(128)
    from rvf_tabular.deep.losses import clipped_value_loss

    clipped = lambda v: clipped_value_loss(v, vb_old, ret, cfg.clip_coef, cfg.clip_vloss)   # noqa: E731
    _, vb = agent.critic.window_loss_and_grads(ro.obs, ro.episode_start, agent.critic._vb_ext, idx, clipped, 1.0)
    np.testing.assert_allclose(vb, vb_old, rtol=0, atol=1e-13)   # same parameters -> the stored V^beta


# ------------------------------------------------------------------- beta = 1 is exactly PPO
@pytest.mark.bitwise
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_with_beta_fixed_at_one_the_rppo_update_equals_the_ppo_update_exactly(dtype):
    """Bit-identical on any machine: the shared actor and V networks multiply arrays of the same shapes
    in both agents (one BLAS kernel per shape), and beta = sigmoid(40) = 1.0 exactly makes the
    extra terms exact zeros."""
    cfg = small_cfg(dtype=dtype)
    ppo = P.make_agent(OBS, ACT, cfg, np.random.default_rng(1))
    rppo = P.make_agent(OBS, ACT, cfg, np.random.default_rng(1), RecurrentCritic, backprop_steps=5)
    rppo.critic.beta.W[-1][...] = 0.0
    rppo.critic.beta.b[-1][...] = 40.0                 # sigmoid(40) == 1.0 exactly in float32/64
    rppo.fused.refresh()
    assert sigmoid(np.array(40.0, dtype=dtype)) == 1.0
    n_main = ppo.params.size
    assert np.array_equal(ppo.params.data, rppo.params.data[:n_main])   # same actor and V
    opt_p, opt_r = P.make_optimizer(ppo, cfg), P.make_optimizer(rppo, cfg)
    beta0 = rppo.params.data[n_main:].copy()
    rng = np.random.default_rng(5)
    rppo.critic.vb_last = 0.7
    for it in range(2):
        ro_r = synthetic_rollout(rppo, rng, 128)
        ro_p = dataclasses.replace(ro_r, heads=ro_r.heads[:, :1].copy(), next_heads=ro_r.next_heads[:, :1].copy())
        t_p, t_r = ppo.critic.targets(ro_p, cfg), rppo.critic.targets(ro_r, cfg)
        for x, y in zip(t_p, t_r):
            assert np.array_equal(x, y)
        s_p = P.ppo_update(ppo, opt_p, ro_p, *t_p, cfg, np.random.default_rng(it))
        s_r = P.ppo_update(rppo, opt_r, ro_r, *t_r, cfg, np.random.default_rng(it))
        assert s_p == s_r
        assert np.array_equal(ppo.params.data, rppo.params.data[:n_main])
    assert np.array_equal(rppo.params.data[n_main:], beta0)              # beta's gradient is 0


# --------------------------------------------------------------- online V^beta in training
@pytest.mark.bitwise
def test_vbeta_resets_at_episode_starts_and_carries_across_rollouts():
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows. V^beta is the online recursion of the computed
    V and beta."""
    rng = np.random.default_rng(2)
    cfg = small_cfg(dtype="float64")
    agent = P.make_agent(OBS, ACT, cfg, rng, RecurrentCritic)
    c = agent.critic
    ro1 = synthetic_rollout(agent, rng, 128, start_prob=0.05, first_start=True)
    ro2 = synthetic_rollout(agent, rng, 128, start_prob=0.05, first_start=False)
    _, _, vb1 = c.targets(ro1, cfg)
    assert c.vb_last == vb1[-1]
    _, _, vb2 = c.targets(ro2, cfg)
    for ro, vb in ((ro1, vb1), (ro2, vb2)):
        v, beta = ro.heads[:, 0], sigmoid(ro.heads[:, 1])
        s = ro.episode_start
        assert np.array_equal(vb[s], v[s])                                 # V^beta(s_0) = V(s_0)
    v2, b2 = ro2.heads[:, 0], sigmoid(ro2.heads[:, 1])
    assert vb2[0] == b2[0] * v2[0] + (1 - b2[0]) * vb1[-1]                  # carried from rollout 1
    assert c._vb_ext[0] == vb1[-1]
    st2 = c.iteration_stats()                                              # of the last rollout (ro2)
    assert st2["beta_mean"] == pytest.approx(float(b2.astype(np.float64).mean()), rel=1e-12)
    assert st2["beta_std"] == pytest.approx(float(b2.astype(np.float64).std()), rel=1e-12)


def test_training_logs_beta_and_checkpoints_the_carried_vbeta(tmp_path):
    pytest.importorskip("mujoco")
    cfg = P.PPOConfig(total_steps=2 * 256, num_steps=256, num_minibatches=4, update_epochs=1)
    ck = str(tmp_path / "c" / "checkpoint.npz")
    full = algos.train("rppo", "InvertedPendulum-v4", cfg, 3, critic_kwargs={"backprop_steps": 3},
                       run_dir=tmp_path / "c", log=None)
    rows = full["curve"]
    assert [r["iteration"] for r in rows] == [1, 2] and rows[0]["beta_mean"] != rows[1]["beta_mean"]
    assert all(0.3 < r["beta_mean"] < 0.7 for r in rows)                 # beta starts near sigmoid(0)
    half = algos.train("rppo", "InvertedPendulum-v4", cfg, 3, critic_kwargs={"backprop_steps": 3},
                       run_dir=tmp_path / "h", log=None, stop_after=1)
    resumed = algos.train("rppo", "InvertedPendulum-v4", cfg, 3, critic_kwargs={"backprop_steps": 3},
                          run_dir=tmp_path / "h", log=None, resume=True)
    assert half["agent"].critic.vb_last != 0.0
    assert np.array_equal(resumed["agent"].params.data, full["agent"].params.data)
    agent, _, meta = algos.restore_agent(ck)
    assert agent.critic.vb_last == full["agent"].critic.vb_last
    assert meta["signature"]["critic"]["backprop_steps"] == 3


# ------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("kw,name", [({"backprop_steps": 0}, "backprop_steps"),
                                      ({"beta_lr": 0.0}, "beta_lr"), ({"beta_lr": -1e-3}, "beta_lr"),
                                      ({"beta_max_grad_norm": float("nan")}, "beta_max_grad_norm")])
def test_bad_critic_arguments_raise_a_value_error_naming_them(kw, name):
    args = {"backprop_steps": 5, "beta_lr": 3e-4, "beta_max_grad_norm": 0.5, **kw}
    with pytest.raises(ValueError, match=name):
        check_rppo_args(**args)


@pytest.mark.parametrize("args,needle", [(["--backprop-steps", "0"], "--backprop-steps"),
                                          (["--beta-lr", "0"], "--beta-lr"),
                                          (["--beta-lr", "-3e-4"], "--beta-lr"),
                                          (["--beta-max-grad-norm", "-1"], "--beta-max-grad-norm")])
def test_cli_bad_rppo_arguments_are_a_one_line_error_with_exit_2(tmp_path, args, needle):
    proc = subprocess.run([sys.executable, "-m", "experiments.mujoco", "--algo", "rppo", *args,
                           "--out", str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and needle in lines[0], proc.stderr
    assert not os.path.exists(tmp_path / "o")
