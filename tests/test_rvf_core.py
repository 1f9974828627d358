"""The RVF core (rvf_tabular.core.rvf): the functions R-PPO will call give the same floats as its own today."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular.core import rvf

rppo = pytest.importorskip("rvf_tabular.deep.rppo")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sigmoid_matches_rppo_bit_for_bit_and_keeps_the_dtype(dtype):
    x = np.random.default_rng(0).standard_normal(1000).astype(dtype) * 40
    np.testing.assert_array_equal(rvf.sigmoid(x), rppo.sigmoid(x))
    assert rvf.sigmoid(x).dtype == dtype and rvf.sigmoid(np.arange(3)).dtype == np.float64


@settings(max_examples=25)
@given(seed=st.integers(0, 2**31 - 1), T=st.integers(1, 30), n=st.integers(1, 6),
       f32=st.booleans())
def test_window_forward_and_backward_match_rppo_bit_for_bit(seed, T, n, f32):
    rng = np.random.default_rng(seed)
    dt = np.float32 if f32 else np.float64
    idx = rng.integers(0, T, size=8)
    K, active = rvf.window_indices(idx, n)
    K2, active2 = rppo.window_indices(idx, n)
    np.testing.assert_array_equal(K, K2)
    np.testing.assert_array_equal(active, active2)
    beta = rng.random((n, 8)).astype(dt)
    start = rng.random((n, 8)) < 0.2
    v = rng.standard_normal((n, 8)).astype(dt)
    vb0 = rng.standard_normal(8).astype(dt)
    g = rng.standard_normal(8).astype(dt)
    a, c = rvf.rvf_window_coefficients(beta, start, active)
    a2, c2 = rppo.rvf_window_coefficients(beta, start, active)
    np.testing.assert_array_equal(a, a2)
    np.testing.assert_array_equal(c, c2)
    vb, prev = rvf.rvf_window_forward(v, a, c, vb0)
    vb2, prev2 = rppo.rvf_window_forward(v, a, c, vb0)
    np.testing.assert_array_equal(vb, vb2)
    np.testing.assert_array_equal(prev, prev2)
    for x, y in zip(rvf.rvf_window_backward(g, v, a, c, beta, start, active, prev),
                    rppo.rvf_window_backward(g, v, a, c, beta, start, active, prev)):
        np.testing.assert_array_equal(x, y)
        assert x.dtype == y.dtype


@pytest.mark.bitwise
@settings(max_examples=25)
@given(seed=st.integers(0, 2**31 - 1), T=st.integers(1, 40))
def test_online_recursion_matches_rppo_and_a_batch_matches_each_stream(seed, T):
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows."""
    rng = np.random.default_rng(seed)
    v, beta = rng.standard_normal((3, T)), rng.random((3, T))
    start = rng.random((3, T)) < 0.2
    prev = rng.standard_normal(3)
    batch = rvf.rvf_online(v, beta, start, prev)
    for b in range(3):
        one = rvf.rvf_online(v[b], beta[b], start[b], prev[b])
        np.testing.assert_array_equal(one, rppo.rvf_online(v[b], beta[b], start[b], prev[b]))
        np.testing.assert_array_equal(batch[b], one)


def test_online_recursion_on_a_hand_computed_stream():
    v = np.array([1.0, 2.0, 4.0, 8.0])
    beta = np.array([0.5, 0.5, 0.25, 0.5])
    start = np.array([False, False, True, False])
    # vb_-1 = 3: 0.5*1 + 0.5*3 = 2; 0.5*2 + 0.5*2 = 2; reset: 4; 0.5*8 + 0.5*4 = 6
    np.testing.assert_array_equal(rvf.rvf_online(v, beta, start, 3.0), [2.0, 2.0, 4.0, 6.0])
    with pytest.raises(ValueError, match="must share one shape"):
        rvf.rvf_online(v, beta[:3], start)


@pytest.mark.bitwise
def test_index_trace_step_equals_the_one_hot_trace_step_exactly():
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows. Multiplying by a one-hot row is a copy or an
    exact zero."""
    rng = np.random.default_rng(3)
    e = rng.random((5, 4))
    s = rng.integers(0, 4, 5)
    beta = rng.random(5)
    ref = rvf.rvf_trace_step(e, np.eye(4)[s], beta)
    np.testing.assert_array_equal(rvf.rvf_trace_step_index(e.copy(), s, beta), ref)
