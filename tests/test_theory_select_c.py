"""theory.select_c: closed-form thresholds C, their tightness, the paper's example, the CLI."""
import json
import math
import subprocess
import sys

import pytest
from hypothesis import given, settings, strategies as st

from theory import select_c as sc

EPS = 1e-6


def printed_lhs_literal(C: float, gamma: float, D: float) -> float:
    """The printed left side with its unclosed parentheses closed at the end (the reading whose
    threshold ``sc.c_min_printed_literal`` gives in closed form):
    D (1-C)(1-(gamma-(1-D))) / (1 - (gamma+(1-D)) ((1-D)+(1-C))). nan where the denominator is 0."""
    gamma, D = sc.validate_assumptions(gamma, D)
    num = D * (1.0 - C) * (1.0 - (gamma - (1.0 - D)))
    den = 1.0 - (gamma + (1.0 - D)) * ((1.0 - D) + (1.0 - C))
    return num / den if den != 0 else math.nan


@st.composite
def gamma_d(draw):
    """Valid (gamma, D) with D < 1 and D - gamma >= 1e-3 (Assumption 2, away from the D = 1 case)."""
    D = draw(st.floats(0.5 + 1e-3, 0.999, allow_nan=False))
    gamma = draw(st.floats(0.0, D - 1e-3, allow_nan=False))
    return gamma, D


@settings(max_examples=60)
@given(gamma_d())
def test_printed_closed_form_holds_with_equality_and_fails_just_below(gd):
    gamma, D = gd
    c = sc.c_min_printed(gamma, D)
    assert 0.0 <= c < 1.0
    assert sc.printed_lhs(c, gamma, D) == pytest.approx(1.0, rel=1e-9, abs=1e-9)
    assert sc.printed_lhs(min(1.0, c + EPS), gamma, D) < 1.0
    if c >= EPS:
        assert sc.printed_lhs(c - EPS, gamma, D) > 1.0


@settings(max_examples=60)
@given(gamma_d())
def test_worst_case_closed_form_is_tight_and_covers_every_allowed_reward_ratio(gd):
    gamma, D = gd
    c = sc.c_min_worst_case(gamma, D)
    assert 0.0 < c < 1.0
    scale = sc.v_max(gamma, D)  # gap is in units of R_min; compare relative to V_max
    assert abs(sc.theorem_gap(c, gamma, D)) <= 1e-9 * scale
    assert sc.theorem_gap(c - EPS, gamma, D) > 0.0          # fails just below at R_max/R_min = 1/D
    for rho in (1.0, 0.5 * (1.0 + 1.0 / D), 1.0 / D):         # holds for every allowed ratio
        assert sc.theorem_gap(c, gamma, D, rho) <= 1e-9 * scale
    assert sc.c_min_theorem(gamma, D) == pytest.approx(c, abs=1e-12)


@settings(max_examples=60)
@given(gamma_d())
def test_literal_reading_closed_form_is_tight(gd):
    gamma, D = gd
    c = sc.c_min_printed_literal(gamma, D)
    if c > EPS:
        assert printed_lhs_literal(c, gamma, D) == pytest.approx(1.0, rel=1e-9)
        assert printed_lhs_literal(c - EPS, gamma, D) > 1.0
    assert 0.0 <= printed_lhs_literal(min(1.0, c + EPS), gamma, D) < 1.0


@settings(max_examples=40)
@given(gamma_d())
def test_printed_threshold_is_always_below_theorem_worst_case(gd):
    # c_printed < c_worst_case  <=>  (1+D)(2-D) > gamma (1+D)  <=>  2 - D - gamma > 0: always.
    gamma, D = gd
    assert sc.c_min_printed(gamma, D) < sc.c_min_worst_case(gamma, D)
    assert sc.theorem_gap(sc.c_min_printed(gamma, D), gamma, D) > 0.0


def test_paper_example_against_hand_computed_values():
    rep = sc.report(0.5, 0.8)
    # a = 2 - D - gamma = 0.7, b = D - gamma = 0.3
    assert rep["modulus"] == pytest.approx(0.7)
    assert rep["v_min"] == pytest.approx(1 / 0.7)
    assert rep["v_max"] == pytest.approx(1.25 / 0.3)
    assert rep["c_min_printed"] == pytest.approx(1.0 / 1.3)                 # 2 gamma / (D + gamma)
    assert rep["c_min_worst_case"] == pytest.approx(1 - 0.8 * 0.3 / 2.3)    # 1 - D(D-g)/(2+D-g)
    assert rep["c_min_equal_rewards"] == pytest.approx(0.85)                # 1 - (D-g)/2
    assert rep["c_min_printed_literal"] == pytest.approx(1 - 0.86 / 1.26)   # 0.3175 <= 0.33
    assert rep["c_min_modulus"] == pytest.approx(0.9)
    assert rep["paper_example_printed_lhs"] == pytest.approx(0.8 * 0.67 * 0.7 / (0.3 * 0.87))
    assert rep["paper_example_holds_printed"] is False
    assert rep["paper_example_holds_worst_case"] is False
    assert rep["paper_example_holds_printed_literal"] is True


def test_d_equal_one_is_degenerate_every_c_works():
    assert sc.c_min_printed(0.9, 1.0) == 0.0
    assert sc.c_min_worst_case(0.9, 1.0) == 0.0
    for C in (0.0, 0.5, 1.0):
        assert sc.theorem_gap(C, 0.9, 1.0) <= 0.0
    assert sc.printed_lhs(0.3, 0.9, 1.0) == pytest.approx(1.0)


@pytest.mark.parametrize("gamma,D,word", [(-0.1, 0.8, "gamma"), (1.0, 0.8, "gamma"), (0.3, 0.5, "D"),
                                           (0.3, 1.2, "D"), (0.8, 0.7, "D > gamma")])
def test_bad_assumptions_raise_value_error_naming_the_condition(gamma, D, word):
    with pytest.raises(ValueError, match=word) as exc:
        sc.report(gamma, D)
    assert "\n" not in str(exc.value)


def test_json_output_has_the_required_keys(capsys):
    assert sc.main(["--gamma", "0.5", "--D", "0.8", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    required = {"gamma", "D", "modulus", "v_min", "v_max", "c_min_printed", "c_min_worst_case",
                "paper_example_c", "paper_example_holds_printed", "paper_example_holds_worst_case"}
    assert required <= set(rep)
    assert rep["paper_example_c"] == 0.33


@pytest.mark.parametrize("args,word", [(["--gamma", "0.9", "--D", "0.8"], "D > gamma"),
                                       (["--gamma", "0.5", "--D", "0.4"], "D must"),
                                       (["--gamma", "nan", "--D", "0.8"], "--gamma"),
                                       (["--gamma", "0.5"], "--D")])
def test_cli_bad_arguments_exit_2_with_one_line_and_no_traceback(args, word):
    proc = subprocess.run([sys.executable, "-m", "theory.select_c", *args], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0]
    assert "Traceback" not in proc.stderr


def test_numeric_c_min_refuses_an_empty_interval():
    with pytest.raises(ValueError, match=r"lo must be <= hi \(the interval \[lo, hi\] searched for C\), got lo=0.8, hi=0.2"):
        sc.numeric_c_min(lambda c: 0.5 - c, lo=0.8, hi=0.2)
    assert sc.numeric_c_min(lambda c: 0.5 - c, lo=0.2, hi=0.8) == pytest.approx(0.5)
