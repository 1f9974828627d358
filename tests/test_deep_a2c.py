"""A2C and R-A2C: n-step returns and RMSprop by hand, the loss gradient against finite differences,
beta = 1 gives A2C's update exactly, the vector env, and bit-identical training."""

import numpy as np
import pytest

from rvf_tabular.deep import ppo as P
from rvf_tabular.deep import algos
from rvf_tabular.deep.a2c import A2CBatch, A2CConfig, a2c_batch, a2c_loss_and_grad, make_rmsprop
from rvf_tabular.deep.optim import RMSprop
from rvf_tabular.deep.optim import ParamGroup
from rvf_tabular.deep.rppo import RecurrentCritic, rvf_online
from gradcheck import rel_err

OBS, ACT = 3, 2


pytestmark = pytest.mark.usefixtures("single_threaded_blas")


# ------------------------------------------------------------------------------ pure functions
def test_a2c_targets_are_the_rollouts_returns_bootstrapped_after_its_last_step():
    """a2c_batch: returns.n_step_returns over a [T, N] rollout (time first), V(s_t) and V(s'_t) from
    the critic's first head; the hand computation is test_returns' (gamma 0.5)."""
    r = np.array([[1.0], [2.0], [3.0], [4.0]])
    v = np.array([[10.0], [20.0], [30.0], [40.0]])
    vn = np.array([[0.0], [0.0], [6.0], [8.0]])              # V(s'_2) = 6 (final obs), V(s_4) = 8
    term = np.array([[False], [True], [False], [False]])
    trunc = np.array([[False], [False], [True], [False]])
    z = np.zeros((4, 1, OBS))
    ro = P.Rollout(z, np.zeros((4, 1, ACT)), None, None, r, term, trunc, np.zeros((4, 1), bool), v[..., None],
                   vn[..., None])
    for truncation, want in (("cut", [2, 2, 30, 8]), ("bootstrap", [2, 2, 6, 8]), ("terminate", [2, 2, 3, 8])):
        batch = a2c_batch(ro, A2CConfig(gamma=0.5, truncation=truncation))
        np.testing.assert_array_equal(batch.returns[:, 0], want)
        assert batch.obs is ro.obs and batch.vb_prev is None


def test_rmsprop_two_steps_match_hand_computation_and_torch_semantics():
    p = np.array([1.0, -2.0])
    opt = RMSprop(2, [ParamGroup("all", slice(0, 2), lr=0.01)], alpha=0.99, eps=1e-5, dtype=np.float64)
    g1, g2 = np.array([0.5, -0.1]), np.array([-0.3, 0.2])
    opt.step(p, g1.copy())
    v1 = 0.01 * g1 ** 2
    e1 = np.array([1.0, -2.0]) - 0.01 * g1 / (np.sqrt(v1) + 1e-5)
    np.testing.assert_allclose(p, e1, rtol=1e-15)
    # step 1 by hand: v = 0.01 * 0.25 = 0.0025, sqrt = 0.05, so p0 moves by 0.01 * 0.5 / 0.05001
    assert p[0] == pytest.approx(1.0 - 0.01 * 0.5 / 0.05001, rel=1e-14)
    opt.step(p, g2.copy())
    v2 = 0.99 * v1 + 0.01 * g2 ** 2
    np.testing.assert_allclose(p, e1 - 0.01 * g2 / (np.sqrt(v2) + 1e-5), rtol=1e-15)
    np.testing.assert_allclose(opt.v, v2, rtol=1e-15)


def test_rmsprop_clips_jointly_before_the_step():
    p = np.zeros(4)
    opt = RMSprop(4, [ParamGroup("a", slice(0, 2), 0.1), ParamGroup("b", slice(2, 4), 0.1)], dtype=np.float64,
                  joint_max_grad_norm=1.0)
    g = np.array([3.0, 4.0, 0.0, 0.0])
    norms = opt.step(p, g)
    assert norms == {"joint": 5.0}
    np.testing.assert_allclose(g, [3 / (5 + 1e-6), 4 / (5 + 1e-6), 0, 0], rtol=1e-15)
    with pytest.raises(ValueError, match="alpha"):
        RMSprop(2, [], alpha=1.0)


# ------------------------------------------------------------------------------------ losses
def _cfg(**kw):
    return A2CConfig(hidden=(5, 4), dtype="float64", num_envs=3, num_steps=4, **kw)


