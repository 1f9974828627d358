"""DivergenceMonitor: non-finite values (inf included) are caught with or without a magnitude bound."""
import math

import numpy as np

from rvf_tabular.core.errors import DivergenceMonitor, beyond_bound, divergence_bound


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


def test_entries_that_need_only_be_finite_are_not_held_to_the_bound():
    m = DivergenceMonitor("rtd", 4, "mark", bound=10.0)
    state = np.array([[1.0, 500.0], [11.0, 0.0], [1.0, np.nan], [1.0, -np.inf]])   # (theta, omega) per row
    assert m.bad_rows(state).tolist() == [True, True, True, True]
    assert m.bad_rows(state, finite_only=1).tolist() == [False, True, True, True]


def test_the_rtd_episode_driver_holds_theta_to_the_bound_and_omega_only_to_finiteness():
    from rvf_tabular.processes.envs import y_chain
    from rvf_tabular.learners.rtd import rtd
    from rvf_tabular.processes.sampling import sample_episodes, seed_streams

    mdp = y_chain()
    eps = sample_episodes(mdp, seed_streams(0, 3), 4)
    phi = np.eye(mdp.n_states + 1)[:, : mdp.n_states]
    with divergence_bound(20.0):   # a saturated beta (omega far beyond the bound) is not a blow-up
        out = rtd(eps, phi, alpha=0.1, alpha_beta=0.1, omega0=1e3, on_divergence="mark")
        assert (out.diverged_at == -1).all() and np.abs(out.extras["omega"]).max() > 20
        out = rtd(eps, phi, w0=50.0, alpha=0.0, alpha_beta=0.1, on_divergence="mark")   # theta beyond it is
        assert (out.diverged_at == 0).all()
