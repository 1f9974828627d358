"""The random-walk demo end to end on a small grid, and its argument errors."""
import json
import subprocess
import sys

import pytest

from experiments.random_walk import main


def test_demo_writes_results_and_figure(tmp_path):
    assert main(["--runs", "4", "--alphas", "3", "--lambdas", "0", "0.9", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert (tmp_path / "random_walk.png").stat().st_size > 0
    assert set(data["curves"]) == {"lambda_return", "td_lambda", "true_online_td_lambda"}
    curve = data["curves"]["td_lambda"][1]
    assert curve["lam"] == 0.9 and len(curve["mean"]) == 3
    # alpha = 0 learns nothing: the error is the initial RMS error of the zero estimate, sqrt(mean(v^2)).
    v2 = sum((k / 10 - 1) ** 2 for k in range(1, 20)) / 19
    assert abs(curve["mean"][0] - v2 ** 0.5) < 1e-12


def test_bad_arguments_give_one_line_and_status_2():
    for args in (["--runs", "0"], ["--lambdas", "1.5"], ["--alphas", "x"]):
        proc = subprocess.run([sys.executable, "-m", "experiments.random_walk", *args],
                              capture_output=True, text=True)
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in proc.stderr


@pytest.mark.parametrize("args, fragment", [
    (["--lambdas", "0.5", "0.5"], "argument --lambdas: 0.5 is listed more than once"),
    (["--methods", "td_lambda", "td_lambda"], "argument --methods: 'td_lambda' is listed more than once"),
    (["--methods", "td_lambda", ""], "argument --methods: expected registered learners taking alpha and lam, "
                                     "got an empty name"),
    (["--methods", "td0"], "argument --methods: td0 does not take lam, which this sweep varies"),
])
def test_repeated_or_unusable_values_are_refused_before_any_run(args, fragment, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main([*args, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1 and fragment in err[0], err
    assert not (tmp_path / "out").exists()
