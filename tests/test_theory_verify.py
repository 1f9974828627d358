"""theory.checks / theory.verify: the verifier detects violations, accepts valid cases, replays, CLI errors."""
import json
import subprocess
import sys

import numpy as np
import pytest

from theory import select_c as sc
from theory.checks import adversarial_search, evaluate_claims, find_c, sample_instances
from theory.verify import replay, run

GAMMA, D = 0.5, 0.8
CLAIMED = GAMMA + (1 - D)


def _cycle_instance(C, eps=1e-6):
    """Near-deterministic cycle 0 -> 1 -> 2 -> 0 with beta = (1, C, 1) and r(1) = R_min = 1, R_max = 1/D.

    Row 1 of M is gamma P(1,.) + (1 - C)(e_1 - H(1,.)) with H(1,.) ~ e_0 and P(1,.) ~ e_2, so its l1 norm
    tends to gamma + 2 (1 - C), and min over X of (T V)(1) tends to
    R_min + gamma V_min - (1 - C)(V_max - V_min): below V_min exactly when Theorem 1's condition fails.
    """
    cycle = np.roll(np.eye(3), 1, axis=1)
    P = (1 - eps) * cycle + eps / 3
    return P, np.array([1.0 / D, 1.0, 1.0 / D]), np.array([1.0, C, 1.0])


@pytest.mark.parametrize("C", [sc.c_min_printed(GAMMA, D), sc.PAPER_EXAMPLE_C])
def test_verifier_reports_a_constructed_violation(C):
    P, r, beta = _cycle_instance(C)
    cl = evaluate_claims(P[None], r[None], beta[None], GAMMA, D, C, np.random.default_rng(0), rtd_steps=200)
    assert cl["modulus"][0] == pytest.approx(GAMMA + 2 * (1 - C), abs=1e-4)
    assert cl["modulus"][0] > CLAIMED
    assert not cl["modulus_within_claim"][0]
    vmin, vmax = 1 / (2 - D - GAMMA), (1 / D) / (D - GAMMA)
    gap = (1 - C) * (vmax - vmin) - (1 - D) * vmin          # > 0: Theorem 1's condition fails
    assert gap > 0
    assert cl["map_margin"][0] == pytest.approx(-gap / (vmax - vmin), abs=1e-4)
    assert not cl["maps_X"][0]


def test_mapping_threshold_is_the_worst_case_closed_form():
    c = sc.c_min_worst_case(GAMMA, D)
    for C, holds in ((c - 0.01, False), (c + 0.01, True)):
        P, r, beta = _cycle_instance(C)
        cl = evaluate_claims(P[None], r[None], beta[None], GAMMA, D, C, np.random.default_rng(0), rtd_steps=10)
        assert bool(cl["maps_X"][0]) is holds


def test_verifier_accepts_when_c_is_at_least_one_plus_d_over_two():
    C = sc.c_min_modulus(GAMMA, D)
    inst = sample_instances(np.random.default_rng(3), 40, 4, D, C)
    cl = evaluate_claims(inst["P"], inst["r"], inst["beta"], GAMMA, D, C, np.random.default_rng(4),
                         rtd_steps=3000)
    assert cl["modulus_within_claim"].all() and cl["maps_X"].all() and cl["fixed_point_iteration"].all()
    adv = adversarial_search(GAMMA, D, C, 4, np.random.default_rng(5), C, population=16, iters=80)
    assert adv["score"] <= CLAIMED + 1e-9
    assert adv["score"] > CLAIMED - 0.02                    # and the search does push up to the bound


def test_adversarial_search_reaches_the_derived_sup_below_the_threshold():
    C = sc.c_min_printed(GAMMA, D)
    adv = adversarial_search(GAMMA, D, C, 4, np.random.default_rng(6), C, population=16, iters=120)
    assert GAMMA + 2 * (1 - C) - 0.01 <= adv["score"] <= GAMMA + 2 * (1 - C) + 1e-12


@pytest.mark.parametrize("gamma,d", [(0.5, 0.8), (0.3, 0.6)])
def test_find_c_brackets_the_derived_threshold(gamma, d):
    fc = find_c(gamma, d, 4, seed=0, instances=16, population=16, iters=80, steps=8)
    lo, hi = fc["bracket"]
    assert hi - lo == pytest.approx(1 / 256)
    assert lo - 0.01 <= (1 + d) / 2 <= hi + 1e-12


SMALL = dict(instances=12, states=4, rtd_steps=1500, search_population=8, search_iters=15, progress=None)


