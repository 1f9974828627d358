"""The return functions against hand-computed vectors and their defining sums."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular.returns import discounted_returns, gae, lambda_returns, n_step_returns


def test_lambda_returns_hand_computed_vector():
    r = np.array([1.0, 0.0, 2.0])
    d = np.array([0.5, 0.5, 0.0])
    v = np.array([4.0, 8.0, 100.0])
    lam = 0.5
    # Backwards by hand: G2 = 2; G1 = 0 + .5(.5*8 + .5*2) = 2.5; G0 = 1 + .5(.5*4 + .5*2.5) = 2.625
    np.testing.assert_allclose(lambda_returns(r, d, v, lam), [2.625, 2.5, 2.0], rtol=0, atol=1e-15)


def test_lambda_zero_is_one_step_and_one_is_monte_carlo():
    rng = np.random.default_rng(0)
    r, v = rng.standard_normal((3, 7)), rng.standard_normal((3, 7))
    d = np.full((3, 7), 0.9)
    d[:, -1] = 0.0
    np.testing.assert_allclose(lambda_returns(r, d, v, 0.0), r + d * v, atol=1e-14)
    mc = np.zeros_like(r)
    for t in range(7):
        acc, disc = 0.0, 1.0
        for k in range(t, 7):
            acc = acc + disc * r[:, k]
            disc = disc * d[:, k]
        mc[:, t] = acc
    np.testing.assert_allclose(lambda_returns(r, d, v, 1.0), mc, atol=1e-13)
    np.testing.assert_allclose(discounted_returns(r, d), mc, atol=1e-13)


def _explicit_lambda_return(r, d, v, lam, t):
    """G^lambda_t = (1-lam) sum_{n=1}^{T-t-1} lam^{n-1} G_{t:t+n} + lam^{T-t-1} G_{t:T} (constant lam)."""
    T = len(r)

    def n_step(n):
        acc, disc = 0.0, 1.0
        for k in range(t, t + n):
            acc += disc * r[k]
            disc *= d[k]
        return acc + disc * v[t + n - 1]
    m = T - t
    total = sum((1 - lam) * lam ** (n - 1) * n_step(n) for n in range(1, m))
    return total + lam ** (m - 1) * n_step(m)


@settings(max_examples=60)
@given(T=st.integers(1, 8), lam=st.floats(0.0, 1.0), gamma=st.floats(0.0, 1.0), seed=st.integers(0, 2**31))
def test_lambda_return_recursion_equals_weighted_sum_of_n_step_returns(T, lam, gamma, seed):
    rng = np.random.default_rng(seed)
    r, v = rng.standard_normal(T), rng.standard_normal(T)
    d = np.full(T, gamma)
    got = lambda_returns(r, d, v, lam)
    want = [_explicit_lambda_return(r, d, v, lam, t) for t in range(T)]
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


def test_per_step_lambda_matches_scalar_lambda_and_batch_axes():
    rng = np.random.default_rng(1)
    r, v = rng.standard_normal((2, 3, 5)), rng.standard_normal((2, 3, 5))
    d = np.full((2, 3, 5), 0.8)
    np.testing.assert_array_equal(lambda_returns(r, d, v, np.full(5, 0.3)), lambda_returns(r, d, v, 0.3))
    np.testing.assert_array_equal(lambda_returns(r, d, v, 0.3)[1, 2], lambda_returns(r[1, 2], d[1, 2], v[1, 2], 0.3))


def test_n_step_returns_hand_computed():
    r = np.array([1.0, 2.0, 3.0])
    d = np.array([0.5, 0.5, 0.5])
    v = np.array([10.0, 20.0, 30.0])
    # n=2: G0 = 1 + .5*2 + .25*20 = 7; G1 = 2 + .5*3 + .25*30 = 11; G2 = 3 + .5*30 = 18 (truncated)
    np.testing.assert_allclose(n_step_returns(r, d, v, 2), [7.0, 11.0, 18.0])
    np.testing.assert_allclose(n_step_returns(r, d, v, 1), r + d * v)


def test_gae_hand_computed_and_lambda_one_is_return_minus_value():
    r = np.array([1.0, 1.0])
    d = np.array([0.9, 0.0])
    values = np.array([0.5, 0.2, 7.0])
    # delta0 = 1 + .9*.2 - .5 = .68; delta1 = 1 + 0 - .2 = .8; A1 = .8; A0 = .68 + .9*.5*.8 = 1.04
    np.testing.assert_allclose(gae(r, d, values, 0.5), [1.04, 0.8])
    G = discounted_returns(r, d, values[1:])
    np.testing.assert_allclose(gae(r, d, values, 1.0), G - values[:-1], atol=1e-14)


@pytest.mark.parametrize("lam", [-0.1, 1.5, np.nan])
def test_lambda_outside_unit_interval_is_rejected(lam):
    with pytest.raises(ValueError, match="lambda_"):
        lambda_returns(np.ones(3), np.ones(3), np.ones(3), lam)
