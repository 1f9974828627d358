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
from rvf_tabular.deep import algos, report, runs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def fake_run(folder, env, algo, noise, seed, score, clip="joint", hidden=(64, 64), beta=None, beta_std=0.2,
             late=None, observe=None):
    """A results.json shaped like experiments.mujoco's, with a last-10 score of ``score`` (``observe``
    None: an older run that records no observation setting)."""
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
    if observe is not None:
        res["signature"]["config"]["observe"] = observe
        if observe != "all":
            res["observe"] = observe
    d = folder / f"{env}_{algo}_{clip}{'' if observe in (None, 'all') else '_' + observe}_{noise}_{seed}"
    d.mkdir(parents=True)
    (d / "results.json").write_text(json.dumps(res))
    return d


def test_method_labels_distinguish_the_clip_and_the_network_width(tmp_path):
    assert runs.method_of({"algo": "ppo", "signature": {"config": {"hidden": [64, 64]}}}) == "ppo"
    assert runs.method_of({"algo": "rppo", "signature": {"critic": {"clip": "separate"}}}) == "rppo-separate"
    assert runs.method_of({"algo": "ppo", "signature": {"config": {"hidden": [90, 90]}}}) == "ppo-90x90"


def test_report_pools_seeds_and_welch_matches_scipy(tmp_path):
    ppo, rppo = [1000.0, 1200.0, 900.0], [1500.0, 1700.0, 1400.0, 1650.0]
    for s, v in enumerate(ppo):
        fake_run(tmp_path, "Hopper-v4", "ppo", 0.1, s, v)
    for s, v in enumerate(rppo):
        fake_run(tmp_path, "Hopper-v4", "rppo", 0.1, s, v, beta=0.3 + 0.01 * s)
    fake_run(tmp_path, "Hopper-v4", "rppo", 0.1, 0, 100.0, clip="separate")
    groups = runs.pool(runs.find_runs([tmp_path]))
    rep = report.report(groups)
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
    md = report.markdown(rep)
    assert "| Hopper-v4 | 0.1 | 1033 ± 88 (n=3) |" in md and "rppo − ppo" in md


def test_beta_of_the_two_clips_is_compared_with_welch(tmp_path):
    joint, separate = [0.20, 0.22, 0.19], [0.30, 0.33, 0.29, 0.31]
    joint_std, separate_std = [0.05, 0.06, 0.04], [0.05, 0.07, 0.06, 0.06]
    for s, b in enumerate(joint):
        fake_run(tmp_path, "Walker2d-v4", "rppo", 0.1, s, 1000.0 + s, beta=b, beta_std=joint_std[s])
    for s, b in enumerate(separate):
        fake_run(tmp_path, "Walker2d-v4", "rppo", 0.1, s, 900.0 + s, clip="separate", beta=b, beta_std=separate_std[s])
    rep = report.report(runs.pool(runs.find_runs([tmp_path])))
    t = next(t for t in rep["beta_welch_tests"] if t["statistic"] == "beta_mean")
    ref = st.ttest_ind(joint, separate, equal_var=False)
    assert (t["a"], t["b"], t["n_a"], t["n_b"]) == ("rppo", "rppo-separate", 3, 4)
    assert t["p"] == pytest.approx(ref.pvalue, rel=1e-12) and t["diff"] == pytest.approx(np.mean(joint) - np.mean(separate))
    std_test = next(t for t in rep["beta_welch_tests"] if t["statistic"] == "beta_std")
    assert std_test["p"] == pytest.approx(st.ttest_ind(joint_std, separate_std, equal_var=False).pvalue, rel=1e-12)
    assert "beta_mean | rppo − rppo-separate (n=3, 4)" in report.markdown(rep)
    assert all("per_seed" not in b for b in rep["beta"])