def test_run_is_bit_identical_and_its_counterexamples_replay(tmp_path):
    a = run(out=str(tmp_path / "a"), **SMALL)
    b = run(out=str(tmp_path / "b"), **SMALL)
    strip = ("elapsed_seconds", "timestamp", "counterexamples", "worst_counterexample", "figure", "results")
    assert {k: v for k, v in a.items() if k not in strip} == {k: v for k, v in b.items() if k not in strip}
    assert a["C"] == sc.c_min_printed(GAMMA, D) and a["C_source"].startswith("c_min_printed")
    for path in a["counterexamples"].values():
        rep = replay(path, rtd_steps=100)
        assert rep["reproduced"]
    worst = json.loads(open(a["worst_counterexample"]).read())
    assert worst["modulus"] == a["max_modulus"]
    assert (tmp_path / "a" / "results.json").exists() and (tmp_path / "a" / "moduli.png").exists()


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "theory.verify", *args], capture_output=True, text=True)


def test_cli_json_has_the_required_keys_and_replay_reports_the_violation(tmp_path):
    proc = _cli("--instances", "8", "--states", "3", "--rtd-steps", "500", "--search-iters", "5",
                "--search-population", "4", "--find-c", "--json", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    for key in ("max_modulus", "claimed_modulus", "fraction_within_claim", "c_numerical"):
        assert key in res
    assert res["claimed_modulus"] == pytest.approx(CLAIMED)
    P, r, beta = _cycle_instance(0.77)
    f = tmp_path / "cycle.json"
    f.write_text(json.dumps({"P": P.tolist(), "r": r.tolist(), "beta": beta.tolist(), "gamma": GAMMA,
                             "D": D, "C": 0.77}))
    proc = _cli("--replay", str(f), "--json", "--rtd-steps", "100")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert rep["modulus_within_claim"] is False and rep["maps_X"] is False


@pytest.mark.parametrize("args,word", [
    (["--C", "1.5"], "C must be in [0, 1]"),
    (["--gamma", "0.9"], "D > gamma"),
    (["--D", "0.3"], "D must satisfy"),
    (["--beta-low", "0"], "beta-low"),
    (["--instances", "0"], "--instances"),
    (["--states", "1"], "argument --states: expected an integer in [2, 100]"),
    (["--search-iters", "0"], "argument --search-iters: expected an integer in [1, 1000000]"),
    (["--replay", "/nonexistent/x.json"], "--replay: cannot read"),
])
def test_cli_bad_arguments_exit_2_with_one_line_and_no_traceback(args, word):
    proc = _cli(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_replay_of_a_non_ergodic_chain_names_p(tmp_path):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps({"P": [[0, 1], [1, 0]], "r": [1, 1], "beta": [1, 1], "gamma": 0.5, "D": 0.8,
                             "C": 0.5}))
    proc = _cli("--replay", str(f))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "P must be an ergodic chain" in proc.stderr


def test_a_beta_low_below_c_is_said_on_stderr_and_in_the_notes():
    said = []
    res = run(gamma=GAMMA, D=D, C=0.9, beta_low=0.1, out=None, **{**SMALL, "progress": said.append})
    note = "beta_low 0.1 < C 0.9: beta is sampled outside Theorem 1's assumption beta >= C"
    assert any(note in m for m in said) and any(note in n for n in res["notes"])
    assert res["instances_with_never_updated_states"] > 0
    inside = run(gamma=GAMMA, D=D, C=0.5, beta_low=0.6, out=None, **SMALL)   # beta_low >= C: within Theorem 1
    assert len(inside["notes"]) == 1 and inside["beta_low"] == 0.6


def test_find_c_runs_beside_the_main_checks_at_the_given_c():
    res = run(gamma=GAMMA, D=D, C=0.5, out=None, do_find_c=True, **{**SMALL, "states": 3})
    assert res["C"] == 0.5 and res["C_source"] == "--C" and res["beta_low"] == 0.5
    assert res["find_c"]["points"][0][0] == 0.0 and 0.0 <= res["c_numerical"] <= 1.0


@pytest.mark.parametrize("kw, message", [
    (dict(states=1), "states must be an integer >= 2, got 1"),
    (dict(search_iters=0), "search_iters must be an integer >= 1, got 0"),
])
def test_run_checks_its_sizes(kw, message):
    with pytest.raises(ValueError, match=message):
        run(gamma=GAMMA, D=D, out=None, **{**SMALL, **kw})
