"""DivergenceMonitor: non-finite values (inf included) are caught with or without a magnitude bound."""
import math

import numpy as np

from rvf_tabular.errors import DivergenceMonitor, beyond_bound, divergence_bound


def test_inf_and_nan_are_bad_rows_even_without_a_bound():
    m = DivergenceMonitor("td", 4, "mark")
    assert m.bound == math.inf
    state = np.array([[1.0, 2.0], [np.inf, 0.0], [-np.inf, 1.0], [np.nan, 1.0]])
    assert m.bad_rows(state).tolist() == [False, True, True, True]


def test_a_bound_marks_large_finite_values_and_beyond_bound_dates_them():
    with divergence_bound(10.0):
        m = DivergenceMonitor("td", 2, "mark")
    assert m.bad_rows(np.array([[9.9], [10.5]])).tolist() == [False, True]
    W = np.array([[[0.0], [1.0], [11.0], [np.inf]], [[0.0], [1.0], [2.0], [3.0]]])   # (B, E + 1, F)
    assert beyond_bound(W, np.array([-1, -1]), 10.0).tolist() == [1, -1]            # snapshot 2 = after episode 1


def test_one_bad_entry_in_a_large_block_is_found_and_a_good_block_has_none():
    rng = np.random.default_rng(0)
    state = rng.normal(size=(500, 21)) * 1e3
    for bound, bad in ((math.inf, np.nan), (math.inf, -np.inf), (1e4, 1e4 + 1.0), (1e4, np.nan)):
        m = DivergenceMonitor("td", 500, "mark", bound=bound)
        assert not m.bad_rows(state).any()
        s = state.copy()
        s[317, 5] = bad
        assert np.flatnonzero(m.bad_rows(s)).tolist() == [317]
    m = DivergenceMonitor("td", 2, "mark", bound=2.0)
    assert m.bad_rows(np.array([[2.0, -2.0], [0.0, 2.0]])).tolist() == [False, False]   # the bound itself is fine
    assert m.bad_rows(np.zeros((0, 3))).tolist() == []                                   # no rows: none bad
