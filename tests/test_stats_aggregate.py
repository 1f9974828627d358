"""rvf_tabular.core.stats aggregates (Agarwal et al. 2021): IQM, stratified bootstrap intervals, probability of
improvement, performance profiles, each checked against cases worked out by hand; Welch's dof against scipy."""
import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings, strategies as hs
from scipy import stats as st

from rvf_tabular.core import stats


def test_iqm_of_known_arrays_cuts_a_quarter_off_each_end():
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(4.5)           # mean of 3, 4, 5, 6
    assert stats.iqm([0, 1, 2, 3, 100, 4, 5, 6]) == pytest.approx(3.5)         # the outlier is cut: 2..5
    assert stats.iqm([1, 2, 3, 4, 50]) == pytest.approx(3.0)                   # n = 5: one off each end
    assert stats.iqm([0, 0, 1, 2, 3, 10, 20]) == pytest.approx(3.2)            # n = 7: one off each end
    assert stats.iqm([5.0, 0.0, 1.0]) == pytest.approx(2.0)                    # n < 4: the mean
    x = np.random.default_rng(3).normal(size=25)
    assert stats.iqm(x) == pytest.approx(st.trim_mean(x, 0.25), rel=1e-12)     # 13 middle values of 25


def test_probability_of_improvement_of_known_pairs_with_ties():
    # task 1: X = 1, 2, 3 against Y = 2, 2: pairs 0, 0, 1/2, 1/2, 1, 1 -> 3/6
    # task 2: X = 5, 6 against Y = 1, 5: pairs 1, 1/2, 1, 1 -> 3.5/4
    x, y = [[1, 2, 3], [5, 6]], [[2, 2], [1, 5]]
    assert stats.probability_of_improvement(x, y) == pytest.approx((0.5 + 0.875) / 2)
    assert stats.probability_of_improvement(y, x) == pytest.approx(1 - (0.5 + 0.875) / 2)
    u = [st.mannwhitneyu(a, b).statistic / (len(a) * len(b)) for a, b in zip(x, y)]
    assert stats.probability_of_improvement(x, y) == pytest.approx(np.mean(u), rel=1e-12)
    assert stats.probability_of_improvement([[1.0, 2.0]], [[1.0, 2.0]]) == 0.5   # the same runs: 1/2
    with pytest.raises(ValueError, match="same tasks"):
        stats.probability_of_improvement([[1.0]], [[1.0], [2.0]])


def test_iqm_interval_from_a_fixed_tiny_resample_set_by_hand():
    a, b = [0.0, 1.0, 2.0], [10.0, 20.0, 40.0]
    ia = np.array([[0, 1, 2], [0, 0, 0], [2, 2, 1], [1, 2, 2]])
    ib = np.array([[0, 1, 2], [0, 0, 1], [0, 0, 0], [2, 2, 2]])
    # pooled six values, IQM = mean of the middle four (one cut off each end):
    # resample 0: 0 1 2 10 20 40 -> (1+2+10+20)/4 = 8.25;   resample 1: 0 0 0 10 10 20 -> (0+0+10+10)/4 = 5
    # resample 2: 1 2 2 10 10 10 -> (2+2+10+10)/4 = 6;       resample 3: 1 2 2 40 40 40 -> (2+2+40+40)/4 = 21
    # sorted 5, 6, 8.25, 21; level 0.5 -> quantiles 0.25 and 0.75 at positions 0.75 and 2.25 (of 0..3):
    # 5 + 0.75 (6 - 5) = 5.75 and 8.25 + 0.25 (21 - 8.25) = 11.4375
    r = stats.iqm_ci([a, b], level=0.5, indices=[ia, ib])
    assert r["iqm"] == pytest.approx(8.25) and r["n"] == 6 and r["tasks"] == 2 and r["n_resamples"] == 4
    assert r["ci"] == pytest.approx([5.75, 11.4375])


