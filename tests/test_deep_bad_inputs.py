"""Bad inputs on the deep side, each a one-line error naming what broke: an env that raises or returns
what gymnasium's API does not (wrong shape or type, None, NaN), a plugin's critic or algorithm doing
the same, a run summary with invalid settings, run folders the report cannot use, a killed writer's
temporaries, list flags given with spaces; and behaviours a slip would break silently (an episode
ending by truncation in the runner, a caller's config fields against an entry's defaults, no
evaluation of a stopped run, the tolerance of mujoco_reproduce at its boundary).

The CLI tests run in tmp_path (with the checkout on PYTHONPATH), the env and plugin files they load
are written there by the tests.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from rvf_tabular.deep import algos, runs
from rvf_tabular.deep.common import ProtocolError
from rvf_tabular.deep.critics import MLPCritic
from rvf_tabular.deep.envs import EnvError, EnvFault, check_env_id, make_env
from rvf_tabular.deep.normalize import ObservationNormalizer
from rvf_tabular.deep.ppo import PPO, PPOConfig, make_agent
from rvf_tabular.deep.rollout import EnvRunner, evaluate_policy

pytestmark = pytest.mark.usefixtures("single_threaded_blas")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = dict(total_steps=256, num_steps=128, num_minibatches=4, update_epochs=1, hidden=(8, 8))

ENV_FILE = '''
import gymnasium as gym
import numpy as np


class Task(gym.Env):
    """A 3-d observation, a 1-d action, 20-step episodes; from step 6 on it fails as ``fail`` says."""

    def __init__(self, fail=None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.fail, self.t = fail, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        if self.fail == "reset_raises":
            raise RuntimeError("no reset today")
        obs = self.np_random.normal(size=3)
        return obs if self.fail == "reset_obs_only" else (obs, {})

    def step(self, action):
        self.t += 1
        obs, r, f = np.full(3, float(action[0])), -float(action[0]) ** 2, self.fail if self.t > 5 else None
        if f == "raise":
            raise RuntimeError("the simulator blew up")
        if f == "old_api":
            return obs, r, False, {}
        if f == "array_flag":
            return obs, r, np.array([False, False]), False, {}
        obs = {"size": np.full(4, 0.5), "none": None, "nan": np.full(3, np.nan)}.get(f, obs)
        r = {"reward": None, "nan_reward": float("nan")}.get(f, r)
        return obs, r, False, False, {}


FAILS = {"FileTask-v0": None, "Raises-v0": "raise", "WrongSize-v0": "size", "NoneObs-v0": "none",
         "NaNObs-v0": "nan", "NoneReward-v0": "reward", "NaNReward-v0": "nan_reward", "OldApi-v0": "old_api",
         "ArrayFlag-v0": "array_flag", "ResetRaises-v0": "reset_raises", "ResetObsOnly-v0": "reset_obs_only"}
for name, fail in FAILS.items():          # the old API's 4-tuple without a TimeLimit, which would unpack it
    if name not in gym.registry:
        gym.register(id=name, entry_point=Task, kwargs={"fail": fail},
                     max_episode_steps=None if fail == "old_api" else 20)
'''

PLUGIN_FILE = '''
import numpy as np

from rvf_tabular.deep.algos import Entry, register_algorithm, register_critic
from rvf_tabular.deep.critics import MLPCritic
from rvf_tabular.deep.ppo import PPO, PPOConfig


class ShortTargets(MLPCritic):
    def targets(self, ro, cfg):
        adv, ret, pred = super().targets(ro, cfg)
        return adv[1:], ret[1:], pred[1:]


class NoTargets(MLPCritic):
    def targets(self, ro, cfg):
        return None


class NaNTargets(MLPCritic):
    def targets(self, ro, cfg):
        adv, ret, pred = super().targets(ro, cfg)
        return adv * np.nan, ret, pred


class RaisingTargets(MLPCritic):
    def targets(self, ro, cfg):
        raise ValueError("no targets today")


class NaNLoss(MLPCritic):
    def value_loss_and_grad(self, *args):
        super().value_loss_and_grad(*args)
        return float("nan")


class NoneLoss(MLPCritic):
    def value_loss_and_grad(self, *args):
        super().value_loss_and_grad(*args)


class ListStats(MLPCritic):
    def iteration_stats(self):
        return [1]


class DictUpdate(PPO):
    def update(self, batch):
        super().update(batch)
        return {"loss": 1.0}


class ShortRewards(PPO):
    def collect(self, step0):
        ro = super().collect(step0)
        ro.rewards = ro.rewards[:-1]
        return ro


for name, cls in (("bad_short_targets", ShortTargets), ("bad_no_targets", NoTargets),
                  ("bad_nan_targets", NaNTargets), ("bad_raising_targets", RaisingTargets),
                  ("bad_nan_loss", NaNLoss), ("bad_none_loss", NoneLoss), ("bad_list_stats", ListStats)):
    register_critic(name, cls)
for name, cls in (("bad_dict_update", DictUpdate), ("bad_short_rewards", ShortRewards)):
    register_algorithm(Entry(name, "a broken algorithm", PPOConfig,
                             lambda e, env, cfg, seed, kw, cls=cls: cls(env, cfg, seed, name=e.name,
                                                                        critic_cls=MLPCritic)))
'''

# what each broken env or plugin does, in the one line that names it (after "env 'FILE:ID': " or
# "algo 'NAME' of plugin 'FILE': "), with TINY's 128-step rollouts
ENV_FAULTS = {
    "Raises-v0": "step raised RuntimeError: the simulator blew up",
    "WrongSize-v0": "step returned an observation that is an array of shape (4,) and dtype float64, expected 3 real "
                    "numbers (an array of shape (3,), its observation_space)",
    "NoneObs-v0": "step returned an observation that is None, expected 3 real numbers (an array of shape (3,), its "
                  "observation_space)",
    "NaNObs-v0": "step returned a non-finite observation at step 6 (after a finite action), expected finite numbers",
    "NoneReward-v0": "step returned a reward that is None, expected a real number",
    "NaNReward-v0": "step returned a non-finite reward at step 6 (after a finite action), expected finite numbers",
    "OldApi-v0": "step returned a tuple of length 4, expected a tuple (observation, reward, terminated, truncated, "
                 "info)",
    "ArrayFlag-v0": "step returned terminated that is an array of shape (2,) and dtype bool, expected a bool",
    "ResetRaises-v0": "reset raised RuntimeError: no reset today",
    "ResetObsOnly-v0": "reset returned an array of shape (3,) and dtype float64, expected a tuple (observation, info)",
}
PLUGIN_FAULTS = {
    "bad_short_targets": "critic ShortTargets.targets returned advantages that are an array of shape (127,) and dtype "
                         "float64, expected an array of shape (128,) of real numbers: one per step of the rollout",
    "bad_no_targets": "critic NoTargets.targets returned None, expected a tuple (advantages, returns, predictions) "
                      "of arrays of shape (128,)",
    "bad_nan_targets": "critic NaNTargets.targets returned non-finite advantages for a rollout of finite rewards "
                       "and critic outputs, expected finite numbers",
    "bad_raising_targets": "RaisingTargets.targets raised ValueError: no targets today",
    "bad_nan_loss": "critic NaNLoss.value_loss_and_grad returned nan for a finite minibatch and parameters, "
                    "expected a finite number",
    "bad_none_loss": "critic NoneLoss.value_loss_and_grad returned None, expected a real number (the minibatch's "
                     "value loss)",
    "bad_list_stats": "critic ListStats.iteration_stats returned a list of length 1, expected a dict of the curve "
                      "row's extra columns",
    "bad_dict_update": "DictUpdate.update returned dict {'loss': 1.0}, expected a real number (the update's loss)",
    "bad_short_rewards": "training failed in ",
}


@pytest.fixture(scope="module")
def env_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("envs") / "my_tasks.py"
    path.write_text(ENV_FILE)
    return str(path)


@pytest.fixture(scope="module")
def plugin_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("plugins") / "bad_plugins.py"
    path.write_text(PLUGIN_FILE)
    return str(path)


def run_cli(module, *args, cwd):
    """``python -m module args`` in ``cwd`` with this checkout first on the path."""
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": ROOT})


def one_line(proc, status):
    """The one stderr line of a command that exited with ``status`` (no traceback)."""
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == status and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


# ------------------------------------------------------------------ an env that breaks, in training
@pytest.mark.parametrize("env", sorted(ENV_FAULTS))
def test_an_env_that_breaks_is_an_env_fault_naming_it_the_method_and_what_was_expected(env, env_file):
    with pytest.raises(EnvFault) as e:
        algos.train("ppo", f"{env_file}:{env}", PPOConfig(**TINY), 0, log=None)
    assert str(e.value) == f"env '{env_file}:{env}': {ENV_FAULTS[env]}"


def test_an_env_that_breaks_in_evaluation_is_an_env_fault_too(env_file):
    agent = make_agent(3, 1, PPOConfig(**TINY), np.random.default_rng(0))
    norm = ObservationNormalizer((3,))
    for env, needle in (("NaNObs-v0", "step returned a non-finite observation, expected finite numbers"),
                        ("WrongSize-v0", ENV_FAULTS["WrongSize-v0"]), ("Raises-v0", ENV_FAULTS["Raises-v0"])):
        with pytest.raises(EnvFault, match=r": " + needle.replace("(", r"\(").replace(")", r"\)")):
            evaluate_policy(make_env(f"{env_file}:{env}"), agent, norm, 1, 0)


@pytest.mark.parametrize("env", ["Raises-v0", "WrongSize-v0", "NoneObs-v0", "NaNObs-v0"])
def test_the_cli_stops_on_an_env_that_breaks_with_one_line_and_exit_1_and_debug_shows_the_traceback(env, env_file,
                                                                                                   tmp_path):
    args = ["--env", f"{env_file}:{env}", "--steps", "2048", "--eval-episodes", "0"]
    line = one_line(run_cli("experiments.mujoco", *args, "--out", "a", cwd=tmp_path), 1)
    assert line == f"error: env '{env_file}:{env}': {ENV_FAULTS[env]}"
    if env == "Raises-v0":
        debug = run_cli("experiments.mujoco", *args, "--out", "b", "--debug", cwd=tmp_path)
        assert debug.returncode == 1 and "Traceback" in debug.stderr and "RuntimeError: the simulator blew up" in debug.stderr
        assert debug.stderr.strip().splitlines()[-1] == line


# ------------------------------------------------------------ a plugin that breaks, in training
@pytest.mark.parametrize("algo", sorted(PLUGIN_FAULTS))
def test_a_plugin_that_breaks_is_a_protocol_error_naming_the_plugin_the_method_and_what_was_expected(algo,
                                                                                                    plugin_file):
    algos.load_plugin(plugin_file)
    with pytest.raises(ProtocolError) as e:
        algos.train(algo, "Pendulum-v1", PPOConfig(**TINY), 0, log=None)
    assert str(e.value).startswith(f"algo '{algo}' of plugin '{plugin_file}': {PLUGIN_FAULTS[algo]}"), str(e.value)
    if algo == "bad_short_rewards":           # failed in the library on the plugin's data: it says where
        assert "(the algorithm or its critic gave it what it cannot use" in str(e.value)


def test_a_registered_algorithm_is_named_without_a_plugin_and_built_in_ones_raise_as_they_are():
    class NoLoss(PPO):
        def update(self, batch):
            super().update(batch)
            return None

    name = "ppo_no_loss_test"
    if name not in algos.names():
        build = lambda e, env, cfg, seed, kw: NoLoss(env, cfg, seed, name=e.name, critic_cls=MLPCritic)  # noqa: E731
        algos.register_algorithm(algos.Entry(name, "update returns None", PPOConfig, build))
    with pytest.raises(ProtocolError, match=r"^algo 'ppo_no_loss_test': NoLoss.update returned None, expected a real"):
        algos.train(name, "Pendulum-v1", PPOConfig(**TINY), 0, log=None)


@pytest.mark.parametrize("algo", ["bad_short_targets", "bad_raising_targets", "bad_nan_loss"])
def test_the_cli_stops_on_a_plugin_that_breaks_with_one_line_and_exit_1(algo, plugin_file, tmp_path):
    args = ["--plugin", plugin_file, "--algo", algo, "--env", "Pendulum-v1", "--steps", "2048", "--eval-episodes", "0"]
    line = one_line(run_cli("experiments.mujoco", *args, "--out", "a", cwd=tmp_path), 1)
    want = PLUGIN_FAULTS[algo].replace("(127,)", "(2047,)").replace("(128,)", "(2048,)")
    assert line == f"error: algo '{algo}' of plugin '{plugin_file}': {want}"
    if algo == "bad_short_targets":           # the IndexError it was, with --debug
        debug = run_cli("experiments.mujoco", *args, "--out", "b", "--debug", cwd=tmp_path)
        assert debug.returncode == 1 and "Traceback" in debug.stderr and "ProtocolError" in debug.stderr
        assert debug.stderr.strip().splitlines()[-1] == line


def test_the_sweep_records_a_run_that_breaks_in_one_line_exits_1_and_debug_logs_its_traceback(plugin_file,
                                                                                             env_file, tmp_path):
    args = ["--plugin", plugin_file, "--algos", "bad_raising_targets", "--envs", f"{env_file}:FileTask-v0",
            "--noises", "0", "--seeds", "1", "--steps", "2048", "--eval-episodes", "0", "--workers", "1"]
    proc = run_cli("experiments.mujoco_sweep", *args, "--out", "s", cwd=tmp_path)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    failed = [line for line in proc.stderr.splitlines() if ": failed (" in line]
    assert len(failed) == 1 and failed[0].endswith(f"algo 'bad_raising_targets' of plugin '{plugin_file}': "
                                                   f"{PLUGIN_FAULTS['bad_raising_targets']}; " + failed[0].split("; ")[-1])
    rec = json.loads((tmp_path / "s" / "results.json").read_text())["runs"][0]
    assert rec["status"] == "failed" and "RaisingTargets.targets raised ValueError" in rec["message"]
    debug = run_cli("experiments.mujoco_sweep", *args, "--out", "s2", "--debug", cwd=tmp_path)
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "no targets today" in debug.stderr


def test_the_sweep_reports_an_env_that_breaks_by_its_one_line(env_file, tmp_path):
    from experiments import mujoco_sweep as sweep

    spec = sweep.build_specs([f"{env_file}:Raises-v0"], ["ppo"], [0.0], [0], 2048, 5, 0)[0]
    rec = sweep.run_sweep([spec], tmp_path / "s", workers=1, log=lambda m: None)[0]
    assert rec["status"] == "failed" and rec["message"] == f"env '{env_file}:Raises-v0': {ENV_FAULTS['Raises-v0']}"


# ------------------------------------------------------------------- --env FILE.py:ID, MODULE:ID
def test_an_env_from_a_file_or_a_module_goes_through_the_plugin_importer(env_file, tmp_path):
    env_id = f"{env_file}:FileTask-v0"
    check_env_id(env_id)
    assert make_env(env_id).observation_space.shape == (3,)
    res = algos.train("ppo", env_id, PPOConfig(**TINY), 0, log=None)
    assert res["finished"] and res["signature"]["env_id"] == env_id
    assert runs.run_name(env_id, "ppo", 0.1, 2) == "my_tasks_FileTask-v0_ppo_noise0.1_seed2"
    assert runs.run_name("tests.point_mass:PointMass-v0", "ppo", 0.0, 0) == "tests.point_mass_PointMass-v0_ppo_noise0_seed0"
    for bad, needle in ((f"{tmp_path}/missing.py:X-v0", "no such file"), (f"{env_file}:Nope-v0", "registers no Nope-v0"),
                        ("no_such_module_here:X-v0", "cannot be imported")):
        with pytest.raises(EnvError, match=needle):
            check_env_id(bad)


def test_the_cli_trains_on_an_env_file_and_refuses_a_missing_one_in_one_line(env_file, tmp_path):
    proc = run_cli("experiments.mujoco", "--env", f"{env_file}:FileTask-v0", "--steps", "2048", "--eval-episodes", "1",
                   "--out", "run", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((tmp_path / "run" / "results.json").read_text())
    assert res["finished"] and res["env_id"] == f"{env_file}:FileTask-v0" and res["eval"]["episodes"] == 1
    line = one_line(run_cli("experiments.mujoco", "--env", "missing.py:X-v0", cwd=tmp_path), 2)
    assert "--env 'missing.py:X-v0': module 'missing.py' cannot be imported (no such file)" in line
    assert not (tmp_path / "runs").exists()


# --------------------------------------------------------------------------- the runner's episodes
def test_the_runner_records_and_resets_an_episode_that_ends_by_truncation(env_file):
    """20-step episodes that only ever truncate: every 20th step of ``step`` and of ``collect`` ends
    one, records it with its length and return, and starts the next from a fresh reset."""
    env_id = f"{env_file}:FileTask-v0"
    cfg = PPOConfig(**TINY)
    runner = EnvRunner.from_config(env_id, cfg, np.random.default_rng(0), np.random.default_rng(1))
    ended = []
    for t in range(45):
        res = runner.step(np.full((1, 1), 0.5, np.float32), t)
        ended += res.episodes
        end = (t + 1) % 20 == 0
        assert bool(res.truncated[0]) == end and not res.terminated.any()
        assert bool(runner.episode_start[0]) == end and runner.ep_length == [(t + 1) % 20]   # reset at once
        assert np.array_equal(res.obs[0], res.final_obs[0]) != end      # then: the next episode's first obs
    assert [(e[0], e[2]) for e in ended] == [(20, 20), (40, 20)] and ended[0][1] == pytest.approx(20 * -0.25)
    agent = make_agent(3, 1, cfg, np.random.default_rng(0))
    ro = runner.collect(agent, 60, np.random.default_rng(2), step0=45).env(0)
    assert np.flatnonzero(ro.truncated).tolist() == [14, 34, 54] and not ro.terminated.any()
    assert [(e[0], e[2]) for e in ro.episodes] == [(60, 20), (80, 20), (100, 20)]
    assert np.flatnonzero(ro.episode_start).tolist() == [15, 35, 55]


# ------------------------------------------------------------------------------- config and stop
def test_a_callers_config_fields_win_over_an_entrys_defaults():
    assert algos.make_config("gru_ppo_window", variant="episode").variant == "episode"
    name = "ppo_gamma_default_test"
    if name not in algos.names():
        algos.register_algorithm(algos.Entry(name, "PPO with gamma 0.9 by default", PPOConfig, algos.build_ppo,
                                             defaults={"gamma": 0.9, "lr": 1e-3}, critic=algos.critic_class("ppo")))
    assert (algos.make_config(name).gamma, algos.make_config(name).lr) == (0.9, 1e-3)
    cfg = algos.make_config(name, gamma=0.5, total_steps=4096)
    assert (cfg.gamma, cfg.lr, cfg.total_steps) == (0.5, 1e-3, 4096)


@pytest.mark.parametrize("algo", ["ppo", "a2c"])
def test_a_run_stopped_early_is_not_evaluated_and_a_finished_one_is(algo):
    small = dict(TINY) if algo == "ppo" else dict(total_steps=4 * 80, log_every=2, hidden=(8, 8))
    cfg = algos.make_config(algo, **small)
    n = algos.build(algo, "Pendulum-v1", cfg, 0).num_updates
    stopped = algos.train(algo, "Pendulum-v1", cfg, 0, log=None, eval_episodes=2, stop_after=n - 1)
    assert not stopped["finished"] and stopped["eval_returns"] == [] and stopped["eval_lengths"] == []
    done = algos.train(algo, "Pendulum-v1", cfg, 0, log=None, eval_episodes=2, stop_after=n)
    assert done["finished"] and len(done["eval_returns"]) == 2


# ------------------------------------------------------------------------------ stale temporaries
KILLED_WRITER = '''
import os, sys
from rvf_tabular.toolkit import output
os.replace = lambda *a, **k: os._exit(9)         # killed between writing the temporary and renaming it
{call}
'''


def test_a_rerun_removes_the_temporaries_a_killed_writer_left_and_nothing_else(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    for call in ("output.write_json_atomic(sys.argv[1] + '/results.json', {'half': 'written'})",
                 "output.write_bytes_atomic(sys.argv[1] + '/checkpoint.npz', b'half')"):
        proc = subprocess.run([sys.executable, "-c", KILLED_WRITER.format(call=call), str(out)], cwd=tmp_path,
                              env={**os.environ, "PYTHONPATH": ROOT}, capture_output=True, timeout=120)
        assert proc.returncode == 9, proc.stderr
    stale = sorted(p.name for p in out.iterdir())
    assert len(stale) == 2 and all(p.startswith((".results.json.", ".checkpoint.npz.")) and p.endswith(".tmp")
                                   for p in stale), stale
    keep = [out / ".results.json.tmp", out / "notes.results.json.x.tmp", out / ".other.json.x.tmp"]
    for f in keep:
        f.write_text("not a writer's")
    runs.run_experiment("Pendulum-v1", "ppo", PPOConfig(**TINY), 0, str(out), eval_episodes=0, log=None)
    assert not [p for p in stale if (out / p).exists()] and all(f.exists() for f in keep)
    assert json.loads((out / "results.json").read_text())["finished"]


# --------------------------------------------------------------------------- reproduce's refusals
def _summary():
    """A results.json of a short run (two iterations on Pendulum), as experiments.mujoco writes it."""
    return {"experiment": "mujoco", "env_id": "Pendulum-v1", "algo": "ppo", "seed": 0, "noise": 0.1,
            "steps": 4096, "steps_trained": 4096, "finished": True,
            "signature": {"env_id": "Pendulum-v1", "algo": "ppo", "seed": 0, "critic": {},
                          "config": {"total_steps": 4096, "noise": 0.1}},
            "summary": {"return_last10": -1.0}, "curve": {"iteration": [1, 2]},
            "episodes": {"global_step": [200], "return": [-1.0], "length": [200]}}


def _rppo(d):
    d["algo"] = d["signature"]["algo"] = "rppo"
    d["signature"]["critic"] = {"backprop_steps": 0, "beta_lr": 3e-4, "clip": "joint", "beta_max_grad_norm": 0.5,
                                "beta_lr_schedule": "main"}


@pytest.mark.parametrize("change, needle", [
    (lambda d: d.update(observe="elbows"), "has an unknown observation setting 'elbows'"),
    (lambda d: d.update(noise=-1), "records an invalid setting: noise must be a finite sigma in [0, 10], got -1"),
    (lambda d: d.pop("summary"), "has no usable 'summary'"),
    (lambda d: d.update(noise=0.2), "records noise 0.2 but its signature 0.1"),
    (lambda d: d.update(seed=3), "records seed 3 but its signature 0"),
    (lambda d: d["signature"]["config"].update(observe="elbows"), "does not make a config of this version"),
    (lambda d: d["signature"]["config"].update(noise=11.0), "invalid setting (noise must be a finite sigma in [0, 10]"),
    (lambda d: d["signature"]["config"].update(observe="positions"), "invalid setting (observe 'positions' is defined"),
    (lambda d: d["signature"].update(seed=-1), "invalid setting (seed must be an integer >= 0, got -1)"),
    (lambda d: d["signature"].update(critic={"clip": "joint"}), "invalid setting (clip does not apply to algo ppo"),
    (_rppo, "invalid setting (backprop_steps must be an integer in [1, 1000], got 0)"),
])
def test_reproduce_refuses_invalid_recorded_settings_in_one_line_before_training(change, needle, tmp_path):
    d = _summary()
    change(d)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "results.json").write_text(json.dumps(d))
    line = one_line(run_cli("experiments.mujoco_reproduce", "run", cwd=tmp_path), 2)
    assert needle in line and line.startswith("python -m experiments.mujoco_reproduce: error: RUN_DIR run:"), line
    assert "retrained" in line or "does not make a config" in line


def test_reproduce_reads_a_curve_recorded_as_rows(tmp_path):
    from experiments import mujoco_reproduce as R

    d = _summary()
    d["curve"] = [{"iteration": 1, "loss": 0.5}, {"iteration": 2, "loss": 0.25}]
    (tmp_path / "results.json").write_text(json.dumps(d))
    assert R.load_run(str(tmp_path))["curve"] == {"iteration": [1, 2], "loss": [0.5, 0.25]}


def test_a_difference_equal_to_the_tolerance_is_within_it_and_a_larger_one_differs():
    from experiments import mujoco_reproduce as R

    recorded = {"iteration": [1, 2], "loss": [2.0, 3.0], "kl": [0.1, 0.1]}
    curve = [{"iteration": 1, "loss": 1.0, "kl": 0.1}, {"iteration": 2, "loss": 3.0, "kl": 0.1}]
    assert R.relative_difference(2.0, 1.0) == 0.5                   # |1 - 2| / max(1, 2), exactly
    assert R.verdict(recorded, curve, 2, tolerance=0.5)[0] == "within tolerance"
    assert R.verdict(recorded, curve, 2, tolerance=np.nextafter(0.5, 1.0))[0] == "within tolerance"
    assert R.verdict(recorded, curve, 2, tolerance=np.nextafter(0.5, 0.0))[0] == "differs"   # 0.5 is above it
    assert R.verdict(recorded, curve, 2)[0] == "differs"                    # the default 0: only identical
    assert R.verdict(recorded, [dict(curve[0], loss=2.0), curve[1]], 2)[0] == "identical"
    assert R.exit_status(["identical", "within tolerance"]) == R.EXIT_WITHIN_TOLERANCE == 3
    assert R.exit_status(["within tolerance", "differs"]) == R.EXIT_DIFFERS == 1


# --------------------------------------------------------------------------- the report's left-outs
def _edit(folder, change):
    d = json.loads((folder / "results.json").read_text())
    change(d)
    (folder / "results.json").write_text(json.dumps(d))


def test_the_report_lists_every_run_folder_it_does_not_use_and_why(tmp_path):
    from test_mujoco_report import fake_run

    top = tmp_path / "runs"
    good = [fake_run(top, "Hopper-v4", "ppo", 0.0, s, 100.0 + s) for s in (0, 1)]
    unfinished = fake_run(top, "Hopper-v4", "ppo", 0.0, 3, 130.0)
    _edit(unfinished, lambda d: d.update(finished=False))
    diverged = fake_run(top, "Hopper-v4", "ppo", 0.0, 5, 130.0)
    _edit(diverged, lambda d: d["summary"].update(return_last10=None))
    killed = top / "Hopper-v4_ppo_noise0_seed4"
    killed.mkdir()
    (killed / "checkpoint.npz").write_bytes(b"PK")
    partial = top / "Hopper-v4_ppo_noise0_seed6"
    partial.mkdir()
    (partial / "curve.csv").write_text("iteration\n1\n")
    reasons = {unfinished / "results.json": "unfinished (its results.json says finished: false)",
               killed: "unfinished: a checkpoint but no results.json (killed, or still training)",
               partial: "unfinished: no results.json, only curve.csv", diverged / "results.json": "no finite score"}
    scan = runs.scan_runs([top])
    assert [p.parent for p, _ in scan["runs"]] == [*good, diverged] and scan["unreadable"] == []
    assert dict(scan["unfinished"]) == {k: reasons[k] for k in (unfinished / "results.json", killed, partial)}

    def listed(proc, out):
        prefix = "WARNING: left out "
        warned = dict(line.removeprefix(prefix).split(": ", 1) for line in proc.stderr.splitlines()
                      if line.startswith(prefix))
        left = json.loads((tmp_path / out / "results.json").read_text())["left_out"]
        assert {x["run"]: x["reason"] for x in left} == warned
        table = (tmp_path / out / "table.md").read_text()
        assert all(f"- {run}: {why}" in table for run, why in warned.items())
        return {tmp_path / run: why for run, why in warned.items()}

    for flag in ([], ["--skip-unreadable"]):                # every folder left out is listed, flag or not
        proc = run_cli("experiments.mujoco_report", "runs", "--out", "rep", *flag, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        got = listed(proc, "rep")
        assert set(got) == set(reasons) and all(reasons[k] in got[k] for k in reasons), got
    no_field = fake_run(top, "Hopper-v4", "ppo", 0.0, 2, 120.0)
    _edit(no_field, lambda d: d.pop("experiment"))
    line = one_line(run_cli("experiments.mujoco_report", "runs", "--out", "rep2", cwd=tmp_path), 2)
    assert f"{os.path.join('runs', no_field.name, 'results.json')} has no 'experiment' field" in line
    assert "--skip-unreadable" in line and not (tmp_path / "rep2" / "table.md").exists()
    proc = run_cli("experiments.mujoco_report", "runs", "--out", "rep2", "--skip-unreadable", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    got = listed(proc, "rep2")
    assert set(got) == {*reasons, no_field / "results.json"}
    assert got[no_field / "results.json"] == "has no 'experiment' field (every results.json starts with one)"


def test_the_reports_measure_random_takes_a_comma_list(tmp_path):
    line = one_line(run_cli("experiments.mujoco_report", "--measure-random", "Hopper-v4", "Walker2d-v4",
                            cwd=tmp_path), 2)
    assert "(use commas, not spaces): --measure-random Hopper-v4,Walker2d-v4" in line
    line = one_line(run_cli("experiments.mujoco_report", "--measure-random", "Hopper-v4,Nope-v0", cwd=tmp_path), 2)
    assert "--measure-random: unknown gymnasium id 'Nope-v0'" in line
