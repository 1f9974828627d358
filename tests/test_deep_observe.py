"""--observe: which components of each task's observation are joint positions and which are velocities.

Each layout of ``rvf_tabular.deep.observe`` is checked against the simulator: the state is set to
known qpos / qvel values, and the env's own observation must hold qpos (or its sin / cos) exactly
at the position indices and qvel exactly at the velocity indices.
"""
import warnings

import numpy as np
import pytest

pytest.importorskip("mujoco")

from rvf_tabular.deep.envs import EnvError, make_env
from rvf_tabular.deep.observe import observation_indices

# task -> (qpos components in the observation, how they appear)
TASKS = {"Hopper-v4": 1, "Walker2d-v4": 1, "HalfCheetah-v4": 1, "Swimmer-v4": 2, "Hopper-v5": 1}


@pytest.fixture(autouse=True)
def in_a_temporary_folder(tmp_path, monkeypatch):
    """MuJoCo writes its model compiler's warnings (HalfCheetah's XML has a deprecated attribute) to
    MUJOCO_LOG.TXT in the working folder: these tests run in a temporary one, not in the checkout."""
    monkeypatch.chdir(tmp_path)


def _state(env, seed=0):
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    qpos = u.init_qpos + rng.uniform(-0.3, 0.3, u.model.nq)
    qvel = rng.uniform(-2.0, 2.0, u.model.nv)          # inside every clip (+-10)
    u.set_state(qpos, qvel)
    return qpos, qvel, np.asarray(u._get_obs())


@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_locomotion_layout_matches_qpos_and_qvel(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = make_env(env_id)
    env.reset(seed=0)
    qpos, qvel, obs = _state(env)
    pos, vel = (observation_indices(env_id, obs.size, o) for o in ("positions", "velocities"))
    np.testing.assert_array_equal(obs[pos], qpos[TASKS[env_id]:])
    np.testing.assert_array_equal(obs[vel], qvel)
    assert sorted(np.r_[pos, vel]) == list(range(obs.size))
    env.close()


@pytest.mark.parametrize("env_id", ["InvertedDoublePendulum-v4", "InvertedDoublePendulum-v5"])
def test_double_pendulum_layout(env_id):
    env = make_env(env_id)
    env.reset(seed=0)
    qpos, qvel, obs = _state(env)
    pos, vel = (observation_indices(env_id, obs.size, o) for o in ("positions", "velocities"))
    np.testing.assert_array_equal(obs[vel], qvel)
    np.testing.assert_array_equal(obs[pos[:5]], np.r_[qpos[:1], np.sin(qpos[1:]), np.cos(qpos[1:])])
    assert list(pos[5:]) == list(range(8, obs.size))          # constraint forces: kept with the positions
    env.close()


def test_wrapped_env_observes_the_selected_components_and_all_is_unwrapped():
    full, masked = make_env("Hopper-v4"), make_env("Hopper-v4", "positions")
    assert type(full) is type(make_env("Hopper-v4"))          # "all": no wrapper at all
    assert masked.observation_space.shape == (5,)
    a, _ = full.reset(seed=3)
    b, _ = masked.reset(seed=3)
    np.testing.assert_array_equal(b, a[:5])
    act = full.action_space.sample()
    np.testing.assert_array_equal(masked.step(act)[0], full.step(act)[0][:5])
    np.testing.assert_array_equal(make_env("Hopper-v4", "velocities").reset(seed=3)[0], a[5:])


def test_unknown_task_or_setting_is_one_line():
    with pytest.raises(EnvError, match="observe 'positions' is defined for the tasks"):
        make_env("Pendulum-v1", "positions")
    with pytest.raises(EnvError, match="observe must be one of"):
        make_env("Hopper-v4", "speeds")
    make_env("Pendulum-v1", "all").close()


def test_ppo_trains_on_positions_with_noise_and_records_it():
    from rvf_tabular.deep.common import run_signature
    from rvf_tabular.deep import algos
    from rvf_tabular.deep.ppo import PPOConfig

    cfg = PPOConfig(total_steps=2 * 256, num_steps=256, num_minibatches=4, update_epochs=1,
                    observe="positions", noise=0.1)
    res = algos.train("ppo", "Hopper-v4", cfg, 0, log=None)
    assert res["agent"].params.data.size > 0 and res["obs_norm"].rms.mean.shape == (5,)
    assert res["signature"]["config"]["observe"] == "positions"
    # "all" is left out of the signature, so checkpoints made before the option existed still match
    assert "observe" not in run_signature("Hopper-v4", "ppo", 0, PPOConfig())["config"]
    with pytest.raises(ValueError, match="observe must be one of"):
        PPOConfig(observe="speeds")


def test_cli_and_sweep_name_and_check_the_setting(tmp_path, capsys):
    from experiments import mujoco, mujoco_sweep

    from rvf_tabular.deep.runs import run_name

    assert run_name("Hopper-v4", "rppo", 0.0, 2, "positions") == "Hopper-v4_rppo_positions_noise0_seed2"
    assert run_name("Hopper-v4", "rppo", 0.1, 2) == "Hopper-v4_rppo_noise0.1_seed2"
    spec = mujoco_sweep.build_specs(["Hopper-v4"], ["ppo"], [0.0], [0], 2048, 5, 0, "positions")[0]
    assert mujoco_sweep.run_name(spec) == "Hopper-v4_ppo_positions_noise0_seed0"
    assert mujoco_sweep.run_argv(spec, "x", False)[-3:-1] == ["--observe", "positions"]
    for argv in (["--env", "Pendulum-v1", "--observe", "positions", "--out", str(tmp_path / "a")],):
        with pytest.raises(SystemExit) as e:
            mujoco.main(argv)
        assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        mujoco_sweep.main(["--envs", "Pendulum-v1", "--observe", "positions", "--out", str(tmp_path / "s")])
    assert e.value.code == 2 and not (tmp_path / "s").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("--observe 'positions' is defined" in line for line in err)
