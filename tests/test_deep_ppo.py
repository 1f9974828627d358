"""PPO end to end: it learns InvertedPendulum, resume is bit-identical, checkpoints are atomic."""
import dataclasses

import numpy as np
import pytest

pytest.importorskip("mujoco")

from rvf_tabular.deep import ppo as P
from rvf_tabular.deep.envs import make_env
from rvf_tabular.deep.checkpoint import CheckpointMismatch, load_checkpoint, save_checkpoint
from rvf_tabular.deep.common import training_streams
from rvf_tabular.deep import algos
from rvf_tabular.deep.ppo import PPOConfig

TIMING_KEYS = {"wall_time", "sps", "rollout_s", "update_s"}


def random_policy_return(env_id, episodes=20, seed=0):
    env = make_env(env_id)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    rets = []
    for i in range(episodes):
        env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(rng.uniform(low, high))
            total += r
            done = term or trunc
        rets.append(total)
    return float(np.mean(rets))


def test_ppo_learns_inverted_pendulum_well_above_the_random_policy():
    # 8 iterations of CleanRL's defaults (16384 steps, lr annealed over them): a few seconds.
    random_ret = random_policy_return("InvertedPendulum-v4")
    res = algos.train("ppo", "InvertedPendulum-v4", PPOConfig(total_steps=8 * 2048), seed=0, log=None, eval_episodes=5)
    last10 = np.mean([e[1] for e in res["episodes"][-10:]])
    first10 = np.mean([e[1] for e in res["episodes"][:10]])
    assert first10 < 3 * random_ret                    # it starts out as a random-like policy
    assert last10 > 10 * random_ret, (last10, random_ret)
    assert np.mean(res["eval_returns"]) > 10 * random_ret
    curve = res["curve"]
    assert len(curve) == 8 and curve[-1]["global_step"] == 8 * 2048
    for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac"):
        assert all(np.isfinite(row[key]) for row in curve)
    # the learning rate is annealed linearly to 0: iteration i uses lr * (1 - (i-1)/N)
    np.testing.assert_allclose([row["lr"] for row in curve], 3e-4 * (1 - np.arange(8) / 8), rtol=1e-12)


def _short_cfg(**kw):
    return PPOConfig(total_steps=4 * 512, num_steps=512, num_minibatches=8, update_epochs=3, **kw)


def _strip(curve):
    return [{k: v for k, v in row.items() if k not in TIMING_KEYS} for row in curve]