def test_the_same_run_twice_is_an_error_not_counted_twice(tmp_path):
    fake_run(tmp_path / "a", "Hopper-v4", "ppo", 0.0, 0, 10.0)
    fake_run(tmp_path / "b", "Hopper-v4", "ppo", 0.0, 0, 10.0)
    with pytest.raises(ValueError, match="two runs of Hopper-v4 noise 0 ppo seed 0"):
        runs.pool(runs.find_runs([tmp_path]))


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
    groups = runs.pool(runs.find_runs([tmp_path / "runs"]))
    seen = []
    assert report.plot_table(groups, tmp_path / "none.png", keep=lambda m: False) is None
    main = report.plot_table(groups, tmp_path / "main.png", keep=lambda m: seen.append(m) or m not in R.A2C_METHODS)
    a2c = report.plot_table(groups, tmp_path / "a2c.png", keep=lambda m: m in R.A2C_METHODS)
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
    assert report.more_seeds({"t": t_crit - 0.99, "dof": dof}) is True        # one s.e. short of significance
    assert report.more_seeds({"t": -(t_crit - 0.5), "dof": dof}) is True      # the sign does not matter
    assert report.more_seeds({"t": t_crit - 1.01, "dof": dof}) is False       # further than one s.e.
    assert report.more_seeds({"t": t_crit + 0.01, "dof": dof}) is False       # already significant
    assert report.more_seeds({"t": None, "dof": None}) is None
    # in the report: 3 and 3 seeds whose difference is 2.3 s.e. (t_crit = 2.78 at dof 4)
    groups = {("Hopper-v4", "all", 0.1, "ppo"): [(s, v, "p", {}) for s, v in enumerate([0.0, 1.0, 2.0])],
              ("Hopper-v4", "all", 0.1, "rppo"): [(s, v, "p", {}) for s, v in enumerate([1.9, 2.9, 3.9])]}
    t = report.report(groups)["welch_tests"][0]
    assert t["t"] == pytest.approx(1.9 / np.sqrt(2 / 3)) and t["more_seeds"] is True
    assert "| yes |" in report.markdown(report.report(groups))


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
    rep = report.report(runs.pool(runs.find_runs([tmp_path])))
    assert [(t["env"], t["a"], t["b"]) for t in rep["late_welch_tests"]] == [("Hopper-v4", "rppo", "ppo")]
    t = rep["late_welch_tests"][0]
    ref = st.ttest_ind(late_rppo, late_ppo, equal_var=False)
    assert t["p"] == pytest.approx(ref.pvalue, rel=1e-12) and t["mean_b"] == pytest.approx(1000.0)
    assert len(rep["welch_tests"]) == 2                      # the paper's score is tested on both tasks
    assert "| Hopper-v4 | 0.1 | rppo − ppo (n=3, 3) | 1183 vs 1000 |" in report.markdown(rep)


def test_the_tables_in_the_docs_are_what_the_report_computes_from_the_committed_run_summaries():
    # docs/mujoco.md's tables, the aggregate over tasks included, must be recomputable on a clean checkout
    # from the summaries and the random-policy scores under docs/
    scan = runs.scan_runs([os.path.join(ROOT, "docs", "mujoco", "runs")])
    found = scan["runs"]
    assert len(found) >= 100, "the run summaries under docs/mujoco/runs are missing"
    assert not scan["unreadable"] and not scan["unfinished"] and not runs.unscored(found)
    rep = report.report(runs.pool(found), R.load_random_scores(R.RANDOM_SCORES))
    md = report.markdown(rep)
    with open(os.path.join(ROOT, "docs", "mujoco.md")) as f:
        doc = f.read()
    missing = [line for line in md.splitlines() if line.strip() and line not in doc]
    assert not missing, missing[:3]
    sets = [x for x in rep["aggregate"]["sets"] if x["observe"] == "all"]     # the masked table has its own
    assert [(x["observe"], x["noise"], len(x["tasks"])) for x in sets] == [("all", 0.0, 5), ("all", 0.1, 5)]
    assert all({"ppo", "rppo"} <= {m["method"] for m in x["methods"]} for x in sets)
    assert all(any((c["a"], c["b"]) == ("rppo", "ppo") for c in x["improvement"]) for x in sets)
    assert "IQM [95% CI]" in md and "rppo > ppo (n=25, 25)" in md
    # every non-empty cell of the final-return table says its n
    table = md.split("\n\n")[1].splitlines()[2:]
    cells = [c.strip() for line in table for c in line.strip("|").split("|")[2:]]
    assert cells and all(c == "" or c.endswith(")") and "(n=" in c for c in cells)


