"""rvf_tabular.stats: the standard error is scipy.stats.sem's float, and a summary needs no scipy."""
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import stats as scipy_stats

from rvf_tabular import stats

samples = st.lists(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False), min_size=2, max_size=300)


@settings(max_examples=300, deadline=None)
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


def test_mean_and_se_and_the_tests_still_use_scipy():
    x = np.arange(12.0).reshape(4, 3) ** 1.5
    m, se = stats.mean_and_se(x, axis=0)
    np.testing.assert_array_equal(se, scipy_stats.sem(x, axis=0, ddof=1))
    assert stats.t_critical(10) == float(scipy_stats.t.ppf(0.975, 10))


def test_a_summary_does_not_import_scipy_stats():
    code = ("import sys; from rvf_tabular import stats; s = stats.summary([1.0, 2.0, 4.0]); "
            "print('scipy.stats' in sys.modules, s['se'] is not None)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"]