@pytest.mark.bitwise
def test_resume_from_a_mid_episode_checkpoint_is_bit_identical_to_an_uninterrupted_run(tmp_path):
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count. The checkpoint
    stores every array exactly."""
    cfg = _short_cfg(noise=0.1)
    env_id = "InvertedPendulum-v4"
    full = algos.train("ppo", env_id, cfg, 7, run_dir=tmp_path / "a", log=None, eval_episodes=2)

    ck = str(tmp_path / "b" / "checkpoint.npz")
    part = algos.train("ppo", env_id, cfg, 7, run_dir=tmp_path / "b", log=None, stop_after=2)
    assert not part["finished"] and len(part["curve"]) == 2
    meta, _ = load_checkpoint(ck)
    assert meta["iteration"] == 2
    assert meta["runner"]["env_exact"] and meta["runner"]["ep_length"][0] > 0   # killed mid-episode
    assert not list((tmp_path / "b").glob(".checkpoint.npz.*"))                # no temporary file left
    resumed = algos.train("ppo", env_id, cfg, 7, run_dir=tmp_path / "b", resume=True, log=None, eval_episodes=2)

    assert resumed["finished"]
    np.testing.assert_array_equal(resumed["agent"].params.data, full["agent"].params.data)
    np.testing.assert_array_equal(resumed["obs_norm"].rms.mean, full["obs_norm"].rms.mean)
    np.testing.assert_array_equal(resumed["obs_norm"].rms.var, full["obs_norm"].rms.var)
    assert resumed["episodes"] == full["episodes"]
    assert _strip(resumed["curve"]) == _strip(full["curve"])
    assert resumed["eval_returns"] == full["eval_returns"]


@pytest.mark.bitwise
def test_same_seed_is_bit_identical_and_another_seed_differs():
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    cfg = PPOConfig(total_steps=2 * 512, num_steps=512, num_minibatches=8, update_epochs=2)
    a = algos.train("ppo", "InvertedPendulum-v4", cfg, 3, log=None)
    b = algos.train("ppo", "InvertedPendulum-v4", cfg, 3, log=None)
    c = algos.train("ppo", "InvertedPendulum-v4", cfg, 4, log=None)
    np.testing.assert_array_equal(a["agent"].params.data, b["agent"].params.data)
    assert _strip(a["curve"]) == _strip(b["curve"])
    assert not np.array_equal(a["agent"].params.data, c["agent"].params.data)


def test_resume_refuses_a_checkpoint_of_another_configuration(tmp_path):
    d = tmp_path / "c"
    algos.train("ppo", "InvertedPendulum-v4", _short_cfg(), 1, run_dir=d, log=None, stop_after=1)
    with pytest.raises(CheckpointMismatch, match="noise"):
        algos.train("ppo", "InvertedPendulum-v4", _short_cfg(noise=0.1), 1, run_dir=d, resume=True, log=None)
    with pytest.raises(CheckpointMismatch, match="seed"):
        algos.train("ppo", "InvertedPendulum-v4", _short_cfg(), 2, run_dir=d, resume=True, log=None)


def test_a_crash_while_saving_leaves_the_previous_checkpoint_intact(tmp_path, monkeypatch):
    path = str(tmp_path / "ck.npz")
    save_checkpoint(path, {"iteration": 1}, {"params": np.arange(3.0)})

    def broken_savez(f, **arrays):
        f.write(b"partial garbage")
        raise KeyboardInterrupt("killed while saving")

    monkeypatch.setattr(P.np, "savez", broken_savez)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, {"iteration": 2}, {"params": np.arange(5.0)})
    monkeypatch.undo()
    meta, arrays = load_checkpoint(path)
    assert meta == {"iteration": 1}
    np.testing.assert_array_equal(arrays["params"], np.arange(3.0))
    assert not list(tmp_path.glob(".ck.npz.*"))           # the interrupted write left no temporary file


def test_truncated_episode_bootstraps_from_the_final_observation_or_is_cut():
    """A rollout that crosses a time limit stores V(final obs) for the truncated step; "cut" zeroes A there."""
    gym = pytest.importorskip("gymnasium")
    cfg = PPOConfig(total_steps=64, num_steps=64, num_minibatches=2, truncation="bootstrap")
    from rvf_tabular.deep.rollout import EnvRunner

    runner = EnvRunner.from_config("InvertedPendulum-v4", cfg, np.random.default_rng(0), np.random.default_rng(1))
    runner.envs[0] = gym.wrappers.TimeLimit(runner.env.unwrapped, max_episode_steps=5)   # every episode truncates at 5
    runner.obs[0] = runner.obs_norm(runner.env.reset(seed=0)[0])
    rng = np.random.default_rng(0)
    agent = P.make_agent(4, 1, cfg, rng)
    agent.actor.log_std[...] = -20.0          # near-deterministic, near-zero actions keep it balanced
    agent.actor.mean.W[-1][...] = 0.0
    ro = runner.collect(agent, 64, rng).env(0)
    assert ro.truncated.sum() >= 10 and not ro.terminated.any()
    t = int(np.flatnonzero(ro.truncated)[0])
    assert ro.episode_start[t + 1]
    # next_heads[t] is the critic at the final observation, not at the next episode's first one
    assert ro.next_heads[t, 0] != ro.heads[t + 1, 0]
    nt = int(np.flatnonzero(~ro.truncated)[0])
    assert ro.next_heads[nt, 0] == ro.heads[nt + 1, 0]
    adv, ret, pred = agent.critic.targets(ro, cfg)
    delta_t = ro.rewards[t] + cfg.gamma * float(ro.next_heads[t, 0]) - float(ro.heads[t, 0])
    assert adv[t] == pytest.approx(delta_t, rel=1e-12)   # trace cut, bootstrap kept
    cut = dataclasses.replace(cfg, truncation="cut")
    adv_c, ret_c, _ = agent.critic.targets(ro, cut)
    assert adv_c[t] == 0.0 and ret_c[t] == float(ro.heads[t, 0])          # the authors' proper time limits
    assert adv_c[t - 1] == pytest.approx(ro.rewards[t - 1] + cfg.gamma * float(ro.heads[t, 0])
                                         - float(ro.heads[t - 1, 0]), rel=1e-12)


@pytest.mark.bitwise
def test_sensor_noise_is_added_after_normalisation_with_its_own_stream_except_at_a_reset():
    """Bit-identical on any machine: with the last layer's W = 0 the action mean is its bias (every
    product term an exact zero), and the noise is added elementwise after normalisation."""
    cfg0, cfg1 = PPOConfig(num_steps=256), PPOConfig(num_steps=256, noise=0.1)
    from rvf_tabular.deep.rollout import EnvRunner

    clean = EnvRunner.from_config("Hopper-v4", cfg0, np.random.default_rng(5), np.random.default_rng(9))
    noisy = EnvRunner.from_config("Hopper-v4", cfg1, np.random.default_rng(5), np.random.default_rng(9))
    agent = P.make_agent(11, 3, cfg0, np.random.default_rng(0))
    agent.actor.mean.W[-1][...] = 0.0          # actions ignore the observation: both runners act alike
    ro_c = clean.collect(agent, 256, np.random.default_rng(1)).env(0)
    ro_n = noisy.collect(agent, 256, np.random.default_rng(1)).env(0)
    np.testing.assert_array_equal(ro_n.actions, ro_c.actions)
    np.testing.assert_array_equal(noisy.obs_norm.rms.mean, clean.obs_norm.rms.mean)   # clean statistics
    starts = ro_c.episode_start
    assert starts[0] and starts[1:].sum() >= 2                     # Hopper falls: several resets
    noise = 0.1 * np.random.default_rng(9).standard_normal((256, 11))   # one draw per env step
    diff = ro_n.obs.astype(np.float64) - ro_c.obs
    np.testing.assert_array_equal(diff[starts], 0.0)               # an episode's first obs is clean
    # step t-1 returned obs t: obs_t = z(s_t) + noise_{t-1} (clipped z is the same in both runners)
    t = np.flatnonzero(~starts)
    np.testing.assert_allclose(diff[t], noise[t - 1], atol=1e-6)
    with pytest.raises(ValueError, match="noise"):
        PPOConfig(noise=-0.1)


class _CriticWithBeta(P.MLPCritic):
    """A critic shaped like R-PPO's: an extra same-shape network in its own Adam group."""

    def __init__(self, layout, obs_dim, cfg, beta_lr=1e-3):
        super().__init__(layout, obs_dim, cfg)
        self.beta = P.MLP(layout, "beta", [obs_dim, *cfg.hidden, 1], group="beta")
        self.beta_lr = beta_lr

    def bind(self, params):
        super().bind(params)
        self.beta.bind(params)

    def init(self, rng):
        super().init(rng)
        self.beta.init(rng, [np.sqrt(2), np.sqrt(2), 1.0])

    @property
    def nets(self):
        return [self.v, self.beta]

    clip = "separate"

    def param_groups(self, params, cfg):
        return [P.ParamGroup("beta", params.group_slices["beta"], self.beta_lr, max_grad_norm=0.5)]

    def config(self):
        return {"beta_lr": self.beta_lr}

    def value_loss_and_grad(self, ro, idx, obs_mb, ret_mb, pred_old_mb, cfg, scale):
        loss = super().value_loss_and_grad(ro, idx, obs_mb, ret_mb, pred_old_mb, cfg, scale)
        for g in self.beta.gW + self.beta.gb:
            g[...] = 0.0
        return loss


