"""experiments.mujoco_beta: gait events from contacts, event-aligned means, and the CLI on a tiny trained run."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from experiments.mujoco_beta import analyse, event_aligned_mean, gait_events, main, near_events

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def tiny_run(folder, algo):
    """A one-iteration training run (256 steps, 1 epoch) that leaves folder/checkpoint.npz."""
    from rvf_tabular.deep import algos, ppo as P
    os.makedirs(folder)
    critic = {"critic_kwargs": {"backprop_steps": 3}} if algo == "rppo" else {}
    cfg = P.PPOConfig(total_steps=256, num_steps=256, num_minibatches=4, update_epochs=1)
    algos.train(algo, "Hopper-v4", cfg, 0, run_dir=folder, log=None, **critic)
    return folder


def test_gait_events_are_the_switches_of_the_contact_sequence():
    c = np.array([1, 1, 0, 0, 0, 1, 1, 0, 1], dtype=bool)
    take_off, landing = gait_events(c)
    assert take_off.tolist() == [2, 7] and landing.tolist() == [5, 8]


def test_event_aligned_mean_and_near_mask_match_hand_computed_values():
    x = np.arange(10, dtype=float)
    ks, m, n = event_aligned_mean(x, np.array([1, 8]), 2)
    assert ks.tolist() == [-2, -1, 0, 1, 2]
    # offset -2: only event 8 (x[6]); -1: (0 + 7)/2; 0: (1 + 8)/2; +1: (2 + 9)/2; +2: only x[3]
    np.testing.assert_allclose(m, [6.0, 3.5, 4.5, 5.5, 3.0])
    assert n.tolist() == [1, 2, 2, 2, 1]
    assert near_events(10, np.array([1, 8]), 1).tolist() == [1, 1, 1, 0, 0, 0, 0, 1, 1, 1]


def test_analyse_splits_beta_by_stance_and_flight():
    rec = {"beta": [0.9, 0.8, 0.1, 0.2, 0.9], "contact": [True, True, False, False, True]}
    s = analyse(rec, radius=0)
    assert s["stance"] == {"mean": pytest.approx((0.9 + 0.8 + 0.9) / 3), "n": 3}
    assert s["flight"] == {"mean": pytest.approx(0.15), "n": 2}
    assert s["take_off_steps"] == [2] and s["landing_steps"] == [4]
    assert s["near_events"]["mean"] == pytest.approx((0.1 + 0.9) / 2)


def test_cli_on_a_tiny_rppo_run_writes_json_and_png_with_contacts_from_mujoco(tmp_path):
    pytest.importorskip("mujoco")
    run = tiny_run(str(tmp_path / "run"), "rppo")
    out = str(tmp_path / "beta")
    assert main(["--run", run, "--out", out]) == 0
    d = json.load(open(os.path.join(out, "beta_trajectory.json")))
    assert os.path.getsize(os.path.join(out, "beta_trajectory.png")) > 0
    tr, s = d["trajectory"], d["summary"]
    T = tr["length"]
    assert len(tr["beta"]) == T and all(0 < b < 1 for b in tr["beta"])
    assert tr["vbeta"][0] == tr["v"][0]                   # V^beta resets at the start
    # contact flags come from MjData.contact: a contact step lists the foot among the floor contacts
    assert all(("foot_geom" in g) == c for g, c in zip(tr["contact_geoms"], tr["contact"]))
    assert s["stance"]["n"] + s["flight"]["n"] == T
    assert s["stance"]["n"] > 0                          # Hopper starts standing on its foot


def test_cli_rejects_a_ppo_run_and_a_missing_folder_with_one_line(tmp_path, capsys):
    pytest.importorskip("mujoco")
    ppo_run = tiny_run(str(tmp_path / "ppo"), "ppo")
    for run, needle in ((str(tmp_path / "nothing"), "checkpoint.npz"), (ppo_run, "rppo")):
        with pytest.raises(SystemExit) as e:
            main(["--run", run])
        assert e.value.code == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and "error:" in lines[0] and needle in lines[0], lines
    proc = subprocess.run([sys.executable, "-m", "experiments.mujoco_beta", "--help"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "--run" in proc.stdout


@pytest.mark.parametrize("noise", ["1e300", "10.5", "-0.1", "nan"])
def test_cli_bounds_the_noise_like_experiments_mujoco_before_reading_the_run(noise, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--run", str(tmp_path / "run"), "--noise", noise])
    lines = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(lines) == 1, lines
    assert "--noise must be a finite sigma in [0, 10] (as in experiments.mujoco)" in lines[0]
    assert not (tmp_path / "run").exists()
