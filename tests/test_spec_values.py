"""Every experiment that takes --methods checks a spec's values when it parses them: one stderr line
naming the setting and what it allows (or why the learner cannot run there), exit status 2, no
traceback, before anything runs or is written."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: spec -> the setting its one line must name
SPECS = {"rtd:lam=abc": "lam must be a number in [0, 1], got 'abc'", "rtd:lam=2": "lam must be a number in [0, 1], got 2",
         "rtd:lam=nan": "lam must be a number in [0, 1], got nan", "etd:interest=bogus": "interest must be",
         "rtd:bootstrap=q": "bootstrap must be one of 'vbeta', 'v', got 'q'",
         "rtd:grad=exact:view=online": "view must be 'offline' with grad='exact'",
         "ptd:beta=2": "beta must be a number or per-state array in [0, 1]", "ptd:alpha=-1": "alpha must be a number >= 0",
         "gru:hidden=2.5": "hidden must be an integer in [1, 10000], got 2.5",
         "lstd_lambda:lam=1e400": "lam must be a number or per-state array in [0, 1]",
         "rtd:view=sideways": "view must be none or one of 'online', 'offline', got 'sideways'"}
#: the experiments that take --methods (random_walk's is a list; the CartPole ones take step learners
#: without per-state settings; the random walk learners that take alpha and lam)
EXPERIMENTS = ["ychain", "random_walk", "cartpole", "cartpole_po", "suite", "ptd_figure"]
CANNOT = {"cartpole": ("etd", "ptd", "gru", "lstd_lambda"), "cartpole_po": ("etd", "ptd", "gru", "lstd_lambda"),
          "random_walk": ("ptd", "lstd_lambda")}


@pytest.mark.parametrize("module", EXPERIMENTS)
@pytest.mark.parametrize("spec", list(SPECS))
def test_a_bad_spec_value_is_one_line_and_exit_2(module, spec, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", f"experiments.{module}", "--methods", spec, "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert lines[0].startswith(f"python -m experiments.{module}: error: argument --methods: "), lines[0]
    name = spec.split(":")[0]
    if name in CANNOT.get(module, ()):
        assert (f"'{name}' cannot run on this experiment's data" in lines[0]
                or (f"{name} does not take " in lines[0] and "which this sweep varies" in lines[0])), lines[0]
    else:
        assert f"method {spec}: {SPECS[spec]}" in lines[0], lines[0]
    assert proc.stdout == "" and not out.exists()