def test_a_critic_can_add_a_network_with_its_own_adam_group_and_clip(tmp_path):
    cfg = PPOConfig(total_steps=512, num_steps=512, num_minibatches=4, update_epochs=1)
    agent = P.make_agent(4, 1, cfg, np.random.default_rng(0), _CriticWithBeta, beta_lr=1e-3)
    opt = P.make_optimizer(agent, cfg)
    assert [g.name for g in opt.groups] == ["main", "beta"]
    assert opt.groups[1].lr == 1e-3 and opt.groups[1].max_grad_norm == 0.5
    assert opt.groups[0].sl.stop == opt.groups[1].sl.start == agent.params.prefix_slice("beta/").start
    assert agent.n_heads == 2                       # V and beta both evaluated in the rollout
    obs_dim = make_env("InvertedPendulum-v4").observation_space.shape[0]
    twin = P.make_agent(obs_dim, 1, cfg, training_streams(0)["init"], _CriticWithBeta)   # train's init
    before = twin.critic.beta.W[0].copy()
    from rvf_tabular.deep.algos import names, register_critic

    if "with_beta_test" not in names():
        register_critic("with_beta_test", _CriticWithBeta)
    res = algos.train("with_beta_test", "InvertedPendulum-v4", cfg, 0, critic_kwargs={"beta_lr": 1e-3},
                      run_dir=tmp_path, log=None)
    np.testing.assert_array_equal(res["agent"].critic.beta.W[0], before)   # zero grads: untouched
    agent2, norm, meta = algos.restore_agent(str(tmp_path / "checkpoint.npz"))
    np.testing.assert_array_equal(agent2.params.data, res["agent"].params.data)
    assert norm.update is False and meta["iteration"] == 1


