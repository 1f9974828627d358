r"""Choosing the threshold C from gamma and D (paper: Theorem 1 and appendix "Selecting C").

All values are per unit of R_min (rewards scaled so that R_min = 1) and rho = R_max / R_min is the
reward ratio, which Assumption 2 (D R_max <= R_min) restricts to [1, 1/D].

Definitions (Theorem 1), with a = 1 - (gamma - (1 - D)) = 2 - D - gamma and
b = 1 - (gamma + (1 - D)) = D - gamma:

    modulus = gamma + (1 - D)            (the claimed contraction modulus of T^beta)
    V_min   = R_min / a                  v_min = 1 / (2 - D - gamma)
    V_max   = R_max / b                  v_max = rho / (D - gamma), worst case rho = 1/D

Theorem 1's condition (TC):   (1 - C)(V_max - V_min) <= (1 - D) V_min.

The paper's "Selecting C" rewrites TC in four lines:

    (1)  (1-C)(V_max - V_min) <= (1-D) V_min
    (2)  (1-C) R_max / b <= ((1-D) + (1-C)) R_min / a
    (3)  (1-C) a R_max / (b ((1-D) + (1-C))) <= R_min
    (4)  D (1-C) a R_min / (b ((1-D) + (1-C))) <= R_min          -> printed inequality (PI):
                                         D (1-C) a / (b ((1-D) + (1-C))) <= 1

What is right and what is not:

* (1) -> (2) is correct: the term ((1-D) + (1-C)) comes from moving -(1-C) V_min to the right-hand
  side, (1-C) V_max <= (1-D) V_min + (1-C) V_min. V_min's denominator a = 1 - (gamma - (1-D)) is used
  consistently with Theorem 1 in (2)-(4) (only the closing parentheses are missing in the LaTeX).
* (2) -> (3) divides by ((1-D) + (1-C)), which is 0 when D = 1 and C = 1 (0/0: degenerate; there TC
  reads 0 <= 0 and holds).
* (3) -> (4) FLIPS the reward ratio. Assumption 2 says R_max <= R_min / D, so the worst case of (3)
  over the allowed R_max is R_max = R_min / D, which gives (1-C) a / (b ((1-D) + (1-C))) <= D, i.e.
  PI with D in the *denominator*. The paper multiplies by D instead (it substitutes R_max = D R_min,
  a value below R_min that Assumption 2 does not even allow). So PI is not implied by TC's worst
  case; PI is *weaker*: at rho = 1/D the left side of TC's (3) is PI's left side divided by D^2.
  Also "equiv" is wrong at (4): it is a substitution, not an equivalence.

Closed forms (derived here; each checked against a numerical root with ``scipy.optimize.brentq``):

* PI, read with its product denominator b ((1-D) + (1-C)) as the lines above it imply:
  u = 1 - C, PI <=> u (D a - b) <= b (1-D), and D a - b = (1-D)(D+gamma), so for D < 1
      C >= c_printed = 1 - (D - gamma)/(D + gamma) = 2 gamma / (D + gamma)   (always in [0, 1)).
  For D = 1 PI reads 1 <= 1 for every C < 1, so c_printed = 0 (discontinuous: the limit D -> 1 is
  2 gamma / (1 + gamma)). For D = 0.8, gamma = 0.5: c_printed = 0.769..., so the paper's example
  C = 0.33 does NOT satisfy PI as printed (its left side is 1.4375 > 1).
* PI read literally: the LaTeX denominator "(1-(\gamma + (1-D))((1-D)+(1-C)}" has two unclosed
  parentheses; closing both at the end gives 1 - (gamma + 1 - D)((1-D) + (1-C)). That reading gives
  C >= 1 - (1 - g (1-D)) / (D a + g), g = gamma + 1 - D, which is 0.3175 for the example and so is
  consistent with the paper's "C >= 0.33"; we report it (``c_min_printed_literal``) because it is the
  only reading we found that reproduces the example, not because it is mathematically meaningful
  (its denominator changes sign inside [0, 1] for some (gamma, D), e.g. gamma = 0.6, D = 0.7, where
  small C satisfy it only because the fraction is negative).
  c_printed < c_worst_case always (equivalent to 2 - D - gamma > 0), so PI is strictly weaker than TC.
* TC for a given rho: C >= 1 - (1-D) v_min / (v_max - v_min) (0 if v_max = v_min). It is monotone in
  rho, so the worst case over Assumption 2 is rho = 1/D, where v_max - v_min = (1-D)(2+D-gamma) /
  (D (D-gamma)(2-D-gamma)) and
      C >= c_worst_case = 1 - D (D - gamma) / (2 + D - gamma)     (D < 1; 0 for D = 1).
  Example: c_worst_case = 0.8957 (0.85 even with constant rewards, rho = 1): C = 0.33 fails TC.
* C in [0, 1] always exists for both inequalities (C = 1 satisfies TC trivially), but C > 1/2 is
  degenerate for RTD: an eligibility c_{t,k} >= C > 1/2 is possible only for the lag k = 0 (for k >= 1,
  c_{t,k} <= 1 - beta(s_t) <= 1 - C < C when beta >= C), so the trace collapses to the current state,
  and states with beta(s) < C are never updated at all.
* What TC does NOT give: the modulus. For any C > 0, every row of T^beta's matrix M has l1 norm
  <= gamma + 2 (1 - C), and a near-deterministic cycle with beta = (1, C, 1) approaches that bound
  (``theory.operator``). The claimed modulus gamma + (1-D) therefore holds for every chain with beta in
  [C, 1] iff C >= c_modulus = (1 + D) / 2 (0.9 for the example), and ||M||_inf < 1 for every chain iff
  C > (1 + gamma) / 2. The proof's step Delta^V - Delta^U <= (1-D)(V - U) does not follow from TC,
  which bounds |Delta| on X, not its Lipschitz constant (up to 2 (1 - C)). The proof's first step also
  writes (1-C)(V_max - V_min) < D V_min <= D V_max where (1-D) V_min <= (1-D) V_max is what it uses.
  Neither threshold is below the other in general: c_worst_case < c_modulus at (0.5, 0.8), but
  c_worst_case > c_modulus when gamma is close to D (e.g. gamma = 0.9, D = 0.95).
* What TC does give: for chains with beta in [C, 1], T^beta maps X into X for every instance iff
  C >= c_worst_case (the min over X of (T V)(s) is b(s) + gamma V_min - (||M(s,.)||_1 - gamma)/2
  (V_max - V_min), and the cycle above with r(s) = R_min, R_max = R_min / D makes TC tight).
"""
from __future__ import annotations

