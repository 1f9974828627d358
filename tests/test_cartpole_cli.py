"""``python -m experiments.cartpole``: bad input exits 2 with one line; a tiny run writes its outputs."""
import json

import numpy as np
import pytest

from experiments import cartpole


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
])
def test_bad_arguments_exit_2_with_a_one_line_message(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        cartpole.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]
    assert err[0].startswith("python -m experiments.cartpole: error:")


def test_help_exits_0(capsys):
    with pytest.raises(SystemExit) as exc:
        cartpole.main(["--help"])
    assert exc.value.code == 0
    assert "--search" in capsys.readouterr().out


def test_a_tiny_run_writes_results_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    code = cartpole.main(["--out", str(out), "--samples", "3", "--transitions", "300", "--gt-states", "40",
                          "--rollouts", "20", "--eval-every", "50", "--vbeta-every", "100", "--order", "2"])
    assert code == 0
    cap = capsys.readouterr()
    assert f"wrote {out / 'results.json'} and {out / 'cartpole.png'}" in cap.out
    assert "[cartpole]" in cap.err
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
    assert (out / "cartpole.png").stat().st_size > 10_000
    assert not list(out.glob(".*.tmp"))


def test_the_same_seed_gives_identical_results(tmp_path):
    argv = ["--samples", "2", "--transitions", "100", "--gt-states", "20", "--rollouts", "10", "--eval-every", "50",
            "--vbeta-every", "50", "--order", "1"]
    a, b = cartpole.run(cartpole.parse_args(argv)), cartpole.run(cartpole.parse_args(argv))
    for m in a["methods"]:
        assert a["methods"][m]["rmsve_mean"] == b["methods"][m]["rmsve_mean"]
    assert a["ground_truth"]["value_mean"] == b["ground_truth"]["value_mean"]


def _fake_out(finals, diverged=None):
    return {m: {"final_per_sample": list(v), "diverged_samples": (diverged or {}).get(m, [])}
            for m, v in finals.items()}


def test_the_paper_ordering_verdict_follows_its_stated_criteria():
    base = np.linspace(1.30, 1.40, 10)
    paper = _fake_out({"td0": base + 0.02, "td_lambda": base, "true_online_td_lambda": base,
                       "rtd": base + np.r_[0.001, -0.001] .repeat(5)})
    c = cartpole.compare(paper)
    assert c["paper_ordering_holds"] and c["samples_used"] == 10
    np.testing.assert_allclose(c["td_lambda_minus_td0"]["mean"], -0.02)
    worse = _fake_out({"td0": base, "td_lambda": base - 0.1, "true_online_td_lambda": base - 0.1, "rtd": base + 0.5})
    c = cartpole.compare(worse)
    assert c["td_lambda_better_than_td0"] and not c["rvf_better_than_td0"] and not c["paper_ordering_holds"]
    # A diverged sample is left out of every paired difference; a huge spread is not "about equal".
    noisy = _fake_out({"td0": base + 0.02, "td_lambda": base, "true_online_td_lambda": base,
                       "rtd": base + np.r_[5.0, -5.0].repeat(5)}, diverged={"rtd": [0]})
    c = cartpole.compare(noisy)
    assert c["samples_used"] == 9 and not c["rvf_about_equal_td_lambda"]
