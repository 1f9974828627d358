"""The algorithm table: configs by name, one tiny run of each through train, registering a
critic (in process and through ``experiments.mujoco --plugin``), and a task of the user's own module."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from rvf_tabular.deep import algos

pytestmark = pytest.mark.usefixtures("single_threaded_blas")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_cli(*args, module="experiments.mujoco"):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_configs_carry_each_algorithms_defaults():
    assert algos.BUILT_IN == ("ppo", "rppo", "ppo_large", "gru_ppo_window", "gru_ppo_episode", "a2c", "ra2c")
    assert algos.make_config("gru_ppo_window", total_steps=2048, noise=0.1).variant == "window"
    assert algos.make_config("gru_ppo_episode", total_steps=2048).variant == "episode"
    c = algos.make_config("ra2c", total_steps=800, lr=1e-3)
    assert (c.lr, c.num_envs, c.num_steps, c.steps_trained) == (1e-3, 16, 5, 800)
    assert algos.critic_defaults("rppo") == {"backprop_steps": 5, "beta_lr": 3e-4, "clip": "joint",
                                             "beta_max_grad_norm": 0.5, "beta_lr_schedule": "main"}
    assert algos.critic_defaults("ppo") == {} and algos.critic_defaults("a2c") == {}
    assert "adv_norm" not in algos.entry("a2c").options and "adv_norm" in algos.entry("ppo").options
    with pytest.raises(ValueError, match="algo"):
        algos.make_config("lstm", total_steps=10)
    with pytest.raises(TypeError, match="A2CConfig"):
        algos.build("a2c", "Pendulum-v1", algos.make_config("ppo", total_steps=10), 0)


def test_the_larger_ppo_takes_its_width_from_the_one_env_it_builds(monkeypatch):
    pytest.importorskip("mujoco")
    import gymnasium

    made = []
    real = gymnasium.make
    monkeypatch.setattr(gymnasium, "make", lambda *a, **k: made.append(a[0]) or real(*a, **k))
    for env_id in ("Hopper-v4", "Walker2d-v4"):
        run = algos.build("ppo_large", env_id, algos.make_config("ppo_large", total_steps=2048), 0)
        assert run.cfg.hidden == (80, 80) and run.signature["config"]["hidden"] == [80, 80]
        assert run.signature["algo"] == run.name == "ppo_large"
        run.runner.close()
    assert made == ["Hopper-v4", "Walker2d-v4"]                              # one env per run


def test_a_config_comes_back_from_a_signature():
    from rvf_tabular.deep.common import signature_config

    cfg = algos.make_config("gru_ppo_episode", total_steps=4096, noise=0.1, hidden=(8, 8))
    sig = json.loads(json.dumps({"env_id": "Hopper-v4", "config": signature_config(cfg)}))
    assert algos.config_from_signature("gru_ppo_episode", sig) == cfg
    with pytest.raises(ValueError, match="does not make a config"):
        algos.config_from_signature("ppo", {"config": {"no_such_field": 1}})


@pytest.mark.parametrize("algo", algos.BUILT_IN)
def test_every_algorithm_trains_and_returns_the_one_result_shape(algo):
    pytest.importorskip("mujoco")
    small = {"hidden": (8, 8)}
    if algo not in ("a2c", "ra2c"):
        small.update(num_steps=128, num_minibatches=4, update_epochs=1)
    if algo == "ppo_large":
        small.pop("hidden")
    cfg = algos.make_config(algo, total_steps=256, noise=0.1, **small)
    res = algos.train(algo, "InvertedPendulum-v4", cfg, 0, log=None, eval_episodes=1)
    assert res["finished"] and res["curve"][-1]["global_step"] == cfg.steps_trained
    for row in res["curve"]:
        for k in ("global_step", "wall_time", "return_recent", "policy_loss", "value_loss", "explained_variance"):
            assert k in row, k
    assert len(res["eval_returns"]) == 1 and res["signature"]["seed"] == 0
    assert all(len(e) == 3 for e in res["episodes"])
    if algo in ("ra2c", "rppo"):
        assert "beta_mean" in res["curve"][-1] and "beta_std" in res["curve"][-1]


def test_a_registered_critic_trains_by_name_and_a_name_is_taken_once():
    from rvf_tabular.deep.critics import MLPCritic

    if "mlp_again_test" not in algos.names():
        algos.register_critic("mlp_again_test", MLPCritic)
    with pytest.raises(ValueError, match="already registered"):
        algos.register_critic("mlp_again_test", MLPCritic)
    with pytest.raises(ValueError, match="already registered"):
        algos.register_critic("rppo", MLPCritic)
    cfg = algos.make_config("mlp_again_test", total_steps=256, num_steps=128, num_minibatches=4, update_epochs=1)
    res = algos.train("mlp_again_test", "Pendulum-v1", cfg, 0, log=None)
    ref = algos.train("ppo", "Pendulum-v1", cfg, 0, log=None)
    assert res["signature"]["algo"] == "mlp_again_test"
    np.testing.assert_array_equal(res["agent"].params.data, ref["agent"].params.data)   # the same critic


def test_a_plugin_file_registers_a_critic_that_the_cli_trains(tmp_path):
    out = tmp_path / "run"
    proc = run_cli("--plugin", "tests/plugin_critic.py", "--algo", "ppo_unclipped_v", "--env", "Pendulum-v1",
                   "--steps", "2048", "--eval-episodes", "1", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["algo"] == res["signature"]["algo"] == "ppo_unclipped_v" and res["finished"]
    assert "[ppo_unclipped_v Pendulum-v1 seed 0] iter 1/1" in proc.stderr


@pytest.mark.parametrize("plugin, needle", [
    ("tests/no_such_plugin.py", "no such file"),
    ("no_such_module_xyz", "failed to import"),
    ("json", "registers no algorithm"),
    ("tests/plugin_clash.py", "already registered"),
])
def test_a_bad_plugin_is_one_line_and_exit_2(plugin, needle, tmp_path):
    proc = run_cli("--plugin", plugin, "--algo", "ppo", "--env", "Pendulum-v1", "--steps", "2048",
                   "--out", str(tmp_path / "run"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "--plugin" in lines[0], proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("algo", ["ppo", "rppo"])
@pytest.mark.parametrize("env_id", ["point_mass:PointMass-v0", "Pendulum-v1"])
def test_ppo_and_rppo_train_on_a_users_own_task_and_on_pendulum(algo, env_id, tmp_path):
    from rvf_tabular.deep.envs import check_env_id

    check_env_id(env_id)                             # imports the module, which registers the task
    cfg = algos.make_config(algo, total_steps=3 * 128, num_steps=128, num_minibatches=4, update_epochs=2,
                            noise=0.1)
    res = algos.train(algo, env_id, cfg, 0, log=None, eval_episodes=1, run_dir=tmp_path)
    assert res["finished"] and len(res["curve"]) == 3 and res["signature"]["env_id"] == env_id
    assert all(np.isfinite(r["value_loss"]) for r in res["curve"]) and res["episodes"]
    again = algos.train(algo, env_id, cfg, 0, log=None)                 # one seed, one result
    np.testing.assert_array_equal(again["agent"].params.data, res["agent"].params.data)


def test_the_cli_imports_a_users_module_for_its_env(tmp_path):
    out = tmp_path / "run"
    proc = run_cli("--env", "tests.point_mass:PointMass-v0", "--algo", "rppo", "--steps", "2048",
                   "--eval-episodes", "1", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "results.json").read_text())["env_id"] == "tests.point_mass:PointMass-v0"
    for env, needle in (("no_such_module_xyz:Task-v0", "cannot be imported"),
                        ("tests.point_mass:NoTask-v0", "registers no NoTask-v0")):
        proc = run_cli("--env", env, "--steps", "2048", "--out", str(tmp_path / "bad"))
        assert proc.returncode == 2 and needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_a_plugin_loads_once_and_its_algorithm_is_a_sweep_entry_whose_runs_import_it():
    from experiments import mujoco_sweep as sweep

    path = os.path.join(ROOT, "tests", "plugin_critic.py")
    assert algos.load_plugin(path) == ("ppo_unclipped_v",)
    assert algos.load_plugin(path) == ("ppo_unclipped_v",)           # again: not imported twice
    assert "ppo_unclipped_v" in algos.methods() and algos.method_settings("ppo_unclipped_v") == ("ppo_unclipped_v", {})
    spec, = sweep.build_specs(["Pendulum-v1"], ["ppo_unclipped_v"], [0.0], [0], 2048, 5, 0, plugins=[path])
    argv = sweep.run_argv(spec, "OUT", resume=False)
    assert argv[:2] == ["--plugin", path] and argv[argv.index("--algo") + 1] == "ppo_unclipped_v"
    assert "--backprop-steps" not in argv                              # not a setting of this critic