import math
import sys

from scipy.optimize import brentq

from ._cli import OneLineParser, dumps, finite_float
from .markov import as_real

__all__ = [
    "validate_assumptions", "contraction_modulus", "v_min", "v_max", "printed_lhs",
    "c_min_printed", "c_min_printed_literal", "theorem_gap", "c_min_theorem",
    "c_min_worst_case", "c_min_modulus", "numeric_c_min", "report", "PAPER_EXAMPLE_C", "main",
]

#: The paper's example: "for D = 0.8 and gamma = 0.5 any C >= 0.33 satisfies this inequality".
PAPER_EXAMPLE_C = 0.33


def validate_assumptions(gamma: float, D: float) -> tuple[float, float]:
    """Assumption 2 and the discount: 0 <= gamma < 1, 0.5 < D <= 1, D > gamma; ValueError otherwise.

    Returns ``(gamma, D)`` as Python floats (NumPy scalars and 0-d arrays are accepted)."""
    gamma, D = as_real("gamma", gamma), as_real("D", D)
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must satisfy 0 <= gamma < 1, got gamma={gamma}")
    if not 0.5 < D <= 1.0:
        raise ValueError(f"D must satisfy 0.5 < D <= 1 (Assumption 2), got D={D}")
    if not D > gamma:
        raise ValueError(f"D must satisfy D > gamma (Assumption 2), got D={D} <= gamma={gamma}")
    return gamma, D


def _check_c(C: float) -> float:
    try:
        c = as_real("C", C)
    except ValueError:
        raise ValueError(f"C must be a number in [0, 1], got {C!r}") from None
    if not 0.0 <= c <= 1.0:
        raise ValueError(f"C must be a number in [0, 1], got {C!r}")
    return c


def _check_ratio(reward_ratio: float, D: float) -> float:
    try:
        rho = as_real("reward_ratio", reward_ratio)
    except ValueError:
        rho = None
    if rho is None or not 1.0 <= rho <= 1.0 / D * (1 + 1e-12):
        raise ValueError(f"reward_ratio = R_max/R_min must be in [1, 1/D] = [1, {1.0 / D:g}] "
                         f"(Assumption 2), got {reward_ratio!r}")
    return rho


