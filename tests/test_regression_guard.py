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

Deterministic numbers are compared to a relative 1e-12 (the references were recorded on one machine;
another BLAS kernel or SIMD level changes the last bits of a product, which these computations do not
amplify). ``theory.verify``'s adversarial hill-climbs do amplify them: a search keeps a proposal when
its score is higher, and on a plateau (M 1 = gamma 1 for every instance, so the largest real
eigenvalue stays at gamma) or between nearby local optima one rounding difference sends it elsewhere.
Its search-dependent numbers (``SEARCH_PATHS``) are therefore compared by what the searches claim
(``theory_verify_search_failures``): the verdicts, the closed-form bounds and that a search finds a
case at least as bad as the reference.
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


#: theory.verify: the numbers that depend on where the adversarial hill-climbs end.
SEARCH_OBJECTIVES = ("modulus", "mapping", "spectral_radius", "max_real_eigenvalue")
INSTANCE_KEYS = ("modulus", "spectral_radius", "max_real_eigenvalue", "modulus_within_claim", "map_margin",
                 "maps_X", "fixed_point_iteration", "rtd0_approaches", "rtd0_error_initial",
                 "rtd0_error_final", "min_stationary")
SEARCH_PATHS = {"theory_verify": {"/max_modulus", "/max_modulus_adversarial", "/min_map_margin_adversarial",
                                  "/max_spectral_radius_adversarial", "/max_real_eigenvalue_adversarial"}
                | {f"/adversarial/{o}/{k}" for o in SEARCH_OBJECTIVES for k in INSTANCE_KEYS}}


def theory_verify_search_failures(ref: dict, new: dict) -> list:
    """What theory.verify's four searches claim, checked on ``new`` against the reference ``ref``.

    ATOL is theory.checks.MODULUS_ATOL (1e-9), the rounding allowance theory.verify itself uses for
    ||M||_inf against the claim. The closed forms (claimed modulus gamma + (1 - D), the derived sup
    gamma + 2 (1 - C), C) are compared exactly with the deterministic numbers.

    * modulus: the search reaches the reference (>= ref - ATOL, which is within 1e-9 of the derived
      sup) and never exceeds the sup; the verdict "above the claimed modulus" is the reference's.
    * mapping: the worst X-mapping margin is at most the reference's + ATOL; maps_X is the reference's.
    * spectral_radius: the climb ends in different local optima (0.744 with one BLAS kernel, 0.709
      with another), so only its verdicts are compared: above the claimed modulus (no norm gives the
      claim), below 1 (fixed-point iteration converges); and rho <= ||M||_inf of the same instance.
    * max_real_eigenvalue: at least the reference - ATOL (gamma, the eigenvalue of the constant
      vector: M 1 = gamma 1), below 1 (RTD(0)'s mean ODE is stable), and Re(lambda) <= rho of the
      same instance.
    * every found instance: fixed-point iteration and RTD(0) approach the fixed point as in the
      reference (stable: the modulus and mapping searches end at the same boundary optimum on every
      kernel tried; the eigenvalue searches keep P >= 0.02/n, so RTD(0) ends at <= 1% of its initial
      distance against the 20% threshold). The found instance's other numbers depend on which
      optimum the climb reached and are not compared.
    """
    from theory.checks import MODULUS_ATOL as atol
    out = []

    def check(ok: bool, what: str):
        if not ok:
            out.append(what)
    claimed, sup = new["claimed_modulus"], new["sup_modulus_derived"]
    adv, radv = new["adversarial"], ref["adversarial"]
    top = {"modulus": "max_modulus_adversarial", "mapping": "min_map_margin_adversarial",
           "spectral_radius": "max_spectral_radius_adversarial",
           "max_real_eigenvalue": "max_real_eigenvalue_adversarial"}
    field = {"modulus": "modulus", "mapping": "map_margin", "spectral_radius": "spectral_radius",
             "max_real_eigenvalue": "max_real_eigenvalue"}
    for obj in SEARCH_OBJECTIVES:
        check(new[top[obj]] == adv[obj][field[obj]], f"{top[obj]} {new[top[obj]]} is not the {obj} search's "
                                                     f"instance's {field[obj]} {adv[obj][field[obj]]}")
        for k in ("fixed_point_iteration", "rtd0_approaches"):
            check(adv[obj][k] == radv[obj][k], f"adversarial/{obj}/{k} {adv[obj][k]} (reference {radv[obj][k]})")
    m, rm = new["max_modulus_adversarial"], ref["max_modulus_adversarial"]
    check(m >= rm - atol, f"modulus search found {m}, less than the reference {rm}")
    check(m <= sup + atol, f"modulus search found {m}, above the derived sup {sup}")
    check(adv["modulus"]["modulus_within_claim"] == radv["modulus"]["modulus_within_claim"],
          "modulus search's verdict on the claimed modulus changed")
    check(new["max_modulus"] == max(m, new["max_modulus_random"]), "max_modulus is not max(random, adversarial)")
    check(new["max_modulus"] >= ref["max_modulus"] - atol,
          f"max_modulus {new['max_modulus']} < reference {ref['max_modulus']}")
    g, rg = new["min_map_margin_adversarial"], ref["min_map_margin_adversarial"]
    check(g <= rg + atol, f"mapping search found margin {g}, not as bad as the reference {rg}")
    check(adv["mapping"]["maps_X"] == radv["mapping"]["maps_X"], "mapping search's maps_X verdict changed")
    rho, rrho = new["max_spectral_radius_adversarial"], ref["max_spectral_radius_adversarial"]
    check((rho > claimed) == (rrho > claimed), f"spectral search: {rho} vs claim {claimed} (reference {rrho})")
    check((rho < 1.0) == (rrho < 1.0), f"spectral search: {rho} vs 1 (reference {rrho})")
    check(rho <= adv["spectral_radius"]["modulus"] + atol, f"spectral radius {rho} above the instance's ||M||_inf")
    e, re_ = new["max_real_eigenvalue_adversarial"], ref["max_real_eigenvalue_adversarial"]
    check(e >= re_ - atol, f"ODE search found {e}, less than the reference {re_}")
    check((e < 1.0) == (re_ < 1.0), f"ODE search: {e} vs 1 (reference {re_})")
    check(e <= adv["max_real_eigenvalue"]["spectral_radius"] + atol, f"max Re eig {e} above the instance's rho")
    return out


