"""theory.operator: T^beta = b + M V, exact (closed form / enumeration) against Monte Carlo and by hand."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from theory.markov import random_ergodic_chains, stationary_distribution
from theory.operator import past_value_matrix, rtd_operator

SEEDS = st.integers(0, 2**32 - 1)


def _instance(seed, n=3, beta_low=0.3, batch=None):
    rng = np.random.default_rng(seed)
    B = 1 if batch is None else batch
    P = random_ergodic_chains(B, n, rng, concentration=0.7)
    r = rng.uniform(1.0, 1.25, (B, n))
    beta = rng.uniform(beta_low, 1.0, (B, n))
    return (P[0], r[0], beta[0]) if batch is None else (P, r, beta)


@settings(max_examples=25)
@given(SEEDS, st.integers(2, 6), st.floats(0.0, 0.99))
def test_c0_beta1_is_exactly_the_bellman_operator(seed, n, gamma):
    P, r, _ = _instance(seed, n)
    op = rtd_operator(P, r, np.ones(n), gamma, C=0.0)
    np.testing.assert_allclose(op.M, gamma * P, atol=1e-12)
    np.testing.assert_allclose(op.b, r, atol=1e-12)
    assert op.updated.all()


@settings(max_examples=25)
@given(SEEDS, st.sampled_from([0.0, 0.1, 0.3, 0.5, 0.7]), st.floats(0.0, 0.95))
def test_constant_value_maps_as_the_affine_form_says(seed, C, gamma):
    # V^beta_t of a constant V is that constant, so T(V + k 1) = T V + gamma k 1: rows of M sum to gamma.
    P, r, beta = _instance(seed, 4, beta_low=max(C, 0.2), batch=3)
    op = rtd_operator(P, r, beta, gamma, C)
    np.testing.assert_allclose(op.M.sum(-1), gamma, atol=1e-11)
    V = np.random.default_rng(seed).uniform(0, 3, (3, 4))
    np.testing.assert_allclose(op.apply(V + 2.5), op.apply(V) + gamma * 2.5, atol=1e-10)


def test_hand_computed_two_state_chain_lag0_regime():
    # i.i.d. uniform chain, beta = (1, 0.6), C = 0.55: only lag 0 passes (0.6 * 0.4 < 0.55).
    # E[V^beta_{t-1}] = x V0 + (1-x) V1 with x = 0.5 + 0.5 * 0.4 x  =>  x = 0.625, so H = [[.625, .375]] * 2.
    # M = gamma P + diag(1-beta)(I - H): row 0 = [.25, .25]; row 1 = [.25, .25] + 0.4 ([0, 1] - H) = [0, .5].
    P = np.full((2, 2), 0.5)
    beta = np.array([1.0, 0.6])
    r = np.array([1.0, 2.0])
    np.testing.assert_allclose(past_value_matrix(P, beta), [[0.625, 0.375], [0.625, 0.375]], atol=1e-14)
    op = rtd_operator(P, r, beta, 0.5, C=0.55)
    np.testing.assert_allclose(op.M, [[0.25, 0.25], [0.0, 0.5]], atol=1e-14)
    np.testing.assert_allclose(op.b, r, atol=1e-14)
    assert op.n_paths == 2


def test_states_below_threshold_are_reported_never_updated_not_invented():
    P = np.full((2, 2), 0.5)
    op = rtd_operator(P, [1.0, 2.0], [1.0, 0.5], 0.5, C=0.6)
    assert op.never_updated == [1]
    assert np.isnan(op.M[1]).all() and np.isnan(op.b[1])
    np.testing.assert_allclose(op.M[0], [0.25, 0.25])
    mc = rtd_operator(P, [1.0, 2.0], [1.0, 0.5], 0.5, C=0.6, method="monte_carlo", seed=1, n_steps=2000)
    assert mc.never_updated == [1] and np.isnan(mc.M[1]).all()


@settings(max_examples=12)
@given(SEEDS, st.sampled_from([0.0, 0.15, 0.3, 0.45, 0.7]))
def test_exact_and_monte_carlo_agree_within_monte_carlo_error(seed, C):
    P, r, beta = _instance(seed, 3, beta_low=max(C, 0.25))
    ex = rtd_operator(P, r, beta, 0.6, C)
    mc = rtd_operator(P, r, beta, 0.6, C, method="monte_carlo", seed=seed, n_steps=100_000, n_batches=40)
    assert (ex.updated == mc.updated).all()
    # 5 batch-means standard errors (+ rounding floor where the estimate has zero variance, e.g. b = r).
    assert np.all(np.abs(ex.M - mc.M) <= 5 * mc.stderr_M + 1e-9)
    assert np.all(np.abs(ex.b - mc.b) <= 5 * mc.stderr_b + 1e-9)
    assert np.all(np.abs(mc.weight - ex.weight) <= 5 * mc.stderr_weight)


@settings(max_examples=10)
@given(SEEDS)
def test_enumeration_approaches_closed_form_as_c_goes_to_zero(seed):
    # Leaving out eligibility mass Z_0 - Z_C changes each row by at most 2 (1 + gamma) (Z_0 - Z_C) / Z_0 in l1.
    P, r, beta = _instance(seed, 3, beta_low=0.5)
    gamma = 0.7
    exact0 = rtd_operator(P, r, beta, gamma, 0.0)
    for C in (1e-2, 1e-4):
        op = rtd_operator(P, r, beta, gamma, C)
        missing = (exact0.weight - op.weight) / exact0.weight
        assert np.all(missing >= -1e-14)
        assert np.all(np.abs(op.M - exact0.M).sum(-1) <= 2 * (1 + gamma) * missing + 1e-12)
        assert np.all(np.abs(op.b - exact0.b) <= 2 * 1.25 * missing + 1e-12)


@settings(max_examples=20)
@given(SEEDS, st.floats(0.51, 1.0))
def test_above_one_half_only_lag_zero_counts(seed, C):
    # C > 1/2 and beta >= C: M = gamma P + diag(1 - beta)(I - H) and b = r.
    P, r, beta = _instance(seed, 4, beta_low=C)
    op = rtd_operator(P, r, beta, 0.5, C)
    H = past_value_matrix(P, beta)
    np.testing.assert_allclose(op.M, 0.5 * P + (1 - beta)[:, None] * (np.eye(4) - H), atol=1e-12)
    np.testing.assert_allclose(op.b, r, atol=1e-12)
    np.testing.assert_allclose(H.sum(-1), 1.0, atol=1e-12)
    assert (H >= -1e-15).all()


@settings(max_examples=20)
@given(SEEDS, st.floats(0.01, 1.0), st.floats(0.0, 0.95))
def test_row_norm_never_exceeds_gamma_plus_two_one_minus_c(seed, C, gamma):
    # Each sampled target e_s + gamma e_{s'} - coef(V^beta) has l1 norm <= gamma + 2 (1 - c), c >= C.
    P, r, beta = _instance(seed, 4, beta_low=max(C, 0.2), batch=4)
    op = rtd_operator(P, r, beta, gamma, C)
    assert np.all(np.abs(op.M).sum(-1) <= gamma + 2 * (1 - C) + 1e-12)


def test_batch_equals_one_by_one():
    P, r, beta = _instance(7, 3, batch=3)
    for C in (0.0, 0.35):
        batch = rtd_operator(P, r, beta, 0.5, C)
        for i in range(3):
            one = rtd_operator(P[i], r[i], beta[i], 0.5, C)
            np.testing.assert_allclose(batch.M[i], one.M, atol=1e-14)
            np.testing.assert_allclose(batch.b[i], one.b, atol=1e-14)


def test_monte_carlo_is_bit_identical_for_the_same_seed():
    P, r, beta = _instance(3, 3)
    a = rtd_operator(P, r, beta, 0.5, 0.2, method="monte_carlo", seed=11, n_steps=5000)
    b = rtd_operator(P, r, beta, 0.5, 0.2, method="monte_carlo", seed=11, n_steps=5000)
    assert np.array_equal(a.M, b.M) and np.array_equal(a.stderr_M, b.stderr_M)


def test_stationary_distribution_is_invariant():
    P, _, _ = _instance(5, 5)
    pi = stationary_distribution(P)
    np.testing.assert_allclose(pi @ P, pi, atol=1e-14)


GOOD_P = np.array([[0.5, 0.5], [0.3, 0.7]])


@pytest.mark.parametrize("kwargs,word", [
    (dict(P=[[0.5, 0.6], [0.3, 0.7]]), "P must be row-stochastic"),
    (dict(P=[[1.2, -0.2], [0.3, 0.7]]), "P must be non-negative"),
    (dict(P=[[1.0, 0.0], [0.3, 0.7]]), "P must be an ergodic chain: it is not irreducible"),
    (dict(P=[[0.0, 1.0], [1.0, 0.0]]), "P must be an ergodic chain: it is periodic with period 2"),
    (dict(P=np.ones((2, 3)) / 3), "P must be a square matrix"),
    (dict(beta=[0.0, 0.5]), "beta must be in \\(0, 1\\]"),
    (dict(beta=[1.5, 0.5]), "beta must be in \\(0, 1\\]"),
    (dict(beta=[0.5, 0.5, 0.5]), "beta must have shape"),
    (dict(r=[1.0]), "r must have shape"),
    (dict(r=[1.0, np.nan]), "r must be finite"),
    (dict(C=-0.1), "C must be a number in \\[0, 1\\]"),
    (dict(C=1.5), "C must be a number in \\[0, 1\\]"),
    (dict(gamma=1.0), "gamma must be a number in \\[0, 1\\)"),
    (dict(gamma="0.5"), "gamma must be a number in \\[0, 1\\)"),
    (dict(gamma=np.array([0.5])), "gamma must be a number in \\[0, 1\\)"),
    (dict(gamma=np.array(0.5 + 0j)), "gamma must be a number in \\[0, 1\\)"),
    (dict(C=True), "C must be a number in \\[0, 1\\]"),
    (dict(method="mc"), "method must be"),
])
def test_bad_input_raises_one_line_value_error_naming_the_argument(kwargs, word):
    args = dict(P=GOOD_P, r=[1.0, 1.1], beta=[0.9, 0.8], gamma=0.5, C=0.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=word) as exc:
        rtd_operator(args.pop("P"), args.pop("r"), args.pop("beta"), args.pop("gamma"), **args)
    assert "\n" not in str(exc.value)


def test_numpy_scalars_and_0d_arrays_are_valid_gamma_and_c():
    r, beta = [1.0, 1.1], [0.9, 0.3]
    want = rtd_operator(GOOD_P, r, beta, 0.5, C=0.4)
    for gamma, C in ((np.array(0.5), 0.4), (np.float32(0.5), np.array(0.4)), (0.5, np.float64(0.4))):
        np.testing.assert_array_equal(rtd_operator(GOOD_P, r, beta, gamma, C=C).M, want.M)


def test_too_many_paths_is_an_error_not_a_hang():
    P, r, beta = _instance(1, 4, beta_low=0.02)
    with pytest.raises(ValueError, match="max_paths"):
        rtd_operator(P, r, beta, 0.5, C=1e-6, max_paths=10_000)