def test_balanced_iqm_weighs_every_task_the_same_by_hand():
    # a = 0, 1 (2 runs) and b = 10 (1 run): L = 2, b counts twice: 0 1 10 10 -> middle two (1 + 10)/2
    assert stats.balanced_iqm([[0.0, 1.0], [10.0]]) == 5.5
    assert stats.iqm([0.0, 1.0, 10.0]) == pytest.approx(11 / 3)               # pooled: b weighs a third
    # a = 0 1 2 3, b = 10 20: L = 4, b's runs count twice: 0 1 2 3 10 10 20 20 -> (2 + 3 + 10 + 10)/4
    assert stats.balanced_iqm([[0.0, 1.0, 2.0, 3.0], [10.0, 20.0]]) == 6.25
    # one run count on every task: the pooled IQM, to the bit
    x = [np.random.default_rng(5).normal(size=5) for _ in range(4)]
    assert stats.balanced_iqm(x) == stats.iqm(np.concatenate(x))
    # any counts: the IQM of the runs repeated up to the least common multiple, written out
    rng = np.random.default_rng(6)
    for _ in range(100):
        xs = [rng.normal(size=n) for n in rng.integers(1, 8, size=rng.integers(2, 5))]
        lcm = np.lcm.reduce([x.size for x in xs])
        repeated = np.concatenate([np.repeat(x, lcm // x.size) for x in xs])
        assert stats.balanced_iqm(xs) == pytest.approx(stats.iqm(repeated), rel=1e-12)


def test_iqm_interval_with_unequal_run_counts_by_hand():
    a, b = [0.0, 1.0], [10.0]
    ia, ib = np.array([[0, 1], [0, 0], [1, 1]]), np.array([[0], [0], [0]])
    # resamples, b counted twice: 0 1 10 10 -> 5.5;  0 0 10 10 -> (0 + 10)/2 = 5;  1 1 10 10 -> 5.5
    # sorted 5, 5.5, 5.5; level 0.5 -> positions 0.5 and 1.5: 5.25 and 5.5
    r = stats.iqm_ci([a, b], level=0.5, indices=[ia, ib])
    assert r["iqm"] == 5.5 and r["n"] == 3 and r["ci"] == pytest.approx([5.25, 5.5])


def test_iqm_interval_is_the_exact_bootstrap_distribution_when_every_resample_is_enumerated():
    a, b = [0.0, 1.0, 5.0], [2.0, 3.0, 9.0]
    every = np.array(list(itertools.product(range(3), repeat=3)))              # the 27 resamples of a task
    ia, ib = np.repeat(every, 27, axis=0), np.tile(every, (27, 1))             # all 729 pairs, once each
    exact = sorted(float(np.mean(sorted([a[i] for i in r] + [b[j] for j in q])[1:5]))
                   for r in every for q in every)                             # by hand: drop min and max
    def q(p):                                                                  # linear interpolation
        pos = p * (len(exact) - 1)
        j = int(np.floor(pos))
        return exact[j] + (pos - j) * (exact[min(j + 1, len(exact) - 1)] - exact[j])
    r = stats.iqm_ci([a, b], indices=[ia, ib])
    assert r["ci"] == pytest.approx([q(0.025), q(0.975)], rel=1e-12)
    # the seeded Monte Carlo bootstrap estimates that exact distribution: its 2.5% / 97.5% points fall
    # within the exact distribution's 1.5-3.5% / 96.5-98.5% quantiles (sampling error of 20000 draws of a
    # quantile at 2.5% is about 0.1 percentage point, so this margin is about 10 standard errors)
    mc = stats.iqm_ci([a, b], n_resamples=20000, seed=1)
    assert q(0.015) <= mc["ci"][0] <= q(0.035) and q(0.965) <= mc["ci"][1] <= q(0.985)
    assert stats.iqm_ci([a, b], n_resamples=500, seed=4) == stats.iqm_ci([a, b], n_resamples=500, seed=4)


def test_stratified_indices_stay_within_each_task_and_are_seeded():
    ix = stats.stratified_bootstrap_indices([2, 5], 1000, seed=7)
    assert [i.shape for i in ix] == [(1000, 2), (1000, 5)]
    assert ix[0].min() == 0 and ix[0].max() == 1 and ix[1].min() == 0 and ix[1].max() == 4
    again = stats.stratified_bootstrap_indices([2, 5], 1000, seed=7)
    assert all(np.array_equal(p, q) for p, q in zip(ix, again))
    assert np.bincount(ix[1].ravel(), minlength=5) == pytest.approx([1000] * 5, rel=0.1)   # uniform, 5000 draws
    with pytest.raises(ValueError, match="sizes"):
        stats.stratified_bootstrap_indices([3, 0], 10, 0)


def test_probability_of_improvement_interval_by_enumeration():
    # one task, X = 1, 3 and Y = 2, 2: X's four resamples (1,1) (1,3) (3,1) (3,3) give P = 0, 1/2, 1/2, 1
    # whatever Y's resample; all 16 (X, Y) resamples: 0 x4, 1/2 x8, 1 x4. Level 0.5 -> positions 3.75 and
    # 11.25 of 0..15: 0 + 0.75 (1/2 - 0) = 0.375 and 1/2 + 0.25 (1 - 1/2) = 0.625
    every = np.array(list(itertools.product(range(2), repeat=2)))
    ix, iy = np.repeat(every, 4, axis=0), np.tile(every, (4, 1))
    r = stats.probability_of_improvement_ci([[1.0, 3.0]], [[2.0, 2.0]], level=0.5, indices=([ix], [iy]))
    assert r["p"] == pytest.approx(0.5) and r["ci"] == pytest.approx([0.375, 0.625])
    assert stats.probability_of_improvement_ci([[1.0, 3.0]], [[2.0, 2.0]], indices=([ix], [iy]))["ci"] == [0.0, 1.0]
    seeded = stats.probability_of_improvement_ci([[1.0, 3.0, 4.0]], [[2.0, 2.5]], n_resamples=300, seed=2)
    assert seeded == stats.probability_of_improvement_ci([[1.0, 3.0, 4.0]], [[2.0, 2.5]], n_resamples=300, seed=2)
    assert 0.0 <= seeded["ci"][0] <= seeded["p"] <= seeded["ci"][1] <= 1.0


def test_performance_profile_values_weigh_every_task_the_same():
    a, b = [0.2, 0.5, 1.0], [0.0, 2.0]
    # tau 0: 3/3 and 1/2; tau 0.5: 1/3 (strictly above) and 1/2; tau 1.5: 0 and 1/2
    got = stats.performance_profile([a, b], [0.0, 0.5, 1.5])
    assert got == pytest.approx([0.75, 5 / 12, 0.25])
    lo, hi = stats.performance_profile_band([[1.0, 1.0], [3.0, 3.0]], [0.0, 2.0], n_resamples=50)
    assert lo == pytest.approx([1.0, 0.5]) and hi == pytest.approx([1.0, 0.5])   # no spread, no band
    lo, hi = stats.performance_profile_band([a, b], [0.0, 0.5, 1.5], n_resamples=2000, seed=0)
    assert np.all(lo <= got + 1e-12) and np.all(got <= hi + 1e-12) and np.all(hi - lo > 0)


def test_aggregate_inputs_are_checked():
    with pytest.raises(ValueError, match="samples"):
        stats.iqm_ci([])
    with pytest.raises(ValueError, match=r"samples\[1\]"):
        stats.iqm_ci([[1.0], [np.nan]])
    with pytest.raises(ValueError, match=r"indices\[0\]"):
        stats.iqm_ci([[1.0, 2.0]], indices=[np.array([[0, 2]])])
    with pytest.raises(ValueError, match="level"):
        stats.percentile_interval([1.0, 2.0], level=1.0)
    with pytest.raises(ValueError, match="x must hold"):
        stats.iqm([])


@pytest.mark.parametrize("a,b", [([1.0, 2.0, 3.5], [2.0, 5.0, 6.0, 9.0]), ([10.0, 10.5], [0.0, 30.0, 1.0, 2.0, 3.0]),
                                 ([5.0, 1.0, 4.0, 4.5, 2.0], [3.0, 3.1, 2.9])])
def test_welch_degrees_of_freedom_match_scipy(a, b):
    # scipy >= 1.11 returns Welch's df with the test; the report's "more seeds" flag and the dof column
    # use stats.welch_test's own value, so it is checked here directly
    ref = st.ttest_ind(a, b, equal_var=False)
    w = stats.welch_test(a, b)
    assert w["dof"] == pytest.approx(float(ref.df), rel=1e-12)
    assert w["t"] == pytest.approx(ref.statistic, rel=1e-12) and w["p"] == pytest.approx(ref.pvalue, rel=1e-12)


# ---- balanced_iqm computed directly, against the algorithm it replaced ---------------------------------
def reference_balanced_iqm(tasks):
    """The earlier ``balanced_iqm``: every task's runs repeated up to the least common multiple L of the
    counts (as int64 counts), the IQM of the T L values as an exact weighted trim of the sorted runs.
    It overflows int64 once L T does (nine tasks of 101-139 runs)."""
    sizes = [x.shape[-1] for x in tasks]
    values = np.concatenate(tasks, axis=-1)
    if len(set(sizes)) == 1:
        n = values.shape[-1]
        k = n // 4
        return np.sort(values, axis=-1)[..., k:n - k].mean(axis=-1)
    lcm = math.lcm(*sizes)
    m = lcm * len(sizes)
    k = m // 4
    counts = np.concatenate([np.full(n, lcm // n, dtype=np.int64) for n in sizes])
    order = np.argsort(values, axis=-1, kind="stable")
    v, c = np.take_along_axis(values, order, axis=-1), counts[order]
    upper = np.cumsum(c, axis=-1)
    kept = np.clip(np.minimum(upper, m - k) - np.maximum(upper - c, k), 0, None)
    return (v * kept).sum(axis=-1) / (m - 2 * k)


def exact_balanced_iqm(tasks) -> Fraction:
    """The weighted trim in rational arithmetic: run weight 1/n_t, floor(L T / 4) / L cut off each end."""
    sizes = [len(x) for x in tasks]
    L, T = math.lcm(*sizes), len(sizes)
    cut = Fraction((L * T) // 4, L)
    runs = sorted((Fraction(float(v)), Fraction(1, n)) for x, n in zip(tasks, sizes) for v in x)
    total, below, acc = Fraction(T), Fraction(0), Fraction(0)
    for v, w in runs:
        kept = max(min(below + w, total - cut) - max(below, cut), Fraction(0))
        acc += v * kept
        below += w
    return acc / (total - 2 * cut)


# values from a small set, so that ties (also across tasks and at the quarter boundaries) are common
_VALUE = hs.one_of(hs.integers(-3, 3).map(float), hs.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False))


@pytest.mark.bitwise
@settings(max_examples=400)
@given(sizes=hs.lists(hs.integers(1, 24), min_size=1, max_size=6), data=hs.data())
def test_balanced_iqm_is_the_earlier_algorithm_to_the_bit_for_any_counts(sizes, data):
    """Equal counts (the pooled IQM) and unequal ones: the same floats as the repeated-runs algorithm,
    which does the same operations on the same arrays (one product per run, one sum in sorted order,
    one division), so equality holds on any machine."""
    tasks = [np.array(data.draw(hs.lists(_VALUE, min_size=n, max_size=n))) for n in sizes]
    got, ref = stats.balanced_iqm(tasks), float(reference_balanced_iqm(tasks))
    assert got == ref or (got != got and ref != ref), (sizes, got, ref)
    assert np.signbit(got) == np.signbit(ref)


@pytest.mark.bitwise
@settings(max_examples=60)
@given(sizes=hs.lists(hs.integers(1, 12), min_size=2, max_size=5), seed=hs.integers(0, 2**16))
def test_balanced_iqm_of_bootstrap_resamples_is_the_earlier_algorithm_to_the_bit(sizes, seed):
    rng = np.random.default_rng(seed)
    tasks = [rng.integers(-2, 3, size=n).astype(float) + rng.choice([0.0, 0.5], size=n) for n in sizes]
    ix = stats.stratified_bootstrap_indices(sizes, 300, seed)
    resamples = [x[i] for x, i in zip(tasks, ix)]
    np.testing.assert_array_equal(stats._balanced_iqm_last_axis(resamples), reference_balanced_iqm(resamples))
    r = stats.iqm_ci(tasks, n_resamples=300, seed=seed)
    assert r["iqm"] == float(reference_balanced_iqm(tasks))


def test_balanced_iqm_takes_counts_whose_least_common_multiple_passes_int64():
    rng = np.random.default_rng(11)
    tasks = [rng.normal(size=n) for n in (101, 103, 107, 109, 113, 127, 131, 137, 139)]
    assert math.lcm(*[x.size for x in tasks]) * len(tasks) > np.iinfo(np.int64).max
    with pytest.raises(OverflowError):
        reference_balanced_iqm(tasks)                    # what the repeated-runs algorithm did
    got = stats.balanced_iqm(tasks)
    assert got == pytest.approx(float(exact_balanced_iqm(tasks)), rel=1e-13, abs=1e-15)
    r = stats.iqm_ci(tasks, n_resamples=200, seed=0)
    assert r["iqm"] == got and r["ci"][0] <= got <= r["ci"][1]


@settings(max_examples=100)
@given(sizes=hs.lists(hs.integers(1, 9), min_size=2, max_size=4), seed=hs.integers(0, 2**16))
def test_balanced_iqm_is_the_weighted_trim_in_exact_arithmetic(sizes, seed):
    rng = np.random.default_rng(seed)
    tasks = [rng.integers(-3, 4, size=n).astype(float) for n in sizes]
    assert stats.balanced_iqm(tasks) == pytest.approx(float(exact_balanced_iqm(tasks)), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("call, message", [
    (lambda: stats.iqm_ci([[1.0, 2.0]], n_resamples=True), "n_resamples must be an integer >= 1, got True"),
    (lambda: stats.iqm_ci([[1.0, 2.0]], n_resamples=0), "n_resamples must be an integer >= 1, got 0"),
    (lambda: stats.iqm_ci([[1.0, 2.0]], n_resamples=2.5), "n_resamples must be an integer >= 1, got 2.5"),
    (lambda: stats.iqm_ci([[1.0, 2.0]], seed=-1), "seed must be an integer >= 0, got -1"),
    (lambda: stats.iqm_ci([[1.0, 2.0]], level=1.5), r"level must be a number in \(0, 1\), got 1.5"),
    (lambda: stats.iqm_ci([[1.0, 2.0]], level="0.9"), "level must be a number"),
    (lambda: stats.iqm_ci([[1.0, 2.0]], indices=[np.array([[0.0, 1.0]])]), r"indices\[0\] must be .* integer"),
    (lambda: stats.iqm_ci([[1.0, 2.0]], indices=np.array([[[0, 1]]])), "indices must be a list"),
    (lambda: stats.probability_of_improvement_ci([[1.0]], [[2.0]], n_resamples=False), "n_resamples"),
    (lambda: stats.probability_of_improvement_ci([[1.0]], [[2.0]], indices=[1]), "indices must be a pair"),
    (lambda: stats.performance_profile_band([[1.0]], [0.5], n_resamples=True), "n_resamples"),
    (lambda: stats.stratified_bootstrap_indices([2, 2.5], 3, 0), r"sizes\[1\] must be an integer >= 1, got 2.5"),
    (lambda: stats.stratified_bootstrap_indices([2, True], 3, 0), r"sizes\[1\] must be an integer >= 1"),
    (lambda: stats.stratified_bootstrap_indices([], 3, 0), "sizes must be a non-empty list"),
    (lambda: stats.balanced_iqm(np.ones((3, 4))), "samples must be a non-empty list of per-task samples"),
    (lambda: stats.balanced_iqm([[1.0], []]), r"samples\[1\] must hold at least one run"),
    (lambda: stats.balanced_iqm([[1.0], [[2.0]]]), r"samples\[1\] must be a 1-d sample"),
    (lambda: stats.balanced_iqm([[1.0], [np.inf]]), r"samples\[1\] must hold finite numbers"),
    (lambda: stats.iqm(["1", "2"]), "x must be a number or an array of numbers"),
    (lambda: stats.iqm([True, False]), "x must be a number or an array of numbers"),
    (lambda: stats.summary([1.0, 1j]), "x must be a number or an array of numbers"),
    (lambda: stats.mean_and_se(np.ones((2, 3)), axis=2), r"axis must be an integer in \[-2, 1\], got 2"),
    (lambda: stats.mean_and_se(np.ones((2, 3)), axis=True), "axis must be an integer"),
    (lambda: stats.confidence_interval([1.0, 2.0], level=0), r"level must be a number in \(0, 1\)"),
    (lambda: stats.t_critical(0.0), "dof must be a number > 0, got 0.0"),
    (lambda: stats.t_critical(3.0, level=float("nan")), "level must be a number"),
    (lambda: stats.performance_profile([[1.0]], [np.nan]), "taus must be a non-empty 1-d array"),
    (lambda: stats.welch_test([1.0, np.nan], [1.0, 2.0]), "a must hold finite numbers"),
    (lambda: stats.paired_difference([1.0, 2.0], [1.0]), "paired samples of the same length"),
])
def test_statistics_refuse_bad_inputs_in_one_line(call, message):
    with pytest.raises(ValueError, match=message) as exc:
        call()
    assert "\n" not in str(exc.value)
