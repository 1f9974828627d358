"""experiments.mujoco_report: pooling by (task, noise, method), Welch tests, tables, relative paths."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as st

from experiments import mujoco_report as R

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def fake_run(folder, env, algo, noise, seed, score, clip="joint", hidden=(64, 64), beta=None, beta_std=0.2,
             late=None):
    """A results.json shaped like experiments.mujoco's, with a last-10 score of ``score``."""
    steps = [1000 * (i + 1) for i in range(20)]
    rets = list(np.linspace(0, score, 10)) + [score] * 10
    curve = {"global_step": [5000, 10000, 20000]}
    if beta is not None:
        curve.update(beta_mean=[0.5, 0.5, beta], beta_std=[0.1, 0.1, beta_std])
    res = {"experiment": "mujoco", "env_id": env, "algo": algo, "seed": seed, "noise": noise,
           "finished": True, "steps_trained": 20000,
           "signature": {"algo": algo, "config": {"hidden": list(hidden)}, "critic": {"clip": clip} if algo == "rppo" else {}},
           "summary": {"return_last10": float(np.mean(rets[-10:])), "return_last10pct_steps": late}, "curve": curve,
           "episodes": {"global_step": steps, "return": rets, "length": [100] * 20}}
    d = folder / f"{env}_{algo}_{clip}_{noise}_{seed}"
    d.mkdir(parents=True)
    (d / "results.json").write_text(json.dumps(res))
    return d


def test_method_labels_distinguish_the_clip_and_the_network_width(tmp_path):
    assert R.method_of({"algo": "ppo", "signature": {"config": {"hidden": [64, 64]}}}) == "ppo"
    assert R.method_of({"algo": "rppo", "signature": {"critic": {"clip": "separate"}}}) == "rppo-separate"
    assert R.method_of({"algo": "ppo", "signature": {"config": {"hidden": [90, 90]}}}) == "ppo-90x90"


def test_report_pools_seeds_and_welch_matches_scipy(tmp_path):
    ppo, rppo = [1000.0, 1200.0, 900.0], [1500.0, 1700.0, 1400.0, 1650.0]
    for s, v in enumerate(ppo):
        fake_run(tmp_path, "Hopper-v4", "ppo", 0.1, s, v)
    for s, v in enumerate(rppo):
        fake_run(tmp_path, "Hopper-v4", "rppo", 0.1, s, v, beta=0.3 + 0.01 * s)
    fake_run(tmp_path, "Hopper-v4", "rppo", 0.1, 0, 100.0, clip="separate")
    groups = R.pool(R.find_runs([tmp_path]))
    rep = R.report(groups)
    row = {r["method"]: r for r in rep["rows"]}
    assert row["ppo"]["n"] == 3 and row["ppo"]["mean"] == pytest.approx(np.mean(ppo), abs=1e-9)
    assert row["ppo"]["se"] == pytest.approx(np.std(ppo, ddof=1) / np.sqrt(3), rel=1e-12)
    assert row["rppo"]["seeds"] == [0, 1, 2, 3] and row["rppo-separate"]["n"] == 1
    t = next(t for t in rep["welch_tests"] if (t["a"], t["b"]) == ("rppo", "ppo"))
    ref = st.ttest_ind(rppo, ppo, equal_var=False)
    assert t["p"] == pytest.approx(ref.pvalue, rel=1e-12) and t["t"] == pytest.approx(ref.statistic, rel=1e-12)
    assert t["diff"] == pytest.approx(np.mean(rppo) - np.mean(ppo), abs=1e-9)
    beta = next(b for b in rep["beta"] if b["method"] == "rppo")
    assert beta["beta_mean"]["mean"] == pytest.approx(0.315) and beta["n"] == 4
    md = R.markdown(rep)
    assert "| Hopper-v4 | 0.1 | 1033 ± 88 (n=3) |" in md and "rppo − ppo" in md


