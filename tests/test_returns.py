"""The return functions against hand-computed vectors and their defining sums."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular.core.returns import TRUNCATIONS, discounted_returns, gae, lambda_returns, n_step_returns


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


@pytest.mark.bitwise
def test_per_step_lambda_matches_scalar_lambda_and_batch_axes():
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows."""
    rng = np.random.default_rng(1)
    r, v = rng.standard_normal((2, 3, 5)), rng.standard_normal((2, 3, 5))
    d = np.full((2, 3, 5), 0.8)
    np.testing.assert_array_equal(lambda_returns(r, d, v, np.full(5, 0.3)), lambda_returns(r, d, v, 0.3))
    np.testing.assert_array_equal(lambda_returns(r, d, v, 0.3)[1, 2], lambda_returns(r[1, 2], d[1, 2], v[1, 2], 0.3))


def test_n_step_returns_hand_computed():
    r = np.array([1.0, 2.0, 3.0])
    v = np.array([10.0, 20.0, 30.0])                         # V(s'_t): the next state's value
    flags = np.zeros(3, bool)
    # n=2: G0 = 1 + .5*2 + .25*20 = 7; G1 = 2 + .5*3 + .25*30 = 11; G2 = 3 + .5*30 = 18 (truncated)
    np.testing.assert_allclose(n_step_returns(r, np.zeros(3), v, flags, None, 0.5, 2), [7.0, 11.0, 18.0])
    np.testing.assert_allclose(n_step_returns(r, np.zeros(3), v, flags, None, 0.5, 1), r + 0.5 * v)


def test_n_step_returns_of_a_rollout_with_termination_and_truncation():
    """n=None: to the end of the rollout, bootstrapped after its last step (A2C's targets), time last."""
    g = 0.5
    r = np.array([1.0, 2.0, 3.0, 4.0])
    v = np.array([10.0, 20.0, 30.0, 40.0])
    vn = np.array([0.0, 0.0, 6.0, 8.0])                      # V(s'_2) = 6 (final obs of step 2), V(s_4) = 8
    term = np.array([False, True, False, False])
    trunc = np.zeros(4, bool)
    # R3 = 4 + .5*8 = 8; R2 = 3 + .5*8 = 7; R1 = 2 (terminal); R0 = 1 + .5*2 = 2
    np.testing.assert_array_equal(n_step_returns(r, v, vn, term, trunc, g), [2.0, 2.0, 7.0, 8.0])
    trunc[2] = True
    np.testing.assert_array_equal(n_step_returns(r, v, vn, term, trunc, g, truncation="cut"), [2, 2, 30, 8])
    np.testing.assert_array_equal(n_step_returns(r, v, vn, term, trunc, g, truncation="bootstrap"),
                                  [2, 2, 3 + 0.5 * 6, 8])
    np.testing.assert_array_equal(n_step_returns(r, v, vn, term, trunc, g, truncation="terminate"), [2, 2, 3, 8])
    with pytest.raises(ValueError, match="truncation"):
        n_step_returns(r, v, vn, term, trunc, g, truncation="clip")
    with pytest.raises(ValueError, match="n must be a positive integer or None"):
        n_step_returns(r, v, vn, term, trunc, g, 0)


@pytest.mark.bitwise
@settings(max_examples=30)
@given(seed=st.integers(0, 2**31 - 1), T=st.integers(1, 12), n=st.integers(1, 14), gamma=st.floats(0.0, 1.0))
def test_n_step_returns_equal_the_windowed_sum_and_batch_axes(seed, T, n, gamma):
    """Bit-identical on any machine for the batch axes (elementwise, the same operations per element);
    the explicit sum of each window to rounding."""
    r, v, vn, term, trunc = _stream(seed, (3, T))
    for mode in TRUNCATIONS:
        got = n_step_returns(r, v, vn, term, trunc, gamma, n, mode)
        for b in range(3):
            np.testing.assert_array_equal(n_step_returns(r[b], v[b], vn[b], term[b], trunc[b], gamma, n, mode), got[b])
            for t in range(T):
                acc, disc, k = 0.0, 1.0, t
                while True:
                    if trunc[b, k] and not term[b, k] and mode == "cut":
                        acc += disc * v[b, k]
                        break
                    acc += disc * r[b, k]
                    if term[b, k] or (trunc[b, k] and mode == "terminate"):
                        break
                    if trunc[b, k] or k == min(t + n, T) - 1:
                        acc += disc * gamma * vn[b, k]
                        break
                    disc *= gamma
                    k += 1
                np.testing.assert_allclose(got[b, t], acc, rtol=1e-12, atol=1e-12)
        if n >= T:
            np.testing.assert_array_equal(n_step_returns(r, v, vn, term, trunc, gamma, None, mode), got)


def test_gae_hand_computed_and_lambda_one_is_return_minus_value():
    r = np.array([1.0, 1.0])
    d = np.array([0.9, 0.0])
    values = np.array([0.5, 0.2, 7.0])
    term = np.array([False, True])
    # delta0 = 1 + .9*.2 - .5 = .68; delta1 = 1 + 0 - .2 = .8; A1 = .8; A0 = .68 + .9*.5*.8 = 1.04
    np.testing.assert_allclose(gae(r, values[:-1], values[1:], term, None, 0.9, 0.5), [1.04, 0.8])
    G = discounted_returns(r, d, values[1:])
    np.testing.assert_allclose(gae(r, values[:-1], values[1:], term, None, 0.9, 1.0), G - values[:-1], atol=1e-14)


