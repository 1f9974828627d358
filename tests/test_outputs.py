"""Outputs a researcher can rely on: the ``--out`` check before any computation, the one results.json
header, per-seed curves, strict JSON (no NaN/Infinity) in files and on stdout, and one-line errors
that name their argument. Every configuration is tiny."""
from __future__ import annotations

import importlib
import json

import numpy as np
import pytest

from rvf_tabular.toolkit.output import run_header

HEADER = list(run_header("x", [], 0))

# module -> (tiny arguments, the function that does the work: it must not run on a bad --out)
CLIS = {
    "experiments.ychain": (["--seeds", "2", "--episodes", "3"], "run"),
    "experiments.random_walk": (["--runs", "2", "--alphas", "2", "--episodes", "1", "--lambdas", "0.5"], "sweep"),
    "experiments.ptd_figure": (["--tasks", "ychain", "--lengths", "2", "--methods", "td_lambda", "--seeds", "1",
                                "--search-seeds", "1"], "run_jobs"),
    "experiments.suite": (["--tasks", "ychain:2", "--methods", "td0", "--seeds", "1", "--search-seeds", "1"], "run_jobs"),
    "theory.verify": (["--instances", "2", "--search-iters", "1", "--search-population", "2", "--rtd-steps", "5"], "run"),
    "theory.verify_peers": (["--instances", "2", "--iters", "1", "--population", "2", "--simulate-episodes", "0"], "run"),
}


def strict_loads(text: str):
    def refuse(token):
        raise AssertionError(f"bare {token} in JSON")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("module", list(CLIS))