def test_collected_summaries_carry_no_absolute_out_path(tmp_path):
    d = fake_run(tmp_path / "sweep", "Hopper-v4", "ppo", 0.0, 0, 100.0)
    res = json.loads((d / "results.json").read_text())
    res["command"] = f"python -m experiments.mujoco --env Hopper-v4 --out {d.resolve()} --seed 0"
    res["notes"] = ["kept"]
    (d / "results.json").write_text(json.dumps(res))
    fake_run(tmp_path / "sweep", "Hopper-v4", "ppo", 0.0, 1, 100.0)      # no command: copied as it is
    assert R.collect(runs.find_runs([tmp_path / "sweep"]), tmp_path / "col") == 2
    got = json.loads((tmp_path / "col" / "Hopper-v4_ppo_noise0_seed0" / "results.json").read_text())
    assert got["command"] == f"python -m experiments.mujoco --env Hopper-v4 --out {d.name} --seed 0"
    assert got["notes"][0] == "kept" and "--out" in got["notes"][1]
    assert "command" not in json.loads((tmp_path / "col" / "Hopper-v4_ppo_noise0_seed1" / "results.json").read_text())
    assert R.portable_command("x --out=/abs/run --y", Path("/abs/run")) == "x --out=run --y"
    assert R.portable_command("x --out rel/run", Path("/abs/run")) == "x --out rel/run"


def run_cli(args, cwd):
    return subprocess.run([sys.executable, "-m", "experiments.mujoco_report", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ROOT})


def write_random_scores(path, scores):
    path.write_text(json.dumps({"tasks": {env: {"mean": v, "n": 100} for env, v in scores.items()}}))
    return path


def test_known_algos_and_observation_settings_are_the_trainers(tmp_path):
    from rvf_tabular.deep.observe import OBSERVATIONS
    assert set(algos.names()) >= {"ppo", "rppo", "ppo_large", "gru_ppo_episode", "gru_ppo_window", "a2c", "ra2c"}
    assert runs.OBSERVE == tuple(OBSERVATIONS)
    assert runs.run_name("Hopper-v4", "ppo", 0.1, 2, "positions") == "Hopper-v4_ppo_positions_noise0.1_seed2"


