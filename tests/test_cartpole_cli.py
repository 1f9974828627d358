"""``python -m experiments.cartpole``: bad input exits 2 with one line; a tiny run writes its outputs."""
import json

import numpy as np
import pytest

from experiments import cartpole


@pytest.fixture(autouse=True)
def _in_tmp_path(tmp_path, monkeypatch):
    """Run in tmp_path: a command line without --out checks (and makes) its default runs/cartpole/
    folder, which must not appear in the checkout."""
    monkeypatch.chdir(tmp_path)


@pytest.mark.parametrize("argv, fragment", [
    (["--features", "rbf"], "invalid choice: 'rbf'"),
    (["--order", "12"], "--order: order must be an integer in [1, 8]"),
    (["--features", "tiles", "--tiles", "20"], "--tilings/--tiles: tilings * (tiles + 1)^4 must be at most"),
    (["--samples", "0"], "argument --samples: expected an integer >= 1, got 0"),
    (["--samples", "-3"], "argument --samples: expected an integer >= 1, got -3"),
    (["--samples", "1"], "--samples must be at least 2"),
    (["--transitions", "0"], "argument --transitions: expected an integer >= 1"),
    (["--rollouts", "0"], "argument --rollouts: expected an integer >= 1"),
    (["--gamma", "1.0"], "--gamma must be in [0, 1)"),
    (["--vbeta-every", "150"], "--vbeta-every must be a multiple of --eval-every"),
    (["--alpha-td", "-1"], "argument --alpha-td: expected a number >= 0"),
    (["--lam", "1.5"], "argument --lam: expected a number in [0, 1]"),
    (["--mc-tail", "inf"], "argument --mc-tail: expected a finite number, got 'inf'"),
    (["--mc-tail", "1e300"], "--mc-tail must be in (0, 0.1]"),
    (["--mc-tail", "0"], "--mc-tail must be in (0, 0.1]"),
    (["--gamma", "nan"], "argument --gamma: expected a finite number, got 'nan'"),
    (["--alpha-beta", "inf"], "argument --alpha-beta: expected a finite number"),
    (["--step-rule", "max"], "invalid choice: 'max'"),
    (["--transitions", "200", "--eval-every", "500"], "--eval-every must be at most --transitions (200), got 500"),
    (["--transitions", "200", "--eval-every", "100", "--vbeta-every", "300"],
     "--vbeta-every must be at most --transitions (200), got 300"),
    (["--search", "--alpha-td", "0.01"], "--alpha-td does not apply with --search"),
    (["--alpha-lambda", "0.01"], "--alpha-lambda does not apply with --search"),
    (["--lam", "0.5"], "--lam does not apply with --search"),
    (["--alpha-rvf", "0.01"], "--alpha-rvf does not apply with --search"),
    (["--alpha-beta", "0.01"], "--alpha-beta does not apply with --search"),
])
def test_bad_arguments_exit_2_with_a_one_line_message(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        cartpole.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]
    assert err[0].startswith("python -m experiments.cartpole: error:")


def test_fixed_step_sizes_apply_with_no_search_and_default_when_not_given():
    a = cartpole.parse_args(["--no-search", "--alpha-td", "0.01", "--transitions", "200"])
    assert cartpole.method_hyper(a) == {"td0": {"alpha": 0.01}, "td_lambda": {"alpha": 0.0005, "lam": 0.9},
                                        "true_online_td_lambda": {"alpha": 0.0005, "lam": 0.9},
                                        "rtd": {"alpha": 0.005, "alpha_beta": 0.005}}
    # the default intervals stay valid on a short run: the last transition is always evaluated
    assert (a.eval_every, a.vbeta_every) == (100, 500)