def gae_advantages_reference(rewards, values, next_values, terminated, truncated, gamma, lam, bootstrap_truncated=True):
    """A copy of the deep PPO's per-stream GAE loop as it was before ``returns.gae`` replaced it."""
    r = np.asarray(rewards, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    vn = np.asarray(next_values, dtype=np.float64)
    term = np.asarray(terminated, dtype=bool)
    done = term | np.asarray(truncated, dtype=bool)
    stop = done if not bootstrap_truncated else term
    delta = r + gamma * np.where(stop, 0.0, vn) - v
    carry = (gamma * lam) * (~done)
    adv = np.empty_like(delta)
    a = 0.0
    d, c = delta.tolist(), carry.tolist()
    out = [0.0] * len(d)
    for t in range(len(d) - 1, -1, -1):
        a = d[t] + c[t] * a
        out[t] = a
    adv[:] = out
    return adv


def _stream(seed, shape):
    rng = np.random.default_rng(seed)
    u = rng.random(shape)
    return (rng.standard_normal(shape), rng.standard_normal(shape), rng.standard_normal(shape),
            u < 0.1, (u >= 0.1) & (u < 0.2))


@pytest.mark.bitwise
@settings(max_examples=30)
@given(seed=st.integers(0, 2**31 - 1), T=st.integers(1, 40), gamma=st.floats(0.0, 1.0), lam=st.floats(0.0, 1.0))
def test_gae_is_bit_identical_to_the_deep_ppo_loop_in_bootstrap_and_terminate_modes(seed, T, gamma, lam):
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows. Both run the same backward recursion."""
    r, v, vn, term, trunc = _stream(seed, (3, T))
    for mode, boot in (("bootstrap", True), ("terminate", False)):
        batch = gae(r, v, vn, term, trunc, gamma, lam, truncation=mode)
        for b in range(3):
            ref = gae_advantages_reference(r[b], v[b], vn[b], term[b], trunc[b], gamma, lam, boot)
            np.testing.assert_array_equal(gae(r[b], v[b], vn[b], term[b], trunc[b], gamma, lam, mode), ref)
            np.testing.assert_array_equal(batch[b], ref)


@pytest.mark.bitwise
def test_gae_cut_mode_restarts_at_truncated_steps():
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows."""
    r = np.array([1.0, 2.0, 3.0, 4.0])
    v = np.array([0.5, 0.25, 1.0, 2.0])
    vn = np.array([0.25, 1.0, 9.0, 0.0])                     # step 2 truncated (next obs worth 9)
    term, trunc = np.array([False, False, False, True]), np.array([False, False, True, False])
    g, lam = 0.5, 0.5
    a3 = 4.0 - 2.0                                            # terminal: delta = r - V
    a2 = 0.0                                                  # truncated: advantage 0, return V(s_2)
    a1 = (2.0 + g * 1.0 - 0.25) + g * lam * a2
    a0 = (1.0 + g * 0.25 - 0.5) + g * lam * a1
    np.testing.assert_allclose(gae(r, v, vn, term, trunc, g, lam, "cut"), [a0, a1, a2, a3], rtol=1e-15)
    # "bootstrap" keeps the truncated step's own delta, bootstrapping on V(s'_2) = 9.
    np.testing.assert_allclose(gae(r, v, vn, term, trunc, g, lam)[2], 3.0 + g * 9.0 - 1.0, rtol=1e-15)
    r2, v2, vn2, term2, _ = _stream(1, (2, 9))
    no_trunc = np.zeros_like(term2)
    np.testing.assert_array_equal(gae(r2, v2, vn2, term2, no_trunc, 0.9, 0.8, "cut"),
                                  gae(r2, v2, vn2, term2, no_trunc, 0.9, 0.8))


@pytest.mark.parametrize("kwargs, message", [
    (dict(rewards=np.zeros(0)), "rewards must have a non-empty time axis"),
    (dict(values=np.zeros(4)), r"values must have the shape of rewards \(3,\)"),
    (dict(terminated=np.zeros(3)), "terminated must be a boolean array"),
    (dict(truncation="drop"), "truncation must be one of"),
    (dict(gamma=1.5), r"gamma must be a number in \[0, 1\]"),
    (dict(rewards=np.array([0.0, np.nan, 1.0])), "rewards must be finite"),
])
def test_gae_bad_input_names_the_argument(kwargs, message):
    args = dict(rewards=np.zeros(3), values=np.zeros(3), next_values=np.zeros(3), terminated=np.zeros(3, bool),
                truncated=None, gamma=0.9, lam=0.9)
    args.update(kwargs)
    truncation = args.pop("truncation", "bootstrap")
    with pytest.raises(ValueError, match=message):
        gae(**args, truncation=truncation)


@pytest.mark.parametrize("args, message", [
    ((np.zeros((2, 0)), np.zeros((2, 0)), np.zeros((2, 0))), "r_t must have a non-empty time axis"),
    ((np.ones(3), np.full(3, 5.0), np.ones(3)), r"discount_t must be in \[0, 1\]"),
    ((np.ones(3), np.full(3, -1.0), np.ones(3)), r"discount_t must be in \[0, 1\]"),
    ((np.array([1.0, np.nan, 1.0]), np.ones(3), np.ones(3)), "r_t must be finite"),
    ((np.ones(3), np.ones(4), np.ones(3)), "must broadcast to one shape"),
])
def test_lambda_returns_bad_input_names_the_argument(args, message):
    with pytest.raises(ValueError, match=message):
        lambda_returns(*args, 0.5)


@pytest.mark.parametrize("lam", [-0.1, 1.5, np.nan])
def test_lambda_outside_unit_interval_is_rejected(lam):
    with pytest.raises(ValueError, match="lambda_"):
        lambda_returns(np.ones(3), np.ones(3), np.ones(3), lam)