def test_observation_settings_get_their_own_tables_and_leave_the_full_observation_tables_alone(tmp_path):
    full_ppo0, full_ppo, full_rppo = [100.0, 120.0, 110.0], [90.0, 95.0, 70.0], [105.0, 99.0, 111.0]
    pos_ppo, pos_rppo = [40.0, 50.0, 45.0], [60.0, 65.0, 20.0]
    for s in range(3):
        fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, s, full_ppo0[s])                     # records nothing
        fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.1, s, full_ppo[s], observe="all")
        fake_run(tmp_path / "runs", "Hopper-v4", "rppo", 0.1, s, full_rppo[s])
    full_only = report.markdown(report.report(runs.pool(runs.find_runs([tmp_path / "runs"])), {"Hopper-v4": 10.0}))
    for s in range(3):
        fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.1, s, pos_ppo[s], observe="positions")
        fake_run(tmp_path / "runs", "Hopper-v4", "rppo", 0.1, s, pos_rppo[s], observe="positions")
    groups = runs.pool(runs.find_runs([tmp_path / "runs"]))
    assert sorted(groups) == [("Hopper-v4", "all", 0.0, "ppo"), ("Hopper-v4", "all", 0.1, "ppo"),
                              ("Hopper-v4", "all", 0.1, "rppo"), ("Hopper-v4", "positions", 0.1, "ppo"),
                              ("Hopper-v4", "positions", 0.1, "rppo")]
    rep = report.report(groups, {"Hopper-v4": 10.0})
    md = report.markdown(rep)
    assert md.startswith(full_only.rstrip("\n"))                     # the full-observation tables unchanged
    assert "Final return (mean of the last 10 training episodes; mean ± s.e. over seeds, n seeds) — observations: " \
           "positions only (joint velocities removed)" in md
    pos_test = next(t for t in rep["welch_tests"] if t["observe"] == "positions")
    ref = st.ttest_ind(pos_rppo, pos_ppo, equal_var=False)
    assert pos_test["p"] == pytest.approx(ref.pvalue, rel=1e-12) and (pos_test["n_a"], pos_test["n_b"]) == (3, 3)
    assert f"| Hopper-v4 | 0.1 | {np.mean(pos_ppo):.0f} ± {st.sem(pos_ppo):.0f} (n=3) |" in md
    # the positions aggregate is normalised by the same random score and PPO's noise-0 mean with full observations
    top = np.mean(full_ppo0)
    norm = lambda xs: [(x - 10.0) / (top - 10.0) for x in xs]
    agg = {(x["observe"], x["noise"]): x for x in rep["aggregate"]["sets"]}
    pos = agg[("positions", 0.1)]
    assert rep["aggregate"]["normalisers"]["Hopper-v4"] == {"random": 10.0, "ppo_noise0_mean": top, "ppo_noise0_n": 3}
    iqm = {m["method"]: m for m in pos["methods"]}
    assert iqm["ppo"]["iqm"] == pytest.approx(np.mean(norm(pos_ppo))) and iqm["ppo"]["n"] == 3   # n < 4: the mean
    assert pos["improvement"][0]["p"] == pytest.approx(st.mannwhitneyu(pos_rppo, pos_ppo).statistic / 9)
    assert "P(a > b)" in md and md.count("Aggregate over tasks") == 2
    # figures: one per observation setting, or every setting in one (labelled) as a sweep draws it
    assert report.plot_table(groups, tmp_path / "pos.png", observe="positions").stat().st_size > 0
    assert report.plot_table(groups, tmp_path / "vel.png", observe="velocities") is None
    assert report.plot_table(groups, tmp_path / "every.png").stat().st_size > 0


def test_the_observation_setting_is_read_from_the_config_or_the_top_level_and_checked(tmp_path):
    assert runs.observe_of({"signature": {"config": {}}}) == "all"
    assert runs.observe_of({"observe": "positions", "signature": {"config": {}}}) == "positions"
    assert runs.observe_of({"signature": {"config": {"observe": "velocities"}}}) == "velocities"
    with pytest.raises(ValueError, match="disagree|but 'velocities'"):
        runs.observe_of({"observe": "velocities", "signature": {"config": {"observe": "positions"}}})
    d = fake_run(tmp_path, "Hopper-v4", "ppo", 0.0, 0, 1.0, observe="pixels")
    assert runs.read_run(d / "results.json") == ("unreadable", "has an unknown observation setting 'pixels' "
                                                            "(known: all, positions, velocities)")


@pytest.mark.parametrize("change,needle", [(lambda r: r.pop("episodes"), "no usable 'episodes'"),
                                           (lambda r: r.update(seed="0"), "no usable 'seed'"),
                                           (lambda r: r.update(noise=-1.0),
                                            "records an invalid setting: noise must be a finite sigma in [0, 10]"),
                                           (lambda r: r.update(noise=10.5), "noise must be a finite sigma in [0, 10]"),
                                           (lambda r: r["curve"].pop("beta_std"), "beta_mean, beta_std"),
                                           (lambda r: r["signature"].update(critic=[1]), "not shaped like")])
