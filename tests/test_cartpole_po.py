"""``python -m experiments.cartpole_po``: bad input exits 2 with one line; a tiny run writes table and figure."""
import json

import pytest

from experiments import cartpole_po


@pytest.fixture(autouse=True)
def _in_tmp_path(tmp_path, monkeypatch):
    """Run in tmp_path: a command line without --out checks (and makes) its default runs/cartpole_po/ folder,
    which must not appear in the checkout."""
    monkeypatch.chdir(tmp_path)


@pytest.mark.parametrize("argv, fragment", [
    (["--noises", "0"], "--noises must all be > 0 (the noise-free case is always run), got [0.0]"),
    (["--noises", "0.1,-1"], "--noises must all be > 0"),
    (["--noises", "nan"], "argument --noises: expected a finite number, got 'nan'"),
    (["--noises", "0.1,,0.3"], "argument --noises: expected items separated by single commas, got an empty item"),
    (["--noises", "0.1", "0.3"], "argument --noises: takes one comma-separated list (use commas, not spaces): "
                                 "--noises 0.1,0.3"),
    (["--noises=0.1", "0.3"], "argument --noises: takes one comma-separated list (use commas, not spaces)"),
    (["--beta-rates", "0", "0.01"], "argument --beta-rates: takes one comma-separated list (use commas, not "
                                    "spaces): --beta-rates 0,0.01"),
    (["--beta-rates", "0.01,-1"], "argument --beta-rates: expected a number >= 0, got '-1' (in '0.01,-1')"),
    (["--features", "tiles"], "invalid choice: 'tiles'"),
    (["--mc-tail", "1e300"], "--mc-tail must be in (0, 0.1]"),
    (["--samples", "1"], "--samples must be at least 2"),
    (["--noises", "1e300"], "--noises must all be at most 1 (the width of the normalised state"),
    (["--noises", "0.1,1.5"], "--noises must all be at most 1"),
    (["--noises", "0.1,0.1"], "--noises lists 0.1 more than once"),
])
def test_bad_arguments_exit_2_with_a_one_line_message(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        cartpole_po.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]
    assert err[0].startswith("python -m experiments.cartpole_po: error:")


def test_a_tiny_run_writes_results_table_and_figure(tmp_path, capsys):
    out = tmp_path / "po"
    code = cartpole_po.main(["--out", str(out), "--samples", "2", "--transitions", "200", "--gt-states", "30",
                             "--rollouts", "10", "--mlp-states", "200", "--mlp-rollouts", "5", "--mlp-steps", "100", "--window", "4",
                             "--noises", "0.3"])
    assert code == 0
    cap = capsys.readouterr()
    assert f"wrote {out / 'results.json'}, {out / 'table.md'} and {out / 'cartpole_po.png'}" in cap.out
    assert "case 3/3 (velocities hidden)" in cap.err and "ETA" in cap.err
    r = json.loads((out / "results.json").read_text())
    names = [c["observation"]["name"] for c in r["cases"]]
    assert names == ["full state", "noise sigma=0.3", "velocities hidden"]
    for c in r["cases"]:
        assert set(c["rmsve"]) == {"td0", "td_lambda", "true_online_td_lambda", "rtd", "rtd_vbeta"}
        assert set(c["best"]) == set(c["rmsve"])
        assert len(c["search_final_rmsve_mean"]["rtd"]) == 24 and len(c["search_final_rmsve_mean"]["td0"]) == 6
        d = c["paired_differences"]["rtd_vbeta_minus_td0"]
        assert d["samples"] == 2 and d["verdict"].startswith("RTD (V^beta) vs TD(0): ")
        assert c["features"]["kind"] == "mlp"
    table = (out / "table.md").read_text().splitlines()
    assert len(table) == 2 + 3 and table[2].startswith("| full state |")
    assert (out / "cartpole_po.png").stat().st_size > 10_000
    assert not list(out.glob(".*.tmp"))


def test_the_list_flags_take_commas(tmp_path):
    a = cartpole_po.parse_args(["--noises", "0.1, 0.3", "--beta-rates", "0,0.01", "--out", str(tmp_path / "po")])
    assert (a.noises, a.beta_rates) == ([0.1, 0.3], [0.0, 0.01])
    a = cartpole_po.parse_args(["--noises=0.2", "--out", str(tmp_path / "po")])
    assert a.noises == [0.2] and a.beta_rates == list(cartpole_po.CARTPOLE_GRID["alpha_beta"])
