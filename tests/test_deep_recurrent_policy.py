"""The GRU policy of the recurrent-PPO baselines: BPTT against finite differences (float64), the
stored hidden states reproduce the rollout, the batch cell equals rvf_tabular.learners.gru's, and training runs."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rvf_tabular.learners import gru as tabular_gru
from rvf_tabular.deep import algos, ppo as P
from rvf_tabular.deep.distributions import gaussian_log_prob
from rvf_tabular.deep.recurrent_policy import (RecurrentPPOConfig, episode_batch, gru_sequence_backward,
                                               gru_sequence_forward, make_recurrent_agent,
                                               recurrent_ppo_loss_and_grad, trajectory_bounds,
                                               window_batch)

from gradcheck import rel_err, num_grad
OBS, ACT = 3, 2


pytestmark = pytest.mark.usefixtures("single_threaded_blas")


# ------------------------------------------------------------------------------ the cell
@settings(max_examples=6)
@given(st.integers(1, 7), st.integers(1, 4), st.integers(1, 5), st.integers(0, 2**31 - 1))
def test_gru_bptt_matches_finite_differences_with_resets_and_padding(L, B, H, seed):
    rng = np.random.default_rng(seed)
    I = 3
    Wx, U, b = rng.normal(size=(I, 3 * H)), rng.normal(size=(H, 3 * H)), rng.normal(size=3 * H)
    x, h0 = rng.normal(size=(L, B, I)), rng.normal(size=(B, H))
    active = rng.random((L, B)) < 0.8
    reset = (rng.random((L, B)) < 0.3) & active
    c = rng.normal(size=(L, B, H))                       # L = sum c * h

    def f():
        return float(np.sum(c * gru_sequence_forward(Wx, U, b, x, h0, reset, active)[0]))

    _, cache = gru_sequence_forward(Wx, U, b, x, h0, reset, active)
    dWx, dU, db, dh0 = gru_sequence_backward(U, cache, c)
    for analytic, param in ((dWx, Wx), (dU, U), (db, b), (dh0, h0)):
        numeric = num_grad(f, param)
        assert rel_err(analytic, numeric) < 1e-6 or np.abs(analytic - numeric).max() < 1e-9


def test_batch_cell_equals_the_tabular_gru_on_one_hot_inputs():
    rng = np.random.default_rng(0)
    n_obs, H, T = 4, 3, 6
    params = tabular_gru.gru_init([rng], n_obs, H)
    obs = rng.integers(0, n_obs, size=(1, 1, T))
    values, cache = tabular_gru.gru_forward(params, obs)
    # row-vector form: Wx = [W_z W_r W_n]^T, U = [U_z U_r U_n]^T
    Wx = np.concatenate([params[k][0].T for k in ("W_z", "W_r", "W_n")], axis=1)
    U = np.concatenate([params[k][0].T for k in ("U_z", "U_r", "U_n")], axis=1)
    b = np.concatenate([params[k][0] for k in ("b_z", "b_r", "b_n")])
    x = np.eye(n_obs)[obs[0, 0]][:, None, :]
    hs, _ = gru_sequence_forward(Wx, U, b, x, np.zeros((1, H)), np.zeros((T, 1), bool), np.ones((T, 1), bool))
    np.testing.assert_allclose(hs[:, 0], np.stack(cache["h"][1:])[:, 0, 0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(hs[:, 0] @ params["w"][0] + params["c"][0], values[0, 0], rtol=0, atol=1e-14)


# --------------------------------------------------------------------- synthetic rollout
def synthetic_rollout(agent, rng, T, start_prob=0.1):
    """A rollout made by stepping the actor as ``collect`` does: stored states and means."""
    dt = agent.params.dtype
    obs = rng.standard_normal((T, OBS)).astype(dt)
    starts = rng.random(T) < start_prob
    h = rng.normal(size=(1, agent.actor.H)).astype(dt)     # carried from an earlier rollout
    h_prev, means = np.empty((T, agent.actor.H), dt), np.empty((T, ACT), dt)
    for t in range(T):
        h_prev[t] = h[0]
        h, mu = agent.actor.step(obs[t:t + 1], h, starts[t:t + 1])
        means[t] = mu[0]
    actions = means + np.exp(agent.actor.log_std) * rng.standard_normal((T, ACT))
    logp, _ = gaussian_log_prob(actions, means, agent.actor.log_std)
    v = agent.critic.v.forward(obs)[0]
    term = np.zeros(T, bool)
    term[np.flatnonzero(starts[1:])] = True
    ro = P.Rollout(obs, actions, means, logp, rng.standard_normal(T), term, np.zeros(T, bool), starts,
                   v, np.r_[v[1:], v[:1]], [])
    return ro, h_prev


def tiny_cfg(**kw):
    return RecurrentPPOConfig(hidden=(5, 4), gru_hidden=4, dtype="float64", num_steps=40, total_steps=40,
                              num_minibatches=4, **kw)


def _agent(cfg, seed):
    rng = np.random.default_rng(seed)
    agent = make_recurrent_agent(OBS, ACT, cfg, rng)
    agent.params.data[...] += 0.3 * rng.normal(size=agent.params.size)   # away from the init
    return agent, rng


@pytest.mark.parametrize("n", [1, 3, 5, 40])
def test_windows_from_stored_states_reproduce_the_rollout_means(n):
    cfg = tiny_cfg(bptt_steps=n)
    agent, rng = _agent(cfg, 1)
    ro, h_prev = synthetic_rollout(agent, rng, 40)
    idx = np.arange(40)
    mean, _ = agent.actor.forward(window_batch(ro.obs, ro.episode_start, h_prev, idx, n))
    np.testing.assert_allclose(mean, ro.means, rtol=0, atol=1e-13)


def test_whole_trajectories_from_their_starts_reproduce_the_rollout_means():
    cfg = tiny_cfg(variant="episode")
    agent, rng = _agent(cfg, 2)
    ro, h_prev = synthetic_rollout(agent, rng, 40, start_prob=0.15)
    s = trajectory_bounds(ro.episode_start)
    assert s.size >= 3
    batch = episode_batch(ro.obs, ro.episode_start, h_prev, s, np.r_[s[1:], 40])
    mean, _ = agent.actor.forward(batch)
    assert sorted(batch.idx.tolist()) == list(range(40))
    np.testing.assert_allclose(mean, ro.means[batch.idx], rtol=0, atol=1e-13)


def _loss_gradient_check(cfg, batch_fn, seed):
    agent, rng = _agent(cfg, seed)
    ro, h_prev = synthetic_rollout(agent, rng, 40, start_prob=0.12)
    # old log-probs moved so that some ratios are clipped; old values so that some value losses are
    ro.logp = ro.logp - rng.choice([0.0, 0.05, -0.05, 0.6, -0.6], 40)
    adv, ret = rng.normal(size=40), ro.heads[:, 0] + rng.normal(size=40)
    pred_old = ro.heads[:, 0] - rng.choice([0.0, 0.05, -0.05, 0.5, -0.5], 40)
    batch = batch_fn(ro, h_prev)
    p = agent.params

    def f():
        return recurrent_ppo_loss_and_grad(agent, ro, batch, adv, ret, pred_old, cfg)["loss"]

    info = recurrent_ppo_loss_and_grad(agent, ro, batch, adv, ret, pred_old, cfg)
    g = p.grad.copy()
    numeric = num_grad(f, p.data)
    assert 0.0 < info["clipfrac"] < 1.0
    for prefix in ("actor/gru/", "actor/mu/", "critic/"):
        sl = p.prefix_slice(prefix)
        assert np.linalg.norm(g[sl]) > 1e-4, prefix
        assert rel_err(g[sl], numeric[sl]) < 1e-6, prefix
    assert rel_err(g, numeric) < 1e-6


@pytest.mark.parametrize("ent_coef", [0.0, 0.01])
def test_window_variant_loss_gradient_matches_finite_differences(ent_coef):
    cfg = tiny_cfg(bptt_steps=5, ent_coef=ent_coef)
    idx = np.random.default_rng(9).choice(40, 16, replace=False)
    _loss_gradient_check(cfg, lambda ro, hp: window_batch(ro.obs, ro.episode_start, hp, np.r_[0, 1, idx], 5), 3)


def test_episode_variant_loss_gradient_matches_finite_differences():
    cfg = tiny_cfg(variant="episode", adv_norm="minibatch")

    def batch(ro, hp):
        s = trajectory_bounds(ro.episode_start)
        return episode_batch(ro.obs, ro.episode_start, hp, s, np.r_[s[1:], 40])

    _loss_gradient_check(cfg, batch, 4)


# -------------------------------------------------------------------------------- training
def test_bad_recurrent_config_is_rejected_naming_the_argument():
    with pytest.raises(ValueError, match="variant"):
        RecurrentPPOConfig(variant="lstm")
    with pytest.raises(ValueError, match="gru_hidden"):
        RecurrentPPOConfig(gru_hidden=0)
    with pytest.raises(ValueError, match="bptt_steps"):
        RecurrentPPOConfig(bptt_steps=0)


def _strip(curve):
    return [{k: v for k, v in row.items() if k not in {"wall_time", "sps", "rollout_s", "update_s"}}
            for row in curve]


@pytest.mark.bitwise
@pytest.mark.parametrize("variant", ["window", "episode"])
def test_training_is_bit_identical_for_a_seed_and_differs_for_another(variant):
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    pytest.importorskip("mujoco")
    cfg = RecurrentPPOConfig(total_steps=2 * 256, num_steps=256, num_minibatches=4, update_epochs=2,
                             hidden=(8, 8), gru_hidden=8, variant=variant, noise=0.1)
    a = algos.train(f"gru_ppo_{variant}", "InvertedPendulum-v4", cfg, 3, log=None)
    b = algos.train(f"gru_ppo_{variant}", "InvertedPendulum-v4", cfg, 3, log=None)
    c = algos.train(f"gru_ppo_{variant}", "InvertedPendulum-v4", cfg, 4, log=None)
    np.testing.assert_array_equal(a["agent"].params.data, b["agent"].params.data)
    assert _strip(a["curve"]) == _strip(b["curve"]) and a["episodes"] == b["episodes"]
    assert not np.array_equal(a["agent"].params.data, c["agent"].params.data)
    assert a["finished"] and [r["global_step"] for r in a["curve"]] == [256, 512]
    for key in ("signature", "curve", "episodes", "finished", "eval_returns", "eval_lengths", "agent",
                "wall_time"):
        assert key in a
    assert all(np.isfinite(r["policy_loss"]) and np.isfinite(r["value_loss"]) for r in a["curve"])


def test_window_variant_learns_inverted_pendulum_above_the_random_policy():
    # 8 iterations of PPO's defaults with the GRU policy (16384 steps), as the PPO test
    pytest.importorskip("mujoco")
    from test_deep_a2c import _random_return

    random_ret = _random_return("InvertedPendulum-v4")
    res = algos.train("gru_ppo_window", "InvertedPendulum-v4", RecurrentPPOConfig(total_steps=8 * 2048), 0,
                      log=None, eval_episodes=5)
    first10 = np.mean([e[1] for e in res["episodes"][:10]])
    last10 = np.mean([e[1] for e in res["episodes"][-10:]])
    assert first10 < 3 * random_ret
    assert last10 > 5 * random_ret, (last10, random_ret)
    assert np.mean(res["eval_returns"]) > 5 * random_ret


@pytest.mark.bitwise
@pytest.mark.parametrize("variant", ["window", "episode"])
def test_resume_from_a_mid_episode_checkpoint_is_bit_identical_to_an_uninterrupted_run(variant, tmp_path):
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count. The checkpoint
    stores every array exactly."""
    pytest.importorskip("mujoco")
    from rvf_tabular.deep.checkpoint import CheckpointMismatch, load_checkpoint

    cfg = RecurrentPPOConfig(total_steps=4 * 128, num_steps=128, num_minibatches=4, update_epochs=2,
                             hidden=(8, 8), gru_hidden=8, variant=variant, noise=0.1)
    full = algos.train(f"gru_ppo_{variant}", "InvertedPendulum-v4", cfg, 7, run_dir=tmp_path / "a", log=None,
                       eval_episodes=2)
    run = tmp_path / "b"
    ck = str(run / "checkpoint.npz")
    part = algos.train(f"gru_ppo_{variant}", "InvertedPendulum-v4", cfg, 7, run_dir=run, log=None, stop_after=2)
    assert not part["finished"]
    meta, arrays = load_checkpoint(ck)
    assert meta["iteration"] == 2 and meta["runner"]["ep_length"][0] > 0       # killed mid-episode
    assert np.any(arrays["state_gru_h"] != 0)                                         # the carried hidden state
    resumed = algos.train(f"gru_ppo_{variant}", "InvertedPendulum-v4", cfg, 7, run_dir=run, resume=True, log=None,
                          eval_episodes=2)
    np.testing.assert_array_equal(resumed["agent"].params.data, full["agent"].params.data)
    assert resumed["episodes"] == full["episodes"]
    assert _strip(resumed["curve"]) == _strip(full["curve"])
    assert resumed["eval_returns"] == full["eval_returns"]
    import dataclasses
    with pytest.raises(CheckpointMismatch, match="seed"):
        algos.train(f"gru_ppo_{variant}", "InvertedPendulum-v4", cfg, 8, run_dir=run, resume=True, log=None)
    with pytest.raises(CheckpointMismatch, match="gru_hidden"):
        algos.train(f"gru_ppo_{variant}", "InvertedPendulum-v4", dataclasses.replace(cfg, gru_hidden=4), 7,
                    run_dir=run, resume=True, log=None)