def _problem(cfg, recurrent, seed=0, beta_one=False):
    rng = np.random.default_rng(seed)
    if recurrent:
        agent = P.make_agent(OBS, ACT, cfg, np.random.default_rng(1), RecurrentCritic,
                             backprop_steps=cfg.backprop_steps)
    else:
        agent = P.make_agent(OBS, ACT, cfg, np.random.default_rng(1))
    if recurrent and beta_one:
        agent.critic.beta.W[-1][...] = 0.0
        agent.critic.beta.b[-1][...] = 40.0                 # sigmoid(40) == 1.0 exactly
    T, N = cfg.num_steps, cfg.num_envs
    starts = rng.random((T, N)) < 0.3
    batch = A2CBatch(rng.normal(size=(T, N, OBS)), rng.normal(size=(T, N, ACT)), rng.normal(size=(T, N)),
                     starts, rng.normal(size=N) if recurrent else None)
    return agent, batch


@pytest.mark.parametrize("recurrent,n", [(False, 5), (True, 1), (True, 3), (True, 5)])
def test_a2c_loss_gradient_matches_finite_differences(recurrent, n):
    cfg = _cfg(ent_coef=0.01, backprop_steps=n)
    agent, batch = _problem(cfg, recurrent, seed=n)
    if recurrent:
        agent.params.data[agent.params.group_slices["beta"]] *= 2.0      # beta spread out, not ~0.5
    p = agent.params
    # the policy term holds A = R - V fixed: the finite difference must too
    info = a2c_loss_and_grad(agent, batch, cfg)
    g = p.grad.copy()
    M = cfg.batch_size
    logp_of = lambda: P.gaussian_log_prob(batch.actions.reshape(M, -1),
                                          agent.actor.mean.forward(batch.obs.reshape(M, -1))[0],
                                          agent.actor.log_std)[0]
    pred0, init0 = _prediction(agent, batch, cfg)
    adv_fixed = batch.returns.reshape(M) - pred0

    def f():
        pred, _ = _prediction(agent, batch, cfg, init0)        # the window's initial V^beta is detached
        v_loss = float(np.mean((batch.returns.reshape(M) - pred) ** 2))
        return (-float(np.mean(adv_fixed * logp_of())) + cfg.vf_coef * v_loss
                - cfg.ent_coef * P.gaussian_entropy(agent.actor.log_std))

    assert info["loss"] == pytest.approx(f(), rel=1e-12)                 # same loss, written independently
    assert info["value_loss"] == pytest.approx(float(np.mean((batch.returns.reshape(M) - pred0) ** 2)), rel=1e-12)
    num = np.zeros_like(g)
    for i in range(p.size):
        x0 = p.data[i]
        p.data[i] = x0 + 1e-6
        fp = f()
        p.data[i] = x0 - 1e-6
        fm = f()
        p.data[i] = x0
        num[i] = (fp - fm) / 2e-6
    prefixes = ("actor/", "critic/") + (("beta/",) if recurrent else ())
    for prefix in prefixes:
        sl = p.prefix_slice(prefix)
        assert np.linalg.norm(g[sl]) > 1e-4, prefix
        assert rel_err(g[sl], num[sl]) < 1e-6, prefix


def _prediction(agent, batch, cfg, init=None):
    """V (A2C) or V^beta over each window, loop by loop (R-A2C), written independently of the module.

    Returns (predictions [M], the V^beta before each window [T, N]); ``init`` given holds that fixed.
    """
    T, N, D = batch.obs.shape
    c = agent.critic
    v = c.v.forward(batch.obs.reshape(T * N, D))[0][:, 0].reshape(T, N)
    if not isinstance(c, RecurrentCritic):
        return v.reshape(-1), None
    beta = 1 / (1 + np.exp(-c.beta.forward(batch.obs.reshape(T * N, D))[0][:, 0].reshape(T, N)))
    n = c.n
    out, before = np.empty((T, N)), np.empty((T, N))
    for e in range(N):
        for t in range(T):
            k0 = max(t - n + 1, 0)
            # V^beta before the window, from the stream (as stored): carry, or the online value at k0-1
            vb = batch.vb_prev[e] if k0 == 0 else rvf_online(v[:k0, e], beta[:k0, e], batch.starts[:k0, e],
                                                               batch.vb_prev[e])[-1]
            if init is not None:
                vb = init[t, e]
            before[t, e] = vb
            for k in range(k0, t + 1):
                vb = v[k, e] if batch.starts[k, e] else beta[k, e] * v[k, e] + (1 - beta[k, e]) * vb
            out[t, e] = vb
    return out.reshape(-1), before