SEARCH_CLAIMS = {"theory_verify": theory_verify_search_failures}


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


@pytest.mark.bitwise
@pytest.mark.parametrize("name", list(CASES))
def test_results_json_numbers_match_the_reference(name, tmp_path, capsys):
    ref_doc = json.loads((DATA / f"{name}.json").read_text())
    new_doc = run_case(name, tmp_path / name)
    ref = {renamed(p, name): v for p, v in numbers(ref_doc).items()}
    new = numbers(new_doc)
    missing = sorted(set(ref) - set(new))
    assert not missing, f"{len(missing)} reference numbers missing, e.g. {missing[:5]}"
    search = SEARCH_PATHS.get(name, set())
    diff = [(p, ref[p], new[p]) for p in ref
            if p not in search
            and not (ref[p] == new[p] or (isinstance(ref[p], float) and isinstance(new[p], float)
                                          and math.isclose(ref[p], new[p], rel_tol=1e-12, abs_tol=1e-14)))]
    assert not diff, f"{len(diff)} numbers changed, e.g. {diff[:5]}"
    if name in SEARCH_CLAIMS:
        assert search <= set(ref), f"search paths not in the reference: {sorted(search - set(ref))[:5]}"
        failures = SEARCH_CLAIMS[name](ref_doc, new_doc)
        assert not failures, f"{len(failures)} search claims fail: {failures}"


if __name__ == "__main__":  # regenerate the references (only for a deliberate change of results)
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        for case in (sys.argv[1:] or CASES):
            (DATA / f"{case}.json").write_text(json.dumps(run_case(case, Path(tmp) / case), indent=1) + "\n")
            print("wrote", DATA / f"{case}.json")