def test_a_summary_missing_what_the_report_reads_is_unreadable(tmp_path, change, needle):
    d = fake_run(tmp_path, "Hopper-v4", "rppo", 0.0, 0, 1.0, beta=0.3)
    assert runs.read_run(d / "results.json")[0] == "run"
    res = json.loads((d / "results.json").read_text())
    change(res)
    (d / "results.json").write_text(json.dumps(res))
    kind, why = runs.read_run(d / "results.json")
    assert kind == "unreadable" and needle in why


def test_collect_names_a_run_of_another_observation_setting_after_it(tmp_path):
    fake_run(tmp_path / "sweep", "Hopper-v4", "ppo", 0.1, 2, 1.0, observe="positions")
    fake_run(tmp_path / "sweep", "Hopper-v4", "ppo", 0.1, 2, 1.0)
    R.collect(runs.find_runs([tmp_path / "sweep"]), tmp_path / "col")
    assert sorted(p.name for p in (tmp_path / "col").iterdir()) == ["Hopper-v4_ppo_noise0.1_seed2",
                                                                   "Hopper-v4_ppo_positions_noise0.1_seed2"]


def _two_runs_and(tmp_path, broken: str):
    fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, 0, 100.0)
    d = fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, 1, 120.0)
    f = d / "results.json"
    if broken == "truncated":
        f.write_text(f.read_text()[:200])
    elif broken == "list":
        f.write_text(json.dumps([1, 2, 3]))
    elif broken == "foo":
        res = json.loads(f.read_text())
        res["algo"] = res["signature"]["algo"] = "foo"
        f.write_text(json.dumps(res))
    return f


@pytest.mark.parametrize("broken,needle", [("truncated", "is not valid JSON"), ("list", "holds a JSON list"),
                                           ("foo", "unknown algo 'foo'")])