@pytest.mark.bitwise
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_with_beta_fixed_at_one_the_ra2c_update_equals_the_a2c_update_exactly(dtype):
    """Bit-identical on any machine: the shared actor and V networks multiply arrays of the same shapes
    in both agents (one BLAS kernel per shape), and beta = sigmoid(40) = 1.0 exactly makes the
    extra terms exact zeros."""
    cfg = A2CConfig(hidden=(8, 8), dtype=dtype, num_envs=4, num_steps=5)
    a2c, batch = _problem(cfg, False, seed=3)
    ra2c, batch_r = _problem(cfg, True, seed=3, beta_one=True)
    n_main = a2c.params.size
    assert np.array_equal(a2c.params.data, ra2c.params.data[:n_main])
    opt_a, opt_r = make_rmsprop(a2c, cfg), make_rmsprop(ra2c, cfg)
    beta0 = ra2c.params.data[n_main:].copy()
    rng = np.random.default_rng(7)
    for it in range(3):
        obs = rng.normal(size=batch.obs.shape).astype(dtype)
        act = rng.normal(size=batch.actions.shape).astype(dtype)
        ret = rng.normal(size=batch.returns.shape)
        st = rng.random(batch.starts.shape) < 0.3
        ia = a2c_loss_and_grad(a2c, A2CBatch(obs, act, ret, st), cfg)
        ir = a2c_loss_and_grad(ra2c, A2CBatch(obs, act, ret, st, rng.normal(size=cfg.num_envs)), cfg)
        assert ir["beta_mean"] == 1.0
        for k in ("loss", "policy_loss", "value_loss", "entropy"):
            assert ia[k] == ir[k], k
        assert np.array_equal(a2c.params.grad, ra2c.params.grad[:n_main])
        assert opt_a.step(a2c.params.data, a2c.params.grad) == opt_r.step(ra2c.params.data, ra2c.params.grad)
        assert np.array_equal(a2c.params.data, ra2c.params.data[:n_main])
    assert np.array_equal(ra2c.params.data[n_main:], beta0)


# ------------------------------------------------------------------------------- env runner
@pytest.mark.bitwise
def test_stepping_one_env_matches_ppo_collect_bit_for_bit():
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    pytest.importorskip("mujoco")
    from rvf_tabular.deep.rollout import EnvRunner

    cfg = P.PPOConfig(num_steps=200, noise=0.1)
    runner = EnvRunner.from_config("Hopper-v4", cfg, np.random.default_rng(5), np.random.default_rng(9))
    streams = EnvRunner("Hopper-v4", 1, gamma=cfg.gamma, obs_clip=10.0, reward_clip=10.0, noise=0.1,
                        dtype="float32", env_rng=np.random.default_rng(5), noise_rng=np.random.default_rng(9))
    agent = P.make_agent(11, 3, cfg, np.random.default_rng(0))
    ro = runner.collect(agent, 200, np.random.default_rng(1)).env(0)
    obs, rew, starts = [], [], []
    for t in range(200):
        obs.append(streams.obs[0].copy())
        starts.append(streams.episode_start[0])
        rew.append(streams.step(ro.actions[t:t + 1], t).rewards[0])
    assert ro.episode_start[1:].sum() >= 2                           # Hopper falls: several resets
    np.testing.assert_array_equal(np.array(starts), ro.episode_start)
    np.testing.assert_array_equal(np.array(obs), ro.obs)
    np.testing.assert_array_equal(np.array(rew), ro.rewards)


# ---------------------------------------------------------------------------------- training
def _strip(curve):
    return [{k: v for k, v in r.items() if k not in {"wall_time", "sps"}} for r in curve]


