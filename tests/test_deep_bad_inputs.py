"""Bad inputs on the deep side: a plugin returning the wrong shapes, an env that raises or returns the
wrong observation size, a run summary with invalid settings, run folders the report cannot use, stale
temporaries, list flags; and behaviours a slip would break silently (an episode ending by truncation
in the runner, a caller's config fields against an entry's defaults, no evaluation of a stopped run).
"""
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("mujoco")

from rvf_tabular.deep import algos, runs
from rvf_tabular.deep.common import ProtocolError
from rvf_tabular.deep.envs import EnvError, EnvFault, check_env_id, make_env
from rvf_tabular.deep.critics import MLPCritic
from rvf_tabular.deep.ppo import PPO, PPOConfig, make_agent
from rvf_tabular.deep.rollout import EnvRunner

pytestmark = pytest.mark.usefixtures("single_threaded_blas")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = dict(total_steps=256, num_steps=128, num_minibatches=4, update_epochs=1, hidden=(8, 8))

ENV_FILE = '''
import gymnasium as gym
import numpy as np


class Task(gym.Env):
    """A 3-d observation, a 1-d action; ``fail`` after 5 steps: "raise" in step, or "size" (4 values)."""

    def __init__(self, fail=None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.fail, self.t = fail, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.normal(size=3), {}

    def step(self, action):
        self.t += 1
        if self.fail == "raise" and self.t > 5:
            raise RuntimeError("the simulator blew up")
        obs = np.full(4 if self.fail == "size" and self.t > 5 else 3, float(action[0]))
        return obs, -float(action[0]) ** 2, False, False, {}


for name, fail in (("FileTask-v0", None), ("Raises-v0", "raise"), ("WrongSize-v0", "size")):
    if name not in gym.registry:
        gym.register(id=name, entry_point=Task, kwargs={"fail": fail}, max_episode_steps=20)
'''

SHORT_CRITIC = '''
from rvf_tabular.deep.algos import register_critic
from rvf_tabular.deep.critics import MLPCritic


class ShortCritic(MLPCritic):
    """Targets one step short of the rollout."""

    def targets(self, ro, cfg):
        adv, ret, pred = super().targets(ro, cfg)
        return adv[1:], ret[1:], pred[1:]


register_critic("ppo_short_targets_test", ShortCritic)
'''


@pytest.fixture
def env_file(tmp_path):
    path = tmp_path / "my_tasks.py"
    path.write_text(ENV_FILE)
    return str(path)


def run_cli(module, *args, cwd):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": ROOT})


# ------------------------------------------------------------------- one line, exit 1, or --debug
@pytest.mark.parametrize("env, needle", [
    ("Raises-v0", "step raised RuntimeError: the simulator blew up"),
    ("WrongSize-v0", "step returned an observation of shape (4,) and dtype float64, expected real numbers "
                     "of shape (3,) (its observation_space)"),
])
def test_an_env_that_breaks_is_one_line_naming_it_and_exit_1_and_debug_shows_the_traceback(env, needle, env_file,
                                                                                          tmp_path):
    args = ["--env", f"{env_file}:{env}", "--steps", "2048", "--eval-episodes", "0"]
    proc = run_cli("experiments.mujoco", *args, "--out", str(tmp_path / "a"), cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0] == f"error: env '{env_file}:{env}': {needle}"
    debug = run_cli("experiments.mujoco", *args, "--out", str(tmp_path / "b"), "--debug", cwd=tmp_path)
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "EnvFault" in debug.stderr