def contraction_modulus(gamma: float, D: float) -> float:
    """Theorem 1's claimed modulus: gamma + (1 - D)."""
    gamma, D = validate_assumptions(gamma, D)
    return gamma + (1.0 - D)


def v_min(gamma: float, D: float) -> float:
    """Theorem 1: V_min / R_min = 1 / (1 - (gamma - (1 - D)))."""
    gamma, D = validate_assumptions(gamma, D)
    return 1.0 / (1.0 - (gamma - (1.0 - D)))


def v_max(gamma: float, D: float, reward_ratio: float | None = None) -> float:
    """Theorem 1: V_max / R_min = (R_max/R_min) / (1 - (gamma + (1 - D))); default R_max/R_min = 1/D."""
    gamma, D = validate_assumptions(gamma, D)
    rho = 1.0 / D if reward_ratio is None else reward_ratio
    rho = _check_ratio(rho, D)
    return rho / (1.0 - (gamma + (1.0 - D)))


def printed_lhs(C: float, gamma: float, D: float) -> float:
    """Left side of the printed inequality: D (1-C)(1-(gamma-(1-D))) / ((1-(gamma+(1-D)))((1-D)+(1-C))).

    Returns nan at the 0/0 point D = 1, C = 1.
    """
    gamma, D = validate_assumptions(gamma, D)
    C = _check_c(C)
    num = D * (1.0 - C) * (1.0 - (gamma - (1.0 - D)))
    den = (1.0 - (gamma + (1.0 - D))) * ((1.0 - D) + (1.0 - C))
    return num / den if den > 0 else math.nan


def c_min_printed(gamma: float, D: float) -> float:
    """Smallest C with printed_lhs <= 1: 2 gamma / (D + gamma) for D < 1, and 0 for D = 1."""
    gamma, D = validate_assumptions(gamma, D)
    if D == 1.0:
        return 0.0
    return 2.0 * gamma / (D + gamma)


def c_min_printed_literal(gamma: float, D: float) -> float:
    """Smallest C such that the literal reading holds for every C' in [C, 1]:
    1 - (1 - g (1-D)) / (D a + g), g = gamma + 1 - D, a = 2 - D - gamma (clipped at 0)."""
    gamma, D = validate_assumptions(gamma, D)
    g, a = gamma + 1.0 - D, 2.0 - D - gamma
    return max(0.0, 1.0 - (1.0 - g * (1.0 - D)) / (D * a + g))


def theorem_gap(C: float, gamma: float, D: float, reward_ratio: float | None = None) -> float:
    """Theorem 1's condition as a gap: (1-C)(v_max - v_min) - (1-D) v_min; the condition is gap <= 0."""
    C = _check_c(C)
    gamma, D = validate_assumptions(gamma, D)
    vmin, vmax = v_min(gamma, D), v_max(gamma, D, reward_ratio)
    return (1.0 - C) * (vmax - vmin) - (1.0 - D) * vmin


def c_min_theorem(gamma: float, D: float, reward_ratio: float | None = None) -> float:
    """Smallest C with theorem_gap <= 0 at a given R_max/R_min: max(0, 1 - (1-D) v_min / (v_max - v_min))."""
    gamma, D = validate_assumptions(gamma, D)
    vmin, vmax = v_min(gamma, D), v_max(gamma, D, reward_ratio)
    spread = vmax - vmin
    if spread <= 0.0:
        return 0.0
    return max(0.0, 1.0 - (1.0 - D) * vmin / spread)


def c_min_worst_case(gamma: float, D: float) -> float:
    """Smallest C satisfying Theorem 1's condition for every R_max/R_min in [1, 1/D]:
    1 - D (D - gamma) / (2 + D - gamma) for D < 1, and 0 for D = 1."""
    gamma, D = validate_assumptions(gamma, D)
    if D == 1.0:
        return 0.0
    return 1.0 - D * (D - gamma) / (2.0 + D - gamma)


def c_min_modulus(gamma: float, D: float) -> float:
    """Smallest C with ||M||_inf <= gamma + (1 - D) for every ergodic chain with beta in [C, 1]: (1 + D)/2.

    Derived in ``theory.operator`` (sup of ||M||_inf is gamma + 2 (1 - C) for C > 1/2); it does not
    depend on gamma. Checked numerically by ``python -m theory.verify --find-c``.
    """
    gamma, D = validate_assumptions(gamma, D)
    return (1.0 + D) / 2.0


