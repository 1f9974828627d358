"""Regression guard: the experiments' results.json are numerically unchanged by refactoring.

Each experiment runs in-process at a fixed configuration and every number of its results.json
(except timings) is compared with the reference in ``tests/data/regression/``, recorded before the
learner registry and the RVF core were introduced. Configurations: ``experiments.ychain`` and
``theory.verify`` at their defaults; ``experiments.random_walk`` at 10 runs and 6 alphas (the default,
100 runs x 21 alphas, takes about a minute); ``experiments.cartpole`` at a small configuration with
every option given explicitly, so that changes of its defaults do not touch the guard.

Method keys renamed on purpose (one name per method everywhere) are mapped by ``RENAMED``.
Deliberate changes after the refactor, each regenerated with the command below: ``random_walk``
counts runs beyond ten times the largest return as diverged (before, only non-finite ones);
``cartpole`` rounds its summary numbers to 4 digits (its curves are unchanged); ``random_walk``
reports the standard error of a point with fewer than two runs left as null (it was 0).
Regenerate a reference only for a deliberate change of results: ``python -m tests.test_regression_guard``.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data" / "regression"
TIMING_KEYS = {"runtime_s", "wall_time_s", "elapsed_seconds", "seconds", "seconds_total"}
MACHINE_KEYS = {"machine"}    # the header's record of where a run was made (CPU count, BLAS threads): not a result

CARTPOLE_ARGS = ["--seed", "0", "--samples", "3", "--transitions", "400", "--gamma", "0.95",
                 "--features", "fourier", "--order", "3", "--gt-states", "12", "--rollouts", "12",
                 "--mc-tail", "1e-4", "--window", "32", "--eval-every", "100", "--vbeta-every", "200",
                 "--alpha-td", "0.005", "--alpha-lambda", "0.0005", "--lam", "0.9", "--alpha-rvf", "0.005",
                 "--alpha-beta", "0.005", "--rtd-bootstrap", "v", "--no-search", "--step-rule", "raw"]

CASES = {
    "ychain": ("experiments.ychain", ["--no-plot"]),
    "random_walk": ("experiments.random_walk", ["--runs", "10", "--alphas", "6"]),
    "theory_verify": ("theory.verify", []),
    "cartpole": ("experiments.cartpole", CARTPOLE_ARGS),
}
# experiment -> {old path prefix: new path prefix}, for keys renamed deliberately.
RENAMED = {"ychain": {"/methods/rtd0": "/methods/rtd", "/methods/ortd0": "/methods/ortd",
                      "/config/hyper/rtd0": "/config/hyper/rtd", "/config/hyper/ortd0": "/config/hyper/ortd"}}


def run_case(name: str, out: Path) -> dict:
    """Run experiment ``name`` in-process into ``out``; return its results.json."""
    import importlib
    module, argv = CASES[name]
    mod = importlib.import_module(module)
    assert mod.main(list(argv) + ["--out", str(out)]) == 0
    return json.loads((out / "results.json").read_text())


def numbers(obj, path=""):
    """``{path: number}`` for every number / boolean leaf of a JSON document, timings and the header's
    machine record left out."""
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k not in TIMING_KEYS and not (path == "" and k in MACHINE_KEYS):
                out.update(numbers(v, f"{path}/{k}"))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(numbers(v, f"{path}[{i}]"))
    elif isinstance(obj, (bool, int, float)) or obj is None:
        out[path] = obj
    return out


def renamed(path: str, name: str) -> str:
    for old, new in RENAMED.get(name, {}).items():
        if path == old or path.startswith(old + "/") or path.startswith(old + "["):
            return new + path[len(old):]
    return path


@pytest.mark.parametrize("name", list(CASES))
def test_results_json_numbers_match_the_reference(name, tmp_path, capsys):
    ref = {renamed(p, name): v for p, v in numbers(json.loads((DATA / f"{name}.json").read_text())).items()}
    new = numbers(run_case(name, tmp_path / name))
    missing = sorted(set(ref) - set(new))
    assert not missing, f"{len(missing)} reference numbers missing, e.g. {missing[:5]}"
    diff = [(p, ref[p], new[p]) for p in ref
            if not (ref[p] == new[p] or (isinstance(ref[p], float) and isinstance(new[p], float)
                                         and math.isclose(ref[p], new[p], rel_tol=1e-12, abs_tol=1e-14)))]
    assert not diff, f"{len(diff)} numbers changed, e.g. {diff[:5]}"


if __name__ == "__main__":  # regenerate the references (only for a deliberate change of results)
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        for case in (sys.argv[1:] or CASES):
            (DATA / f"{case}.json").write_text(json.dumps(run_case(case, Path(tmp) / case), indent=1) + "\n")
            print("wrote", DATA / f"{case}.json")