def test_non_finite_training_raises_a_divergence_error_naming_method_seed_and_episode(monkeypatch):
    """The learner's own numbers going non-finite (here the built-in critic's value loss) is a divergence;
    an env returning non-finite numbers for a finite action is the env's fault (tests/test_deep_bad_inputs.py)."""
    from rvf_tabular.core.errors import DivergenceError

    monkeypatch.setattr(P.MLPCritic, "value_loss_and_grad", lambda self, *args: float("nan"))
    cfg = PPOConfig(total_steps=1024, num_steps=512, num_minibatches=4, update_epochs=1)
    with pytest.raises(DivergenceError, match=r"ppo diverged .* seed 3 in episode \d+: .*iteration 1"):
        algos.train("ppo", "InvertedPendulum-v4", cfg, 3, log=None)


def test_a_checkpoint_in_the_earlier_one_env_format_resumes_bit_for_bit(tmp_path):
    """PPO checkpoints written before the env runners merged hold one env's state (runner_obs, env_blob,
    scalar episode counters); they resume and finish exactly as the run that was never stopped."""
    cfg = PPOConfig(total_steps=3 * 256, num_steps=256, num_minibatches=4, update_epochs=2, noise=0.1)
    whole = algos.train("ppo", "Hopper-v4", cfg, 4, log=None)
    algos.train("ppo", "Hopper-v4", cfg, 4, run_dir=tmp_path, log=None, stop_after=2)
    path = str(tmp_path / "checkpoint.npz")
    meta, arrays = load_checkpoint(path)
    r = meta["runner"]
    assert r["env_exact"] and len(r["returns"]) == 1
    assert r["reward"]["ret"] == r["returns"][0]          # the one env's return is the scaler's
    meta["runner"] = {"obs_count": r["obs_count"], "reward": r["reward"], "episode_start": r["episode_start"][0],
                      "ep_return": r["ep_return"][0], "ep_length": r["ep_length"][0], "noise_rng": r["noise_rng"],
                      "env_exact": True, "env": r["env"][0]}
    arrays["runner_obs"] = arrays.pop("streams_obs")[0]
    arrays["env_blob"] = arrays.pop("env_blob_0")
    save_checkpoint(path, meta, arrays)
    res = algos.train("ppo", "Hopper-v4", cfg, 4, run_dir=tmp_path, resume=True, log=None)
    np.testing.assert_array_equal(res["agent"].params.data, whole["agent"].params.data)
    assert res["episodes"] == whole["episodes"]