def numeric_c_min(gap, lo: float = 0.0, hi: float = 1.0, xtol: float = 1e-14) -> float | None:
    """Smallest C in [lo, hi] with gap(C) <= 0, for a gap that is decreasing in C.

    lo if gap(lo) <= 0; the brentq root of gap if gap(hi) <= 0 < gap(lo); None if no C in [lo, hi] works.
    ``lo <= hi``, both finite (ValueError otherwise).
    """
    lo, hi = as_real("lo", lo), as_real("hi", hi)
    if lo > hi:
        raise ValueError(f"lo must be <= hi (the interval [lo, hi] searched for C), got lo={lo}, hi={hi}")
    g_lo, g_hi = gap(lo), gap(hi)
    if g_lo <= 0.0:
        return lo
    if g_hi > 0.0:
        return None
    return brentq(gap, lo, hi, xtol=xtol, rtol=4 * sys.float_info.epsilon)


def _printed_gap(C: float, gamma: float, D: float) -> float:
    # PI with its (positive) denominator cleared: D (1-C) a - b ((1-D) + (1-C)) <= 0.
    a, b = 2.0 - D - gamma, D - gamma
    return D * (1.0 - C) * a - b * ((1.0 - D) + (1.0 - C))


def _literal_gap(C: float, gamma: float, D: float) -> float:
    # Literal PI cleared in the region where its denominator is positive (which contains the root).
    a, g = 2.0 - D - gamma, gamma + 1.0 - D
    return D * (1.0 - C) * a - (1.0 - g * ((1.0 - D) + (1.0 - C)))


def report(gamma: float, D: float, paper_example_c: float = PAPER_EXAMPLE_C) -> dict:
    """Everything ``python -m theory.select_c`` prints, as a JSON-ready dict (closed forms + roots)."""
    gamma, D = validate_assumptions(gamma, D)
    paper_example_c = _check_c(paper_example_c)
    c_pr = c_min_printed(gamma, D)
    c_lit = c_min_printed_literal(gamma, D)
    c_wc = c_min_worst_case(gamma, D)
    root_pr = numeric_c_min(lambda c: _printed_gap(c, gamma, D))
    root_lit = numeric_c_min(lambda c: _literal_gap(c, gamma, D))
    root_wc = numeric_c_min(lambda c: theorem_gap(c, gamma, D))
    holds_pr = _printed_gap(paper_example_c, gamma, D) <= 0.0
    holds_wc = theorem_gap(paper_example_c, gamma, D) <= 0.0
    holds_lit = _literal_gap(paper_example_c, gamma, D) <= 0.0
    out = {
        "gamma": gamma,
        "D": D,
        "modulus": contraction_modulus(gamma, D),
        "v_min": v_min(gamma, D),
        "v_max": v_max(gamma, D),
        "c_min_printed": c_pr,
        "c_min_worst_case": c_wc,
        "paper_example_c": paper_example_c,
        "paper_example_holds_printed": bool(holds_pr),
        "paper_example_holds_worst_case": bool(holds_wc),
        # Extra keys (documented in the module docstring).
        "reward_ratio_worst_case": 1.0 / D,
        "v_max_equal_rewards": v_max(gamma, D, 1.0),
        "c_min_printed_numeric": root_pr,
        "c_min_worst_case_numeric": root_wc,
        "c_min_equal_rewards": c_min_theorem(gamma, D, 1.0),
        "c_min_printed_literal": c_lit,
        "c_min_printed_literal_numeric": root_lit,
        "paper_example_holds_printed_literal": bool(holds_lit),
        "paper_example_printed_lhs": printed_lhs(paper_example_c, gamma, D),
        "paper_example_theorem_gap": theorem_gap(paper_example_c, gamma, D),
        "c_min_modulus": c_min_modulus(gamma, D),
        "explanation": (
            "c_min_printed: smallest C with the last inequality of 'Selecting C' (denominator read as "
            "the product (1-(gamma+(1-D)))((1-D)+(1-C)), as lines 2-3 imply). c_min_worst_case: smallest "
            "C with Theorem 1's (1-C)(V_max-V_min) <= (1-D)V_min for every R_max/R_min in [1, 1/D]; the "
            "paper's line 4 substitutes R_max = D R_min instead of the worst case R_max = R_min/D. "
            "c_min_printed_literal: the printed LaTeX with its two unclosed parentheses closed at the "
            "end (the only reading found that reproduces C >= 0.33). c_min_modulus: smallest C with "
            "||M||_inf <= gamma+(1-D) for all chains with beta in [C,1] (theory.operator docstring)."),
    }
    for key, closed, root in (("printed", c_pr, root_pr), ("worst_case", c_wc, root_wc),
                              ("printed_literal", c_lit, root_lit)):
        if root is None or abs(root - closed) > 1e-9:
            raise AssertionError(f"closed form c_min_{key}={closed} disagrees with numeric root {root}")
    return out