def test_a_run_that_cannot_be_used_stops_the_report_unless_skipped_and_is_then_listed(tmp_path, broken, needle):
    f = _two_runs_and(tmp_path, broken)
    write_random_scores(tmp_path / "random.json", {"Hopper-v4": 10.0})
    proc = run_cli(["runs", "--out", "rep", "--random-scores", "random.json"], tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert needle in proc.stderr and str(f.relative_to(tmp_path)) in proc.stderr and "Traceback" not in proc.stderr
    assert "--skip-unreadable" in proc.stderr and not (tmp_path / "rep" / "table.md").exists()
    proc = run_cli(["runs", "--out", "rep", "--random-scores", "random.json", "--skip-unreadable"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert f"left out {f.relative_to(tmp_path)}: " in proc.stderr and needle in proc.stderr
    md = (tmp_path / "rep" / "table.md").read_text()
    assert "| Hopper-v4 | 0 | 100 (n=1) |" in md and "foo" not in md.split("**Left out")[0]
    assert "**Left out of every table above:**" in md and needle in md
    res = json.loads((tmp_path / "rep" / "results.json").read_text())
    assert [x["run"] for x in res["left_out"]] == [str(f.relative_to(tmp_path))]


def test_a_diverged_run_is_listed_not_silently_dropped(tmp_path):
    fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, 0, 100.0)
    d = fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, 1, 100.0)
    res = json.loads((d / "results.json").read_text())
    res["summary"]["return_last10"] = None
    (d / "results.json").write_text(json.dumps(res))
    found = runs.find_runs([tmp_path / "runs"])
    assert len(found) == 2 and [p for p, _ in runs.unscored(found)] == [d / "results.json"]
    proc = run_cli(["runs", "--out", "rep"], tmp_path)
    assert proc.returncode == 0 and "no finite score" in proc.stderr
    assert "no finite score" in (tmp_path / "rep" / "table.md").read_text()


def test_a_task_without_a_random_score_is_left_out_of_the_aggregate_loudly(tmp_path):
    for s in range(2):
        fake_run(tmp_path / "runs", "Hopper-v4", "ppo", 0.0, s, 100.0 + s)
        fake_run(tmp_path / "runs", "Swimmer-v4", "ppo", 0.0, s, 30.0 + s)
    write_random_scores(tmp_path / "random.json", {"Hopper-v4": 10.0})
    proc = run_cli(["runs", "--out", "rep", "--random-scores", "random.json"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "WARNING: Swimmer-v4 is left out of the aggregate: no random-policy score recorded" in proc.stderr
    md = (tmp_path / "rep" / "table.md").read_text()
    assert "| Swimmer-v4 | NOT NORMALISED: no random-policy score recorded | | |" in md
    assert "**noise 0, tasks left out of the aggregate**: Swimmer-v4 (no random-policy score recorded)" in md
    assert "| 0 | ppo | 1 | 2 |" in md                                     # Hopper alone, its 2 runs
    proc = run_cli(["runs", "--out", "rep2", "--random-scores", "absent.json"], tmp_path)
    assert proc.returncode == 0 and "no random-policy scores at absent.json" in proc.stderr
    proc = run_cli(["runs", "--out", "rep3", "--random-scores", "runs"], tmp_path)
    assert proc.returncode == 2 and "--random-scores runs is a folder" in proc.stderr


@pytest.mark.parametrize("flag", ["--out", "--collect"])
def test_an_unwritable_out_or_collect_is_one_line_before_any_run_is_read(tmp_path, flag):
    _two_runs_and(tmp_path, "truncated")            # would be an error too: the folder is checked first
    (tmp_path / "file").write_text("x")
    args = ["runs", flag, "file/sub"] + (["--out", "rep"] if flag == "--collect" else [])
    proc = run_cli(args, tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert f"{flag} file/sub is not a writable folder" in proc.stderr and "Traceback" not in proc.stderr
    if os.geteuid() != 0:                           # root writes into a read-only folder regardless
        (tmp_path / "ro").mkdir(mode=0o500)
        proc = run_cli(["runs", flag, "ro/x"] + (["--out", "rep"] if flag == "--collect" else []), tmp_path)
        assert proc.returncode == 2 and f"{flag} ro/x is not a writable folder" in proc.stderr


def test_the_random_policy_score_is_measured_seeded_and_recorded(tmp_path):
    a = R.measure_random("InvertedDoublePendulum-v4", episodes=3, seed=5)
    assert a == R.measure_random("InvertedDoublePendulum-v4", episodes=3, seed=5) and a["n"] == 3
    assert a != R.measure_random("InvertedDoublePendulum-v4", episodes=3, seed=6)
    # by hand: the same episodes, summed raw rewards
    from rvf_tabular.deep.envs import make_env
    env, rng, rets = make_env("InvertedDoublePendulum-v4"), np.random.default_rng(5), []
    env.reset(seed=5)
    for ep in range(3):
        if ep:
            env.reset()
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32))
            total, done = total + r, term or trunc
        rets.append(total)
    assert a["mean"] == pytest.approx(np.mean(rets), rel=1e-12)
    proc = run_cli(["--measure-random", "InvertedDoublePendulum-v4", "--episodes", "3", "--seed", "5",
                    "--random-scores", "r/random.json"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "r" / "random.json").read_text())
    assert doc["command"].startswith("python -m experiments.mujoco_report --measure-random") and doc["episodes"] == 3
    assert R.load_random_scores(tmp_path / "r" / "random.json") == {"InvertedDoublePendulum-v4": a["mean"]}
    for args, needle in ((["--measure-random", "Nope-v0"], "unknown gymnasium id 'Nope-v0'"),
                         (["--measure-random", "Hopper-v4", "--episodes", "0"], "--episodes"),
                         (["runs", "--measure-random", "Hopper-v4"], "not both"), ([], "at least one RUN_DIR"),
                         (["runs", "--episodes", "5"], "--episodes is an option of --measure-random")):
        (tmp_path / "runs").mkdir(exist_ok=True)
        proc = run_cli(args, tmp_path)
        assert proc.returncode == 2 and needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_the_recorded_random_scores_cover_the_five_tasks():
    doc = json.loads(R.RANDOM_SCORES.read_text())
    assert sorted(doc["tasks"]) == ["HalfCheetah-v4", "Hopper-v4", "InvertedDoublePendulum-v4", "Swimmer-v4",
                                    "Walker2d-v4"]
    assert doc["episodes"] == 100 and doc["seed"] == 0 and "--measure-random" in doc["command"]
    assert all(v["n"] == 100 for v in doc["tasks"].values())


def test_a_comparison_with_a_method_run_on_fewer_tasks_is_made_over_the_tasks_both_have(tmp_path):
    # ppo and rppo on three tasks; the GRU policy on two of them (left out of the aggregate, compared over
    # those two), ppo_large on one (no comparison: one task is the Welch test's job)
    tasks = ("HalfCheetah-v4", "Hopper-v4", "Walker2d-v4")
    random = {"HalfCheetah-v4": 0.0, "Hopper-v4": 10.0, "Walker2d-v4": 20.0}
    scores = {"ppo": {t: [100.0, 120.0, 140.0] for t in tasks},
              "rppo": {"HalfCheetah-v4": [90.0, 150.0, 130.0], "Hopper-v4": [115.0, 125.0, 95.0],
                       "Walker2d-v4": [160.0, 100.0, 141.0]},
              "gru_ppo_window": {"HalfCheetah-v4": [110.0, 80.0], "Walker2d-v4": [150.0, 130.0]},
              "ppo_large": {"Hopper-v4": [105.0, 135.0]}}
    for m, per_task in scores.items():
        for t, xs in per_task.items():
            for s, x in enumerate(xs):
                fake_run(tmp_path, t, m, 0.0, s, x)
    rep = report.report(runs.pool(runs.find_runs([tmp_path])), random, n_resamples=500)
    (agg,) = rep["aggregate"]["sets"]
    assert [m["method"] for m in agg["methods"]] == ["ppo", "rppo"]
    assert [(c["a"], c["b"]) for c in agg["improvement"]] == [("rppo", "ppo")]
    (c,) = agg["shared_tasks"]                                   # rppo > ppo is not repeated; ppo_large has one task
    assert (c["a"], c["b"], c["tasks"]) == ("rppo", "gru_ppo_window", ["HalfCheetah-v4", "Walker2d-v4"])
    top = {t: np.mean(scores["ppo"][t]) for t in tasks}          # PPO's noise-0 mean normalises every task
    norm = lambda t, xs: [(x - random[t]) / (top[t] - random[t]) for x in xs]
    shared = ("HalfCheetah-v4", "Walker2d-v4")
    by_hand = np.mean([st.mannwhitneyu(scores["rppo"][t], scores["gru_ppo_window"][t]).statistic / 6 for t in shared])
    assert c["p"] == pytest.approx(by_hand, rel=1e-12)
    gru_norm = sorted(x for t in shared for x in norm(t, scores["gru_ppo_window"][t]))   # 4 runs: IQM = middle two
    assert c["iqm_b"]["iqm"] == pytest.approx(np.mean(gru_norm[1:3]), rel=1e-12) and c["iqm_b"]["n"] == 4
    assert c["iqm_a"]["n"] == 6 and c["ci"][0] <= c["p"] <= c["ci"][1]
    assert "| 0 | rppo > gru_ppo_window (n=6, 4) | HalfCheetah, Walker2d |" in report.markdown(rep)