@pytest.mark.bitwise
@pytest.mark.parametrize("algo", ["a2c", "ra2c"])
def test_training_is_bit_identical_for_a_seed_and_differs_for_another(algo):
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    pytest.importorskip("mujoco")
    cfg = A2CConfig(total_steps=40 * 80, hidden=(8, 8), log_every=10, noise=0.1)
    a = algos.train(algo, "InvertedPendulum-v4", cfg, 3, log=None)
    b = algos.train(algo, "InvertedPendulum-v4", cfg, 3, log=None)
    c = algos.train(algo, "InvertedPendulum-v4", cfg, 4, log=None)
    np.testing.assert_array_equal(a["agent"].params.data, b["agent"].params.data)
    assert _strip(a["curve"]) == _strip(b["curve"]) and a["episodes"] == b["episodes"]
    assert not np.array_equal(a["agent"].params.data, c["agent"].params.data)
    assert a["finished"] and [r["global_step"] for r in a["curve"]] == [800, 1600, 2400, 3200]
    if algo == "ra2c":
        assert all(0.0 < r["beta_mean"] < 1.0 and r["beta_std"] > 0 for r in a["curve"])
    # the episodes' global steps are increasing and within the run
    steps = [e[0] for e in a["episodes"]]
    assert steps == sorted(steps) and 0 < steps[-1] <= 3200


def test_bad_a2c_config_is_rejected_naming_the_argument():
    with pytest.raises(ValueError, match="num_envs"):
        A2CConfig(num_envs=0)
    with pytest.raises(ValueError, match="lr"):
        A2CConfig(lr=-1.0)
    with pytest.raises(ValueError, match="truncation"):
        A2CConfig(truncation="x")


def _random_return(env_id, episodes=20, seed=0):
    from rvf_tabular.deep.envs import make_env

    env, rng, rets = make_env(env_id), np.random.default_rng(seed), []
    for i in range(episodes):
        env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(rng.uniform(env.action_space.low, env.action_space.high))
            total, done = total + r, term or trunc
        rets.append(total)
    return float(np.mean(rets))


@pytest.mark.parametrize("algo", ["a2c", "ra2c"])
def test_a2c_and_ra2c_learn_inverted_pendulum_above_the_random_policy(algo):
    # the paper's defaults (lr 1e-4, 16 envs x 5 steps), 500 updates = 40000 steps: a few seconds
    pytest.importorskip("mujoco")
    random_ret = _random_return("InvertedPendulum-v4")
    res = algos.train(algo, "InvertedPendulum-v4", A2CConfig(total_steps=40_000), 0, log=None, eval_episodes=5)
    first10 = np.mean([e[1] for e in res["episodes"][:10]])
    last10 = np.mean([e[1] for e in res["episodes"][-10:]])
    assert first10 < 3 * random_ret
    assert last10 > 3 * random_ret, (last10, random_ret)
    assert np.mean(res["eval_returns"]) > 3 * random_ret


@pytest.mark.bitwise
@pytest.mark.parametrize("algo", ["a2c", "ra2c"])
def test_resume_from_a_mid_episode_checkpoint_is_bit_identical_to_an_uninterrupted_run(algo, tmp_path):
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count. The checkpoint
    stores every array exactly."""
    pytest.importorskip("mujoco")
    from rvf_tabular.deep.checkpoint import CheckpointMismatch, load_checkpoint

    cfg = A2CConfig(total_steps=40 * 80, hidden=(8, 8), log_every=10, noise=0.1)
    full = algos.train(algo, "InvertedPendulum-v4", cfg, 5, run_dir=tmp_path / "a", log=None, eval_episodes=2)
    run = tmp_path / "b"
    ck = str(run / "checkpoint.npz")
    part = algos.train(algo, "InvertedPendulum-v4", cfg, 5, run_dir=run, log=None, stop_after=20)
    assert not part["finished"] and len(part["curve"]) == 2
    meta, _ = load_checkpoint(ck)
    assert meta["update"] == 20 and meta["runner"]["env_exact"] and max(meta["runner"]["ep_length"]) > 0
    resumed = algos.train(algo, "InvertedPendulum-v4", cfg, 5, run_dir=run, resume=True, log=None, eval_episodes=2)
    assert resumed["finished"]
    np.testing.assert_array_equal(resumed["agent"].params.data, full["agent"].params.data)
    assert resumed["episodes"] == full["episodes"]
    assert _strip(resumed["curve"]) == _strip(full["curve"])
    assert resumed["eval_returns"] == full["eval_returns"]
    with pytest.raises(CheckpointMismatch, match="noise"):
        algos.train(algo, "InvertedPendulum-v4", A2CConfig(total_steps=40 * 80, hidden=(8, 8), log_every=10), 5,
                    run_dir=run, resume=True, log=None)