def _fmt_c(c: float | None) -> str:
    return "none in [0, 1]" if c is None else f"{c:.6f}"


def _text(rep: dict) -> str:
    g, D, c0 = rep["gamma"], rep["D"], rep["paper_example_c"]
    ok = {True: "holds", False: "FAILS"}
    lines = [
        f"assumptions: 0 <= gamma={g:g} < 1, 0.5 < D={D:g} <= 1, D > gamma: ok",
        f"claimed contraction modulus gamma + (1 - D)          = {rep['modulus']:.6f}",
        f"V_min / R_min = 1/(1 - (gamma - (1 - D)))            = {rep['v_min']:.6f}",
        f"V_max / R_min = (R_max/R_min)/(1 - (gamma + (1 - D))) = {rep['v_max']:.6f} at R_max/R_min = 1/D"
        f" ({rep['v_max_equal_rewards']:.6f} at R_max = R_min)",
        f"smallest C, inequality as printed (end of 'Selecting C')  c_min_printed    = "
        f"{_fmt_c(rep['c_min_printed'])}  (closed form 2 gamma/(D + gamma); brentq root "
        f"{_fmt_c(rep['c_min_printed_numeric'])})",
        f"smallest C, Theorem 1's condition, worst R_max/R_min = 1/D c_min_worst_case = "
        f"{_fmt_c(rep['c_min_worst_case'])}  (closed form 1 - D(D - gamma)/(2 + D - gamma); brentq root "
        f"{_fmt_c(rep['c_min_worst_case_numeric'])}; {_fmt_c(rep['c_min_equal_rewards'])} if R_max = R_min)",
        "  the printed inequality is not Theorem 1's worst case: its last line multiplies by D where "
        "R_max <= R_min/D requires dividing by D",
        f"  literal reading of the printed LaTeX (unclosed parentheses closed at the end): C >= "
        f"{_fmt_c(rep['c_min_printed_literal'])}",
        f"smallest C for the claimed modulus itself, ||M||_inf <= gamma + (1 - D) for every chain with "
        f"beta in [C, 1]: {rep['c_min_modulus']:.6f} = (1 + D)/2 (derived; check: python -m theory.verify "
        f"--find-c)",
        f"paper example C = {c0:g}: printed inequality {ok[rep['paper_example_holds_printed']]} (left side "
        f"{rep['paper_example_printed_lhs']:.4f} vs 1); Theorem 1 worst case "
        f"{ok[rep['paper_example_holds_worst_case']]} (gap {rep['paper_example_theorem_gap']:+.4f} vs <= 0);"
        f" literal reading {ok[rep['paper_example_holds_printed_literal']]}",
    ]
    return "\n".join(lines)


def build_parser() -> OneLineParser:
    p = OneLineParser(
        prog="python -m theory.select_c",
        description="Smallest threshold C for the paper's Theorem 1 ('Selecting C'), in closed form, "
                    "checked against numerical roots; and the paper's example C >= 0.33 checked against "
                    "both the printed inequality and Theorem 1's own condition.")
    p.add_argument("--gamma", type=finite_float, required=True, help="discount, 0 <= gamma < 1")
    p.add_argument("--D", type=finite_float, required=True,
                   help="Assumption 2's constant: 0.5 < D <= 1, D > gamma, D R_max <= R_min")
    p.add_argument("--paper-c", type=finite_float, default=PAPER_EXAMPLE_C,
                   help="C to check against both inequalities (default: the paper's example, 0.33)")
    p.add_argument("--json", action="store_true", help="print a JSON object instead of text")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rep = report(args.gamma, args.D, args.paper_c)
    except ValueError as exc:
        parser.error(str(exc))
    print(dumps(rep) if args.json else _text(rep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