def test_a_plugin_critic_with_the_wrong_shapes_is_one_line_naming_the_plugin_and_exit_1(tmp_path):
    plugin = tmp_path / "short_critic.py"
    plugin.write_text(SHORT_CRITIC)
    args = ["--plugin", str(plugin), "--algo", "ppo_short_targets_test", "--env", "Pendulum-v1", "--steps", "2048",
            "--eval-episodes", "0"]
    proc = run_cli("experiments.mujoco", *args, "--out", str(tmp_path / "a"), cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[-1] == (f"error: algo 'ppo_short_targets_test' of plugin '{plugin}': critic ShortCritic.targets "
                         f"returned advantages of shape (2047,), expected (2048,): one per step of the rollout")
    debug = run_cli("experiments.mujoco", *args, "--out", str(tmp_path / "b"), "--debug", cwd=tmp_path)
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "ProtocolError" in debug.stderr


class NoLoss(PPO):
    """PPO whose update returns its statistics instead of the loss."""

    def update(self, batch):
        super().update(batch)
        return {"loss": 1.0}


def test_a_registered_algorithm_whose_update_returns_no_number_is_a_protocol_error():
    name = "ppo_no_loss_test"
    if name not in algos.names():
        build = lambda e, env, cfg, seed, kw: NoLoss(env, cfg, seed, name=e.name, critic_cls=MLPCritic)  # noqa: E731
        algos.register_algorithm(algos.Entry(name, "update returns a dict", PPOConfig, build))
    with pytest.raises(ProtocolError, match=r"algo 'ppo_no_loss_test': NoLoss.update returned dict, expected a number"):
        algos.train(name, "Pendulum-v1", PPOConfig(**TINY), 0, log=None)


def test_a_failing_sweep_run_is_recorded_in_one_line_and_debug_logs_its_traceback(env_file, tmp_path, capfd):
    from experiments import mujoco_sweep as sweep

    spec = sweep.build_specs([f"{env_file}:Raises-v0"], ["ppo"], [0.0], [0], 2048, 5, 0)[0]
    rec = sweep.run_sweep([spec], tmp_path / "s", workers=1, log=lambda m: None, debug=True)[0]
    assert rec["status"] == "failed" and rec["message"] == (f"EnvFault: env '{env_file}:Raises-v0': step raised "
                                                            f"RuntimeError: the simulator blew up")
    assert "Traceback" in capfd.readouterr().err


# ------------------------------------------------------------------------------- --env FILE.py:ID
def test_an_env_from_a_file_trains_through_the_plugin_importer_and_names_its_folder_by_the_file(env_file, tmp_path):
    env_id = f"{env_file}:FileTask-v0"
    check_env_id(env_id)
    assert make_env(env_id).observation_space.shape == (3,)
    res = algos.train("ppo", env_id, PPOConfig(**TINY), 0, log=None)
    assert res["finished"] and res["signature"]["env_id"] == env_id
    assert runs.run_name(env_id, "ppo", 0.1, 2) == "my_tasks_FileTask-v0_ppo_noise0.1_seed2"
    assert runs.run_name("tests.point_mass:PointMass-v0", "ppo", 0.0, 0) == "tests.point_mass_PointMass-v0_ppo_noise0_seed0"
    for bad, needle in ((f"{tmp_path}/missing.py:X-v0", "no such file"), (f"{env_file}:Nope-v0", "registers no Nope-v0")):
        with pytest.raises(EnvError, match=needle):
            check_env_id(bad)
    proc = run_cli("experiments.mujoco", "--env", f"{tmp_path}/missing.py:X-v0", cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "no such file" in proc.stderr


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
def test_a_rerun_removes_the_temporaries_a_killed_writer_left(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    stale = [out / f".{name}.abc123.tmp" for name in ("results.json", "learning_curve.png", "curve.csv",
                                                     "episodes.csv", "checkpoint.npz")]
    for f in stale:
        f.write_bytes(b"half written")
    runs.run_experiment("Pendulum-v1", "ppo", PPOConfig(**TINY), 0, str(out), eval_episodes=0, log=None)
    assert not [f for f in stale if f.exists()] and not list(out.glob(".*.tmp"))
    assert json.loads((out / "results.json").read_text())["finished"]


# --------------------------------------------------------------------------- reproduce's refusals
def _ref_summary():
    """The summary of a short real run (two iterations on Pendulum), as experiments.mujoco writes it."""
    return {"experiment": "mujoco", "env_id": "Pendulum-v1", "algo": "ppo", "seed": 0, "noise": 0.1,
            "steps": 4096, "steps_trained": 4096, "finished": True,
            "signature": {"env_id": "Pendulum-v1", "algo": "ppo", "seed": 0, "critic": {},
                          "config": {"total_steps": 4096, "noise": 0.1}},
            "summary": {"return_last10": -1.0}, "curve": {"iteration": [1, 2]},
            "episodes": {"global_step": [200], "return": [-1.0], "length": [200]}}


@pytest.mark.parametrize("change, needle", [
    (lambda d: d.update(observe="elbows"), "unknown observation setting 'elbows'"),
    (lambda d: d.update(noise=-1), "noise that is not a finite sigma >= 0 (got -1)"),
    (lambda d: d.pop("summary"), "no usable 'summary'"),
    (lambda d: d.update(noise=0.2), "records noise 0.2 but its signature 0.1"),
    (lambda d: d.update(seed=3), "records seed 3 but its signature 0"),
])
def test_reproduce_refuses_a_summary_with_invalid_settings_before_training(change, needle, tmp_path):
    d = _ref_summary()
    change(d)
    (tmp_path / "results.json").write_text(json.dumps(d))
    proc = run_cli("experiments.mujoco_reproduce", str(tmp_path), cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and needle in lines[0] and "not retrained" in lines[0], proc.stderr


def test_reproduce_reads_a_curve_recorded_as_rows(tmp_path):
    from experiments import mujoco_reproduce as R

    d = _ref_summary()
    d["curve"] = [{"iteration": 1, "loss": 0.5}, {"iteration": 2, "loss": 0.25}]
    (tmp_path / "results.json").write_text(json.dumps(d))
    assert R.load_run(str(tmp_path))["curve"] == {"iteration": [1, 2], "loss": [0.5, 0.25]}


def test_a_difference_equal_to_the_tolerance_is_within_it_and_a_larger_one_differs():
    from experiments import mujoco_reproduce as R

    recorded = {"iteration": [1], "loss": [2.0]}
    curve = [{"iteration": 1, "loss": 1.0}]                     # |1 - 2| / max(1, 2) = 0.5 exactly
    assert R.relative_difference(2.0, 1.0) == 0.5
    assert R.verdict(recorded, curve, 1, tolerance=0.5)[0] == "within tolerance"
    assert R.verdict(recorded, curve, 1, tolerance=np.nextafter(0.5, 0.0))[0] == "differs"
    assert R.verdict(recorded, curve, 1)[0] == "differs"                    # the default 0: only identical
    assert R.exit_status(["within tolerance"]) == R.EXIT_WITHIN_TOLERANCE == 3


# --------------------------------------------------------------------------- the report's left-outs
def test_the_report_lists_every_run_folder_it_does_not_use_and_why(tmp_path):
    from test_mujoco_report import fake_run

    good = [fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, s, 100.0 + s) for s in (0, 1)]
    no_field = fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, 2, 120.0)
    d = json.loads((no_field / "results.json").read_text())
    d.pop("experiment")
    (no_field / "results.json").write_text(json.dumps(d))
    unfinished = fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, 3, 130.0)
    d = json.loads((unfinished / "results.json").read_text())
    d["finished"] = False
    (unfinished / "results.json").write_text(json.dumps(d))
    killed = tmp_path / "runs" / "Hopper-v4_ppo_noise0_seed4"
    killed.mkdir()
    (killed / "checkpoint.npz").write_bytes(b"PK")
    scan = runs.scan_runs([tmp_path / "runs"])
    assert [p.parent for p, _ in scan["runs"]] == good
    assert [(p.parent, why) for p, why in scan["unreadable"]] == [(no_field, "has no 'experiment' field (every "
                                                                              "results.json starts with one)")]
    assert {p.parent: why for p, why in scan["unfinished"]} == {
        unfinished: "unfinished (its results.json says finished: false)",
        killed: "unfinished: a checkpoint but no results.json"}
    refused = run_cli("experiments.mujoco_report", "runs", "--out", "rep", cwd=tmp_path)
    assert refused.returncode == 2 and "no 'experiment' field" in refused.stderr
    proc = run_cli("experiments.mujoco_report", "runs", "--out", "rep", "--skip-unreadable", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    warned = [line for line in proc.stderr.splitlines() if line.startswith("WARNING: left out")]
    assert len(warned) == 3 and all(any(f.name in w for w in warned) for f in (no_field, unfinished, killed))
    table = (tmp_path / "rep" / "table.md").read_text()
    assert "a checkpoint but no results.json" in table and "finished: false" in table


def test_the_reports_measure_random_takes_a_comma_list(tmp_path):
    proc = run_cli("experiments.mujoco_report", "--measure-random", "Hopper-v4", "Walker2d-v4", cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "--measure-random Hopper-v4,Walker2d-v4" in lines[0]
    assert "use commas" in lines[0]