def test_an_output_folder_that_is_a_file_exits_2_before_any_work(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    with pytest.raises(SystemExit) as exc:
        cartpole.main(["--out", str(f / "run")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "is not a writable folder" in err[0] and "[cartpole]" not in err[0]


def test_help_exits_0(capsys):
    with pytest.raises(SystemExit) as exc:
        cartpole.main(["--help"])
    assert exc.value.code == 0
    assert "--search" in capsys.readouterr().out


def test_a_tiny_run_writes_results_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    code = cartpole.main(["--out", str(out), "--samples", "3", "--transitions", "300", "--gt-states", "40",
                          "--rollouts", "20", "--eval-every", "50", "--vbeta-every", "100", "--features", "fourier",
                          "--order", "2"])
    assert code == 0
    cap = capsys.readouterr()
    assert f"wrote {out / 'results.json'} and {out / 'cartpole.png'}" in cap.out
    assert "[cartpole]" in cap.err
    assert "ground truth rollouts: 800/800 (100%), elapsed" in cap.err and "ETA" in cap.err
    assert "RTD vs TD(0): " in cap.err
    r = json.loads((out / "results.json").read_text())
    assert r["transitions"] == list(range(0, 301, 50))
    assert set(r["methods"]) == {"td0", "td_lambda", "true_online_td_lambda", "rtd"}
    for m in r["methods"].values():
        assert len(m["rmsve_mean"]) == len(m["rmsve_stderr"]) == 7
        assert len(m["final_per_sample"]) == 3
    assert r["methods"]["rtd"]["vbeta"]["transitions"] == [0, 100, 200, 300]
    # Before any update every method predicts 0: the RMSVE is the RMS of the ground-truth values.
    v0 = [m["rmsve_mean"][0] for m in r["methods"].values()]
    np.testing.assert_allclose(v0, v0[0])
    assert r["ground_truth"]["n_states"] == 40 and r["ground_truth"]["rollouts"] == 20
    assert r["config"]["features"]["n_features"] == 81
    assert "paper_ordering_holds" in r["comparison"]
    # The default searches the paper's grids; Fourier rates are scaled by 32 / the mean squared norm.
    assert r["config"]["search"] and r["config"]["step_rule"] == "norm"
    assert len(r["search"]["table"]["rtd"]) == 6 * 4 and len(r["search"]["table"]["td_lambda"]) == 6 * 4
    assert r["config"]["step_scale"] == pytest.approx(32.0 / r["config"]["mean_squared_feature_norm"])
    assert 1.0 < r["config"]["mean_squared_feature_norm"] < 81.0
    best = r["search"]["best"]["td0"]["alpha"]
    assert r["methods"]["td0"]["effective_step_sizes"]["alpha"] == pytest.approx(best * r["config"]["step_scale"])
    for v in r["summary"].values():
        assert v["rmsve_mean"] == round(v["rmsve_mean"], 4)
    assert (out / "cartpole.png").stat().st_size > 10_000
    assert not list(out.glob(".*.tmp"))


@pytest.mark.bitwise
def test_the_same_seed_gives_identical_results(tmp_path):
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    argv = ["--samples", "2", "--transitions", "100", "--gt-states", "20", "--rollouts", "10", "--eval-every", "50",
            "--vbeta-every", "50", "--features", "fourier", "--order", "1", "--search-samples", "2"]
    a, b = cartpole.run(cartpole.parse_args(argv)), cartpole.run(cartpole.parse_args(argv))
    for m in a["methods"]:
        assert a["methods"][m]["rmsve_mean"] == b["methods"][m]["rmsve_mean"]
    assert a["ground_truth"]["value_mean"] == b["ground_truth"]["value_mean"]


def _fake_out(finals, diverged=None):
    return {m: {"final_per_sample": list(v), "diverged_samples": (diverged or {}).get(m, [])}
            for m, v in finals.items()}


def test_the_paper_ordering_verdict_follows_its_stated_criteria():
    base = np.linspace(1.30, 1.40, 10)
    noise = np.random.default_rng(0).normal(0.0, 0.002, (4, 10))   # paired differences that are not constant
    jitter = noise[0]
    paper = _fake_out({"td0": base + 0.02 + jitter, "td_lambda": base, "true_online_td_lambda": base,
                       "rtd": base + np.r_[0.001, -0.001] .repeat(5)})
    c = cartpole.compare(paper)
    assert c["paper_ordering_holds"] and c["samples_used"] == 10
    assert c["td_lambda_minus_td0"]["mean"] == round(-0.02 - jitter.mean(), 6)           # reported to 6 decimals
    worse = _fake_out({"td0": base, "td_lambda": base - 0.1 + noise[1], "true_online_td_lambda": base - 0.1 + noise[2],
                       "rtd": base + 0.5 + noise[3]})
    c = cartpole.compare(worse)
    assert c["td_lambda_better_than_td0"] and not c["rvf_better_than_td0"] and not c["paper_ordering_holds"]
    # A diverged sample is left out of every paired difference; a huge spread is not "about equal".
    noisy = _fake_out({"td0": base + 0.02 + jitter, "td_lambda": base, "true_online_td_lambda": base,
                       "rtd": base + np.r_[5.0, -5.0].repeat(5)}, diverged={"rtd": [0]})
    c = cartpole.compare(noisy)
    assert c["samples_used"] == 9 and not c["rvf_about_equal_td_lambda"]


def test_finite_blow_ups_are_marked_diverged_and_the_figure_survives_them(tmp_path, capsys):
    # TD(0) at alpha 1000 overflows; RTD's beta rate 1e300 blows up without ever leaving the floats.
    out = tmp_path / "run"
    code = cartpole.main(["--out", str(out), "--samples", "2", "--transitions", "500", "--gt-states", "30",
                          "--rollouts", "10", "--eval-every", "50", "--vbeta-every", "100", "--features", "fourier",
                          "--order", "3", "--step-rule", "raw", "--no-search", "--alpha-td", "1000",
                          "--alpha-beta", "1e300"])
    assert code == 0
    r = json.loads((out / "results.json").read_text())
    assert r["methods"]["td0"]["diverged_samples"] == [0, 1]
    assert r["methods"]["rtd"]["diverged_samples"] == [0, 1]
    assert r["methods"]["td_lambda"]["diverged_samples"] == []
    assert r["summary"]["td0"]["rmsve_mean"] is None and r["summary"]["td0"]["diverged_samples"] == 2
    assert r["comparison"]["samples_used"] == 0
    assert "not enough samples" in r["comparison"]["verdicts"][2]
    assert (out / "cartpole.png").stat().st_size > 10_000


def test_verdicts_read_better_worse_or_no_clear_difference():
    from rvf_tabular.linear.policy_eval import paired_comparison, verdict
    x = np.array([1.0, 1.1, 0.9, 1.0])
    assert verdict("RVF", "TD(0)", paired_comparison(x - 0.016, x + np.r_[0, .001, -.001, 0], np.ones(4, bool))) \
        == "RVF vs TD(0): -0.016 +- 0.000, better"
    assert verdict("A", "B", {"mean": 0.01, "stderr": 0.004, "samples": 9}) == "A vs B: +0.010 +- 0.004, worse"
    assert verdict("A", "B", {"mean": -0.01, "stderr": 0.006, "samples": 9}).endswith("no clear difference")


def test_a_spec_that_fixes_the_bootstrap_is_recorded_with_the_bootstrap_it_ran_with(tmp_path):
    out = tmp_path / "run"
    code = cartpole.main(["--out", str(out), "--samples", "2", "--transitions", "100", "--gt-states", "20",
                          "--rollouts", "10", "--eval-every", "50", "--vbeta-every", "50", "--features", "fourier",
                          "--order", "1", "--no-search", "--methods", "rtd,rtd:bootstrap=vbeta",
                          "--rtd-bootstrap", "v"])
    assert code == 0
    r = json.loads((out / "results.json").read_text())
    assert r["methods"]["rtd"]["bootstrap"] == "v"
    assert r["methods"]["rtd:bootstrap=vbeta"]["bootstrap"] == "vbeta"
