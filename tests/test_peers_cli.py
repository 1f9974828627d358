"""experiments.ptd_figure and experiments.suite end to end on tiny runs, and their argument errors.

Methods are registry specs: the earlier ``etd_fixed`` / ``rtd_typed`` given on the command line are
``etd:interest=fixed`` / ``rtd:beta_features=observation_type`` in the results."""
import json
import subprocess
import sys

import numpy as np
import pytest

from experiments import ptd_figure, suite
from rvf_tabular.toolkit.search import grid_points as grid
from rvf_tabular.toolkit.summary import summarize


def test_ptd_figure_writes_rows_curves_and_figure(tmp_path):
    assert ptd_figure.main(["--tasks", "ychain", "--lengths", "5", "--methods", "ptd,etd_fixed,rtd_typed",
                            "--seeds", "3", "--search-seeds", "2", "--episodes", "6", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert (tmp_path / "ptd_figure.png").stat().st_size > 0
    rows = {r["method"]: r for r in data["rows"]}
    assert set(rows) == {"ptd", "etd:interest=fixed", "rtd:beta_features=observation_type"}
    for r in rows.values():
        assert {"task", "length", "method", "final_mean", "final_se", "seeds"} <= set(r)
        assert r["task"] == "ychain" and r["length"] == 5 and r["seeds"] == 3
    assert rows["ptd"]["hyper"] == {"alpha": 0.1} and rows["etd:interest=fixed"]["hyper"] == {"alpha": 3.0}
    curve = data["curves"]["ychain"]["5"]["ptd"]
    assert len(curve["mean"]) == 7  # before the first episode and after each of 6
    assert curve["mean"][0] == pytest.approx((0.5 ** 2 + 2 ** 2 + 1) / 3)  # zero weights
    assert "rtd:beta_features=observation_type" in data["searches"]["ychain"]["5"]
    assert set(data["learned_beta"]["ychain"]["5"]["rtd:beta_features=observation_type"]) >= {"fully_observed", "noisy"}


def test_suite_writes_table_and_grid_and_matches_a_rerun(tmp_path):
    args = ["--tasks", "ychain:5,random_walk:5", "--methods", "ptd,lstd", "--seeds", "3", "--search-seeds", "2",
            "--episodes", "5"]
    assert suite.main(args + ["--out", str(tmp_path / "a")]) == 0
    assert suite.main(args + ["--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "results.json").read_text())
    b = json.loads((tmp_path / "b" / "results.json").read_text())
    assert [r["final_mean"] for r in a["rows"]] == [r["final_mean"] for r in b["rows"]]  # bit-identical reruns
    assert len(a["rows"]) == 4 and (tmp_path / "a" / "suite.png").stat().st_size > 0
    table = (tmp_path / "a" / "table.md").read_text()
    assert "| ychain:5 | PTD |" in table and "LSTD(lambda)" in table


@pytest.mark.parametrize("module,args", [
    ("experiments.ptd_figure", ["--tasks", "maze"]),
    ("experiments.ptd_figure", ["--lengths", "1"]),
    ("experiments.suite", ["--methods", "ptd,nope"]),
    ("experiments.suite", ["--tasks", "ychain:x"]),
    ("experiments.suite", ["--seed", "3", "--search-seed", "3"]),
    ("experiments.suite", ["--workers", "0"]),
    ("experiments.ptd_figure", ["--workers", "0"]),
    ("experiments.suite", ["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"]),
    ("experiments.ptd_figure", ["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"]),
    ("experiments.ptd_figure", ["--scheduler", "notaurl"]),
])
def test_bad_arguments_exit_2_with_one_line(module, args, tmp_path, capsys):
    mod = {"experiments.ptd_figure": ptd_figure, "experiments.suite": suite}[module]
    with pytest.raises(SystemExit) as exc:
        mod.main(args + ["--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]


def test_output_folder_is_checked_before_computing(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = subprocess.run([sys.executable, "-m", "experiments.suite", "--out", str(blocker)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "not a folder" in proc.stderr and "[suite]" not in proc.stderr


def test_summary_leaves_diverged_seeds_out_and_counts_them():
    err = np.array([[1.0, 0.5, 0.2], [1.0, 0.4, 0.4], [1.0, 9.0, 9e9]])
    s = summarize(err, np.array([-1, -1, 1]))
    assert s["seeds"] == 2 and s["diverged"] == 1
    assert s["final_mean"] == pytest.approx(0.3) and s["final_se"] == pytest.approx(0.1)
    assert s["auc_mean"] == pytest.approx((0.35 + 0.4) / 2)
    assert grid({"a": (1, 2), "b": ("x",)}) == [{"a": 1, "b": "x"}, {"a": 2, "b": "x"}]


def test_suite_on_a_local_dask_cluster_matches_the_serial_run(tmp_path):
    pytest.importorskip("dask.distributed")
    args = ["--tasks", "ychain:5", "--methods", "ptd,td0", "--seeds", "2", "--search-seeds", "2", "--episodes", "4"]
    assert suite.main(args + ["--workers", "1", "--out", str(tmp_path / "serial")]) == 0
    assert suite.main(args + ["--scheduler", "local", "--out", str(tmp_path / "dask")]) == 0
    a = json.loads((tmp_path / "serial" / "results.json").read_text())["rows"]
    b = json.loads((tmp_path / "dask" / "results.json").read_text())["rows"]
    assert [(r["method"], r["final_mean"]) for r in a] == [(r["method"], r["final_mean"]) for r in b]


def test_suite_in_two_worker_processes_matches_the_run_in_one(tmp_path):
    """Jobs are independent and seeded by their own arguments: a pool gives the same rows and curves."""
    args = ["--tasks", "ychain:5,two_corridors", "--methods", "ptd,gru,rtd:lam=0.9:view=offline", "--seeds", "2",
            "--search-seeds", "2", "--episodes", "4"]
    assert suite.main(args + ["--workers", "1", "--out", str(tmp_path / "one")]) == 0
    assert suite.main(args + ["--workers", "2", "--out", str(tmp_path / "two")]) == 0
    a = json.loads((tmp_path / "one" / "results.json").read_text())
    b = json.loads((tmp_path / "two" / "results.json").read_text())
    assert a["rows"] == b["rows"] and a["curves"] == b["curves"] and a["searches"] == b["searches"]
    assert (a["config"]["workers"], b["config"]["workers"]) == (1, 2)
    assert suite.longest_first([("t", "ptd"), ("t", "rtd:view=offline"), ("t", "gru")]) == \
        [("t", "gru"), ("t", "rtd:view=offline"), ("t", "ptd")]


def test_ptd_figure_in_worker_processes_matches_the_run_in_one(tmp_path):
    """One (task, length) job per worker or every length in one batch: the same rows, curves,
    searches and learned betas."""
    args = ["--tasks", "ychain,elevator", "--lengths", "3,5", "--methods", "ptd,etd:interest=fixed,ortd",
            "--seeds", "2", "--search-seeds", "2", "--episodes", "5"]
    assert ptd_figure.main(args + ["--workers", "1", "--out", str(tmp_path / "one")]) == 0
    assert ptd_figure.main(args + ["--workers", "2", "--out", str(tmp_path / "two")]) == 0
    a = json.loads((tmp_path / "one" / "results.json").read_text())
    b = json.loads((tmp_path / "two" / "results.json").read_text())
    for key in ("rows", "curves", "searches", "learned_beta"):
        assert a[key] == b[key], key
    jobs = ptd_figure.jobs_for(ptd_figure.parse_args(args + ["--workers", "2", "--out", str(tmp_path / "x")]))
    assert jobs[0] == ("elevator", [5]) and sorted(jobs) == sorted((t, [n]) for t in ("ychain", "elevator") for n in (3, 5))
