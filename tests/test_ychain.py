"""python -m experiments.ychain: outputs, the qualitative result, errors, divergence, search."""
import json

import numpy as np
import pytest

from experiments import ychain
from rvf_tabular.processes.envs import Y_CHAIN_ORTD_BETA


def _run(tmp_path, *argv):
    assert ychain.main(["--out", str(tmp_path), *argv]) == 0
    return json.loads((tmp_path / "results.json").read_text())


def test_help_exits_zero(capsys):
    with pytest.raises(SystemExit) as info:
        ychain.main(["--help"])
    assert info.value.code == 0 and "--rtd-alpha-beta" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    ["--methods", "td0,foo"], ["--seeds", "0"], ["--episodes", "x"], ["--rtd-alpha", "-1"],
    ["--gru-lam", "1.5"], ["--rtd-grad", "exact", "--rtd-view", "online"], ["--seed", "-3"],
])
def test_bad_arguments_exit_with_status_2_and_a_one_line_message(argv, capsys, tmp_path):
    with pytest.raises(SystemExit) as info:
        ychain.main(["--out", str(tmp_path), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2
    assert err[-1].startswith("python -m experiments.ychain: error:") and "Traceback" not in "".join(err)
    assert not (tmp_path / "results.json").exists()


@pytest.mark.parametrize("methods, fragment", [
    ("td0,,rtd", "argument --methods: expected methods separated by single commas, got an empty "
                 "name in 'td0,,rtd'"),
    ("td0,td0", "argument --methods: 'td0' is listed more than once"),
    ("rtd,rtd0", "argument --methods: 'rtd' is listed more than once"),       # rtd0 is rtd's earlier name
    ("", "argument --methods: expected methods separated by single commas, got an empty name"),
])
def test_an_empty_or_repeated_method_is_refused_in_one_line_naming_methods(methods, fragment, capsys, tmp_path):
    with pytest.raises(SystemExit) as info:
        ychain.main(["--out", str(tmp_path), "--methods", methods])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1 and fragment in err[0], err
    assert not (tmp_path / "results.json").exists()


@pytest.mark.bitwise
def test_small_run_writes_results_json_and_the_figure(tmp_path, capsys):
    """The fixed ORTD beta (0s and 1s) is stored and averaged over seeds: exact on any machine."""
    res = _run(tmp_path, "--seeds", "3", "--episodes", "30")
    assert f"wrote {tmp_path / 'results.json'}" in capsys.readouterr().out
    assert (tmp_path / "ychain.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(res["methods"]) == {"td0", "td_lambda", "gru", "rtd", "ortd"}
    assert res["episodes"] == list(range(31)) and res["rvf_version"] and res["config"]["seeds"] == 3
    for key, m in res["methods"].items():
        assert len(m["mean"]) == 31 and len(m["stderr"]) == 31 and m["n_seeds_used"] == 3, key
        assert m["diverged"] == {"seeds": [], "episodes": []} and m["target"]
    # V of the shared observation stays within [-0.9, 0.9] (a mix of the two branches' targets), where
    # the mean of |V - 0.9| and |V + 0.9| is exactly 0.9
    np.testing.assert_allclose(res["methods"]["td0"]["mean"], 0.9, rtol=0, atol=1e-12)
    beta = res["methods"]["rtd"]["final_beta"]
    assert len(beta["mean"]) == 8 and beta["aliased_observation"] == 4 and beta["observations"][4] == "T1/B1"
    np.testing.assert_array_equal(res["methods"]["ortd"]["final_beta"]["mean"], Y_CHAIN_ORTD_BETA)


@pytest.mark.bitwise
def test_same_seed_gives_bit_identical_curves(tmp_path):
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    a = _run(tmp_path / "a", "--seeds", "2", "--episodes", "12", "--no-plot")
    b = _run(tmp_path / "b", "--seeds", "2", "--episodes", "12", "--no-plot")
    for key in a["methods"]:
        assert a["methods"][key]["mean"] == b["methods"][key]["mean"]
    c = _run(tmp_path / "c", "--seeds", "2", "--episodes", "12", "--no-plot", "--seed", "1")
    assert c["methods"]["rtd"]["mean"] != a["methods"]["rtd"]["mean"]


@pytest.mark.parametrize("alpha", ["1e100", "1e300"])
def test_diverging_method_is_reported_and_the_others_are_still_written(alpha, tmp_path, capsys):
    """An absurd step size is not refused (no bound above is right for every learner and process): the
    run goes, the method that diverged on every seed is named on stderr, and the exit status is 1."""
    assert ychain.main(["--out", str(tmp_path), "--seeds", "2", "--episodes", "20", "--td0-alpha", alpha,
                        "--methods", "td0,rtd0"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("python -m experiments.ychain: error: td0 (") and "diverged on every seed (2)" in err[-1]
    assert f"alpha={float(alpha):g}" in err[-1] and "try a smaller step size" in err[-1]
    res = json.loads((tmp_path / "results.json").read_text())
    td0 = res["methods"]["td0"]
    assert td0["diverged"]["seeds"] == [0, 1] and all(e >= 0 for e in td0["diverged"]["episodes"])
    assert td0["mean"] is None and td0["n_seeds_used"] == 0
    assert len(res["methods"]["rtd"]["mean"]) == 21
    assert (tmp_path / "ychain.png").exists()


def test_paper_hyperparameters_give_the_papers_ordering(tmp_path):
    """The qualitative claim at episode 150 (5 seeds): O-RTD < RTD(0) < GRU < TD(0) = TD(lambda), and beta
    on the aliased observation is learned towards 0."""
    res = _run(tmp_path, "--seeds", "5", "--episodes", "150", "--no-plot")
    at = {k: m["mean"][150] for k, m in res["methods"].items()}
    assert at["ortd"] < at["rtd"] < at["gru"] < at["td0"] == at["td_lambda"]
    assert res["methods"]["rtd"]["final_beta"]["mean"][4] < 0.2


def test_search_ranks_configs_and_reproduces_the_default_run(tmp_path, capsys):
    res = _run(tmp_path, "--seeds", "2", "--episodes", "8", "--no-plot", "--search", "--methods", "td0,rtd,gru")
    out = capsys.readouterr().out
    assert "best rtd:" in out and "best gru:" in out
    s = res["search"]["methods"]
    assert s["rtd"]["n_configs"] == 6 * 4 * 4 and s["gru"]["n_configs"] == 6 * 6 * 4
    for key, cfg in [("rtd", dict(alpha=0.5, lam=0.9, alpha_beta=1.0)), ("gru", dict(hidden=10, alpha=0.5, lam=0.9))]:
        row = next(r for r in s[key]["all"] if r["config"] == cfg)
        assert row["score"] == pytest.approx(np.mean(res["methods"][key]["mean"][1:]), rel=1e-12, abs=1e-14)
        assert s[key]["best"]["score"] <= row["score"]
