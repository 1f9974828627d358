"""rvf_tabular.core.stats: the standard error and the t quantile are scipy.stats' floats, computed without importing
scipy.stats (only the paired and Welch tests need it)."""
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import stats as scipy_stats

from rvf_tabular.core import stats

samples = st.lists(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False), min_size=2, max_size=300)


@settings(max_examples=100, deadline=None)
@given(samples)
def test_standard_error_is_scipy_sem_bit_for_bit(x):
    assert stats.standard_error(x) == float(scipy_stats.sem(np.asarray(x)))
    assert stats.summary(x)["se"] == float(scipy_stats.sem(np.asarray(x)))


def test_standard_error_on_experiment_sized_samples():
    rng = np.random.default_rng(0)
    for n in (2, 3, 10, 25, 100, 1000, 4097):
        for _ in range(20):
            x = rng.standard_normal(n) * rng.uniform(1e-3, 1e3) + rng.uniform(-5, 5)
            assert stats.standard_error(x) == float(scipy_stats.sem(x))
    assert stats.standard_error([1.0]) is None
    with pytest.raises(ValueError, match="finite"):
        stats.standard_error([1.0, np.nan])


def test_mean_and_se_is_scipy_sem_bit_for_bit_along_any_axis():
    rng = np.random.default_rng(1)
    for _ in range(300):
        shape = tuple(int(s) for s in rng.integers(2, 9, size=int(rng.integers(1, 4))))
        x = rng.standard_normal(shape) * rng.uniform(1e-3, 1e3) + rng.uniform(-3, 3)
        for axis in range(-x.ndim, x.ndim):
            m, se = stats.mean_and_se(x, axis=axis)
            ref = scipy_stats.sem(x, axis=axis, ddof=1)
            assert np.shape(se) == np.shape(ref) and np.array_equal(se, ref)
            np.testing.assert_array_equal(m, x.mean(axis=axis))
    assert stats.mean_and_se(np.ones((1, 3)))[1] is None


def test_t_quantiles_are_scipy_t_ppf_bit_for_bit():
    rng = np.random.default_rng(2)
    for dof in [1, 2, 3, 9, 24, 99, 1000, *rng.uniform(0.5, 300, 200)]:
        for level in (0.05, 0.01, 0.1, *rng.uniform(0.001, 0.999, 3)):
            assert stats.t_critical(dof, level) == float(scipy_stats.t.ppf(1.0 - level / 2.0, dof))
    x = rng.standard_normal(25)
    lo, hi = stats.confidence_interval(x, 0.95)
    half = float(scipy_stats.t.ppf(0.975, 24)) * float(scipy_stats.sem(x))
    assert (lo, hi) == (float(x.mean() - half), float(x.mean() + half))


def test_the_paired_and_welch_tests_use_scipy_stats():
    x, y = np.array([1.0, 2.0, 4.0, 7.0]), np.array([0.5, 2.5, 3.0, 5.0])
    assert stats.paired_difference(x, y)["p"] == float(scipy_stats.ttest_rel(x, y).pvalue)
    assert stats.welch_test(x, y)["p"] == float(scipy_stats.ttest_ind(x, y, equal_var=False).pvalue)


def test_summaries_and_intervals_do_not_import_scipy_stats():
    code = ("import sys; from rvf_tabular.core import stats; x = [1.0, 2.0, 4.0]; s = stats.summary(x); "
            "stats.confidence_interval(x); stats.mean_and_se([x, x]); stats.t_critical(5); "
            "print('scipy.stats' in sys.modules, s['se'] is not None)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"]