def test_beta_of_the_two_clips_is_compared_with_welch(tmp_path):
    joint, separate = [0.20, 0.22, 0.19], [0.30, 0.33, 0.29, 0.31]
    joint_std, separate_std = [0.05, 0.06, 0.04], [0.05, 0.07, 0.06, 0.06]
    for s, b in enumerate(joint):
        fake_run(tmp_path, "Walker2d-v4", "rppo", 0.1, s, 1000.0 + s, beta=b, beta_std=joint_std[s])
    for s, b in enumerate(separate):
        fake_run(tmp_path, "Walker2d-v4", "rppo", 0.1, s, 900.0 + s, clip="separate", beta=b, beta_std=separate_std[s])
    rep = R.report(R.pool(R.find_runs([tmp_path])))
    t = next(t for t in rep["beta_welch_tests"] if t["statistic"] == "beta_mean")
    ref = st.ttest_ind(joint, separate, equal_var=False)
    assert (t["a"], t["b"], t["n_a"], t["n_b"]) == ("rppo", "rppo-separate", 3, 4)
    assert t["p"] == pytest.approx(ref.pvalue, rel=1e-12) and t["diff"] == pytest.approx(np.mean(joint) - np.mean(separate))
    std_test = next(t for t in rep["beta_welch_tests"] if t["statistic"] == "beta_std")
    assert std_test["p"] == pytest.approx(st.ttest_ind(joint_std, separate_std, equal_var=False).pvalue, rel=1e-12)
    assert "beta_mean | rppo − rppo-separate (n=3, 4)" in R.markdown(rep)
    assert all("per_seed" not in b for b in rep["beta"])


def test_the_same_run_twice_is_an_error_not_counted_twice(tmp_path):
    fake_run(tmp_path / "a", "Hopper-v4", "ppo", 0.0, 0, 10.0)
    fake_run(tmp_path / "b", "Hopper-v4", "ppo", 0.0, 0, 10.0)
    with pytest.raises(ValueError, match="two runs of Hopper-v4 noise 0 ppo seed 0"):
        R.pool(R.find_runs([tmp_path]))


def test_cli_writes_table_figure_and_json_with_relative_paths_and_collects(tmp_path):
    for s in range(2):
        fake_run(tmp_path / "sweep", "Walker2d-v4", "ppo", 0.0, s, 100.0 + s)
        fake_run(tmp_path / "sweep", "Walker2d-v4", "rppo", 0.0, s, 200.0 + s, beta=0.4)
    out, col = tmp_path / "rep", tmp_path / "collected"
    proc = subprocess.run([sys.executable, "-m", "experiments.mujoco_report", "sweep", "--out", "rep",
                           "--collect", "collected"], cwd=tmp_path, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": ROOT})
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "results.json").read_text())
    assert all(not p.startswith("/") for r in res["rows"] for p in r["runs"])
    assert res["command"].startswith("python -m experiments.mujoco_report") and res["n_runs"] == 4
    assert (out / "figure.png").stat().st_size > 0 and (out / "beta.png").stat().st_size > 0
    assert not (out / "a2c.png").exists()                     # no A2C run, no A2C figure
    assert len(list(col.glob("*/results.json"))) == 4
    again = subprocess.run([sys.executable, "-m", "experiments.mujoco_report", "collected", "--out", "rep2"],
                           cwd=tmp_path, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ROOT})
    assert again.returncode == 0
    assert (tmp_path / "rep2" / "table.md").read_text().split("\n")[4:] == (out / "table.md").read_text().split("\n")[4:]


def test_a2c_runs_get_their_own_figure_and_stay_out_of_the_main_one(tmp_path):
    for s in range(2):
        fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, s, 100.0 + s)
        fake_run(tmp_path / "runs", "Hopper-v4", "a2c", 0.0, s, 50.0 + s)
    groups = R.pool(R.find_runs([tmp_path / "runs"]))
    seen = []
    assert R.plot_table(groups, tmp_path / "none.png", keep=lambda m: False) is None
    main = R.plot_table(groups, tmp_path / "main.png", keep=lambda m: seen.append(m) or m not in R.A2C_METHODS)
    a2c = R.plot_table(groups, tmp_path / "a2c.png", keep=lambda m: m in R.A2C_METHODS)
    assert sorted(seen) == ["a2c", "ppo"] and main.stat().st_size > 0 and a2c.stat().st_size > 0
    assert not (tmp_path / "none.png").exists()


@pytest.mark.parametrize("args,needle", [(["nope"], "RUN_DIR nope"), ([".", "--out", "f"], "--out f")])
def test_bad_input_is_one_line_with_exit_2(tmp_path, args, needle):
    (tmp_path / "f").write_text("x")
    proc = subprocess.run([sys.executable, "-m", "experiments.mujoco_report", *args], cwd=tmp_path,
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ROOT})
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr


def test_more_seeds_flags_differences_within_one_se_of_significance():
    dof = 6.0
    t_crit = st.t.ppf(0.975, dof)
    assert R.more_seeds({"t": t_crit - 0.99, "dof": dof}) is True        # one s.e. short of significance
    assert R.more_seeds({"t": -(t_crit - 0.5), "dof": dof}) is True      # the sign does not matter
    assert R.more_seeds({"t": t_crit - 1.01, "dof": dof}) is False       # further than one s.e.
    assert R.more_seeds({"t": t_crit + 0.01, "dof": dof}) is False       # already significant
    assert R.more_seeds({"t": None, "dof": None}) is None
    # in the report: 3 and 3 seeds whose difference is 2.3 s.e. (t_crit = 2.78 at dof 4)
    groups = {("Hopper-v4", "all", 0.1, "ppo"): [(s, v, "p", {}) for s, v in enumerate([0.0, 1.0, 2.0])],
              ("Hopper-v4", "all", 0.1, "rppo"): [(s, v, "p", {}) for s, v in enumerate([1.9, 2.9, 3.9])]}
    t = R.report(groups)["welch_tests"][0]
    assert t["t"] == pytest.approx(1.9 / np.sqrt(2 / 3)) and t["more_seeds"] is True
    assert "| yes |" in R.markdown(R.report(groups))


def test_the_late_score_is_tested_alongside_and_skipped_where_a_run_lacks_it(tmp_path):
    late_ppo, late_rppo = [900.0, 1100.0, 1000.0], [1000.0, 1300.0, 1250.0]
    for s, (v, l) in enumerate(zip([1000.0, 1200.0, 900.0], late_ppo)):
        fake_run(tmp_path, "Hopper-v4", "ppo", 0.1, s, v, late=l)
    for s, (v, l) in enumerate(zip([1500.0, 1700.0, 1400.0], late_rppo)):
        fake_run(tmp_path, "Hopper-v4", "rppo", 0.1, s, v, late=l)
    fake_run(tmp_path, "Walker2d-v4", "ppo", 0.1, 0, 1.0, late=2.0)
    fake_run(tmp_path, "Walker2d-v4", "ppo", 0.1, 1, 3.0, late=4.0)
    fake_run(tmp_path, "Walker2d-v4", "rppo", 0.1, 0, 2.0, late=None)      # no late score: no late test
    fake_run(tmp_path, "Walker2d-v4", "rppo", 0.1, 1, 5.0, late=1.0)
    rep = R.report(R.pool(R.find_runs([tmp_path])))
    assert [(t["env"], t["a"], t["b"]) for t in rep["late_welch_tests"]] == [("Hopper-v4", "rppo", "ppo")]
    t = rep["late_welch_tests"][0]
    ref = st.ttest_ind(late_rppo, late_ppo, equal_var=False)
    assert t["p"] == pytest.approx(ref.pvalue, rel=1e-12) and t["mean_b"] == pytest.approx(1000.0)
    assert len(rep["welch_tests"]) == 2                      # the paper's score is tested on both tasks
    assert "| Hopper-v4 | 0.1 | rppo − ppo (n=3, 3) | 1183 vs 1000 |" in R.markdown(rep)


def test_the_tables_in_the_docs_are_what_the_report_computes_from_the_committed_run_summaries():
    # docs/mujoco.md's tables must be recomputable on a clean checkout from the summaries under docs/
    runs = R.find_runs([os.path.join(ROOT, "docs", "mujoco", "runs")])
    assert len(runs) >= 100, "the run summaries under docs/mujoco/runs are missing"
    md = R.markdown(R.report(R.pool(runs)))
    with open(os.path.join(ROOT, "docs", "mujoco.md")) as f:
        doc = f.read()
    missing = [line for line in md.splitlines() if line.strip() and line not in doc]
    assert not missing, missing[:3]


def test_collected_summaries_carry_no_absolute_out_path(tmp_path):
    d = fake_run(tmp_path / "sweep", "Hopper-v4", "ppo", 0.0, 0, 100.0)
    res = json.loads((d / "results.json").read_text())
    res["command"] = f"python -m experiments.mujoco --env Hopper-v4 --out {d.resolve()} --seed 0"
    res["notes"] = ["kept"]
    (d / "results.json").write_text(json.dumps(res))
    fake_run(tmp_path / "sweep", "Hopper-v4", "ppo", 0.0, 1, 100.0)      # no command: copied as it is
    assert R.collect(R.find_runs([tmp_path / "sweep"]), tmp_path / "col") == 2
    got = json.loads((tmp_path / "col" / "Hopper-v4_ppo_noise0_seed0" / "results.json").read_text())
    assert got["command"] == f"python -m experiments.mujoco --env Hopper-v4 --out {d.name} --seed 0"
    assert got["notes"][0] == "kept" and "--out" in got["notes"][1]
    assert "command" not in json.loads((tmp_path / "col" / "Hopper-v4_ppo_noise0_seed1" / "results.json").read_text())
    assert R.portable_command("x --out=/abs/run --y", Path("/abs/run")) == "x --out=run --y"
    assert R.portable_command("x --out rel/run", Path("/abs/run")) == "x --out rel/run"