@pytest.mark.parametrize("kind", ["existing file", "folder under a file"])
def test_a_bad_out_is_one_line_naming_out_before_any_computation(module, kind, tmp_path, monkeypatch, capsys):
    mod = importlib.import_module(module)
    args, work = CLIS[module]

    def must_not_run(*a, **k):
        raise AssertionError(f"{module}.{work} ran although --out is unusable")
    monkeypatch.setattr(mod, work, must_not_run)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    out = blocker if kind == "existing file" else blocker / "sub"
    with pytest.raises(SystemExit) as exc:
        mod.main(args + ["--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and str(out) in err[0], err


def test_the_header_records_the_machine_cpu_simd_and_blas():
    from rvf_tabular.toolkit.output import machine_info

    m = run_header("x", [], 0)["machine"]
    assert HEADER[-1] == "machine" and json.loads(json.dumps(m)) == m
    assert set(m) >= {"cpu", "cpu_id", "arch", "libc", "python", "platform", "simd", "blas"}
    assert set(m["simd"]) == {"baseline", "dispatched", "cpu_features"}
    assert set(m["blas"]) == {"library", "version", "core", "threading_layer", "threads"}
    import platform
    assert m["python"] == platform.python_version() and m["arch"] == platform.machine()
    if np.lib.NumpyVersion(np.__version__) >= "2.0.0":          # NumPy 2 has the run-time SIMD record
        assert m["simd"]["baseline"] and isinstance(m["simd"]["dispatched"], list)
        assert set(m["simd"]["dispatched"]) <= set(m["simd"]["cpu_features"])
    assert machine_info() == machine_info() and machine_info() is not machine_info()


def test_machine_info_never_fails_an_unknown_is_none(monkeypatch):
    from rvf_tabular.toolkit import output

    def broken(*a, **k):
        raise RuntimeError("not here")
    output._static_machine_info.cache_clear()
    for name in ("_cpu", "_numpy_simd", "_numpy_blas_build", "_threadpool_blas", "_openblas_call", "_blas_threads"):
        monkeypatch.setattr(output, name, broken)
    try:
        m = output.machine_info()
    finally:
        output._static_machine_info.cache_clear()
    assert m["cpu"] is None and m["simd"]["baseline"] is None and m["blas"]["core"] is None
    assert m["blas"]["threads"] is None and m["python"]


def test_the_machine_record_is_not_part_of_the_regression_comparison():
    from tests.test_regression_guard import numbers

    assert numbers({"machine": {"cpu_count": 2, "blas": {"threads": 1}}, "seed": 0}) == {"/seed": 0}


def test_ychain_results_start_with_the_header_and_keep_every_seed(tmp_path):
    from experiments import ychain

    assert ychain.main(["--seeds", "3", "--episodes", "4", "--methods", "td0,rtd", "--out", str(tmp_path)]) == 0
    res = strict_loads((tmp_path / "results.json").read_text())
    assert list(res)[: len(HEADER)] == HEADER
    assert res["command"] == f"python -m experiments.ychain --seeds 3 --episodes 4 --methods td0,rtd --out {tmp_path}"
    assert res["seed"] == 0 and res["versions"]["numpy"] == np.__version__
    for key in ("td0", "rtd"):
        per_seed = np.array(res["methods"][key]["per_seed"])
        assert per_seed.shape == (3, 5)
        np.testing.assert_allclose(res["methods"][key]["mean"], per_seed.mean(0), rtol=1e-13)
        np.testing.assert_allclose(res["methods"][key]["stderr"], per_seed.std(0, ddof=1) / np.sqrt(3), rtol=1e-12)
    assert (tmp_path / "ychain.png").stat().st_size > 0


@pytest.mark.parametrize("module", ["experiments.random_walk", "theory.verify", "experiments.suite"])
def test_results_json_starts_with_the_run_header(module, tmp_path):
    mod = importlib.import_module(module)
    args = CLIS[module][0] + ["--out", str(tmp_path)]
    assert mod.main(args) == 0
    res = strict_loads((tmp_path / "results.json").read_text())
    assert list(res)[: len(HEADER)] == HEADER
    assert res["command"] == " ".join([f"python -m {module}", *args])


def test_verify_json_on_stdout_is_strict_and_the_text_says_undefined(tmp_path, capsys):
    from theory import verify

    # beta in [0.5, 1] with C = 0.99: every operator has never-updated states, so the modulus is undefined
    args = ["--C", "0.99", "--beta-low", "0.5", "--instances", "3", "--search-iters", "1",
            "--search-population", "2", "--rtd-steps", "5", "--out", str(tmp_path)]
    assert verify.main(args + ["--json"]) == 0
    res = strict_loads(capsys.readouterr().out)
    assert res["max_modulus"] is None and res["adversarial"]["modulus"]["modulus"] is None
    assert res["instances_with_never_updated_states"] == 3
    strict_loads((tmp_path / "results.json").read_text())
    strict_loads((tmp_path / "worst_counterexample.json").read_text())
    assert verify.main(args) == 0
    text = capsys.readouterr().out
    assert "nan" not in text.lower().replace("nans", "") and "adversarial undefined" in text


def test_select_c_json_is_strict(capsys):
    from theory import select_c

    assert select_c.main(["--gamma", "0.5", "--D", "0.8", "--json"]) == 0
    assert strict_loads(capsys.readouterr().out)["paper_example_c"] == 0.33


@pytest.mark.parametrize("argv, named", [
    (["--instances", "10**30"], "--instances"),
    (["--instances", str(10 ** 30)], "--instances"),
    (["--states", "100000"], "--states"),
    (["--rtd-steps", "0"], "--rtd-steps"),
])
def test_verify_size_errors_name_the_argument(argv, named, capsys):
    from theory import verify

    with pytest.raises(SystemExit) as exc:
        verify.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and named in err[0], err


def test_replay_with_a_non_numeric_beta_names_replay_and_beta(tmp_path, capsys):
    from theory import verify

    rec = dict(P=[[0.5, 0.5], [0.5, 0.5]], r=[1.0, 1.0], beta=["abc", 1.0], gamma=0.5, D=0.8, C=0.9)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(rec))
    with pytest.raises(SystemExit) as exc:
        verify.main(["--replay", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "--replay" in err[0] and "beta" in err[0], err


def test_suite_scheduler_that_is_not_an_address_names_the_argument(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    from experiments import suite

    with pytest.raises(SystemExit) as exc:
        suite.main(["--scheduler", "notaurl", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "--scheduler" in err[0] and "'notaurl'" in err[0], err


def _pins(path) -> dict:
    """{package: version} of a pip constraints file's ``name==version`` lines (comments left out)."""
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, sep, version = line.partition("==")
            assert sep and name.strip() and version.strip(), f"not a name==version pin: {line!r}"
            pins[name.strip().lower()] = version.strip()
    return pins


def test_the_results_constraints_pin_every_package_the_committed_headers_record():
    # every committed results header (the MuJoCo run summaries and the docs' results files) must be
    # reproducible from one constraints file: some file under constraints/ pins exactly every
    # package version it records
    import glob
    import re
    from pathlib import Path

    from rvf_tabular import __version__

    root = Path(__file__).resolve().parent.parent
    files = {p.name: _pins(p) for p in sorted((root / "constraints").glob("*.txt"))}
    assert "results.txt" in files
    for name, pins in files.items():
        assert {"numpy", "scipy", "gymnasium", "mujoco", "matplotlib"} <= set(pins), name
    runs = sorted(glob.glob(str(root / "docs" / "mujoco" / "runs" / "*" / "results.json")))
    others = sorted(glob.glob(str(root / "docs" / "*.json")))
    assert len(runs) >= 100
    project = re.search(r'^name = "([^"]+)"', (root / "pyproject.toml").read_text(), re.M).group(1)
    used, checked = set(), 0
    for path in runs + others:
        d = json.load(open(path))
        versions = dict((d.get("versions") or {}) if isinstance(d, dict) else {})
        if not versions:
            continue
        if project in versions:
            assert versions.pop(project) == __version__, path     # the project itself, from the checkout
        match = [n for n, pins in files.items() if all(pins.get(k.lower()) == v for k, v in versions.items())]
        assert match, (path, versions)
        used.update(match)
        checked += 1
    assert checked > len(runs) and used == set(files), (checked, used)   # no constraints file is unused
