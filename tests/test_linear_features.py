"""Feature maps of the CartPole state: shapes, ranges, exact values; the MLP's manual backprop."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular.linear import mlp
from rvf_tabular.linear.features import (MAX_FEATURES, STATE_BOUNDS, FourierBasis, TileCoding, normalise_state,
                                         train_mlp_features)

B = np.asarray(STATE_BOUNDS)


def states(rng, shape):
    return rng.uniform(-1.3 * B, 1.3 * B, shape + (4,))   # beyond the bounds too: clipped


def test_normalise_state_maps_the_bounds_to_the_unit_box_and_clips():
    np.testing.assert_allclose(normalise_state(-B), 0.0)
    np.testing.assert_allclose(normalise_state(B), 1.0)
    np.testing.assert_allclose(normalise_state(np.zeros(4)), 0.5)
    np.testing.assert_allclose(normalise_state(3 * B), 1.0)


@settings(max_examples=10)
@given(order=st.integers(1, 4), seed=st.integers(0, 1000))
def test_fourier_basis_shape_range_and_values(order, seed):
    f = FourierBasis(order)
    S = states(np.random.default_rng(seed), (3, 5))
    X = f(S)
    assert X.shape == (3, 5, (order + 1) ** 4) == (3, 5, f.n_features)
    assert np.all(np.abs(X) <= 1.0)
    np.testing.assert_array_equal(X[..., 0], 1.0)                # c = 0: the constant feature
    z = normalise_state(S[1, 2])
    c = f.coefficients[-1]                                        # (order, order, order, order)
    np.testing.assert_allclose(X[1, 2, -1], np.cos(np.pi * order * z.sum()), atol=1e-12)
    np.testing.assert_allclose(f(-B), 1.0)                        # z = 0: every cosine is 1
    assert c.tolist() == [order] * 4


def test_fourier_order_that_would_explode_the_basis_is_rejected():
    with pytest.raises(ValueError, match=r"order must be an integer in \[1, 8\].*\(order \+ 1\)\^4"):
        FourierBasis(12)
    with pytest.raises(ValueError, match="order"):
        FourierBasis(0)
    assert FourierBasis(8).n_features <= MAX_FEATURES


@settings(max_examples=10)
@given(tilings=st.integers(1, 8), tiles=st.integers(1, 4), seed=st.integers(0, 1000))
def test_tile_coding_is_binary_with_one_active_tile_per_tiling(tilings, tiles, seed):
    f = TileCoding(tilings, tiles)
    S = states(np.random.default_rng(seed), (7,))
    X = f(S)
    assert X.shape == (7, tilings * (tiles + 1) ** 4) == (7, f.n_features)
    assert set(np.unique(X)) <= {0.0, 1.0}
    np.testing.assert_array_equal(X.sum(axis=1), tilings)
    side = (tiles + 1) ** 4
    idx = f.active_tiles(S)
    np.testing.assert_array_equal(idx // side, np.broadcast_to(np.arange(tilings), idx.shape))  # one per tiling


def test_tile_coding_generalises_locally():
    f = TileCoding(8, 4)
    s = np.array([0.3, 0.2, 0.01, -0.2])
    near = f(s + 1e-4) @ f(s)
    far = f(-s * 5) @ f(s)
    assert near >= 7 and far == 0


def test_tile_coding_too_many_features_is_rejected():
    with pytest.raises(ValueError, match="tilings \\* \\(tiles \\+ 1\\)\\^4 must be at most"):
        TileCoding(8, 20)
    with pytest.raises(ValueError, match="tilings"):
        TileCoding(0, 4)


def test_mlp_gradients_match_central_finite_differences():
    rng = np.random.default_rng(0)
    params = mlp.init_params(rng, 4, 5)
    params = {k: v + 0.1 * rng.standard_normal(np.shape(v)) for k, v in params.items()}
    z, t = rng.uniform(-1, 1, (9, 4)), rng.standard_normal(9)
    _, g = mlp.loss_and_gradients(params, z, t)
    h = 1e-6
    for k, v in params.items():
        flat = np.asarray(v, dtype=np.float64).ravel()
        num = np.zeros_like(flat)
        for i in range(flat.size):
            for sign in (1, -1):
                p2 = dict(params)
                w = flat.copy()
                w[i] += sign * h
                p2[k] = w.reshape(np.shape(v))
                num[i] += sign * mlp.loss_and_gradients(p2, z, t)[0] / (2 * h)
        np.testing.assert_allclose(np.ravel(g[k]), num, rtol=1e-6, atol=1e-8, err_msg=k)


def hidden_rounding_bound(params, states):
    """A bound on |computed - exact| of the MLP features of ``states``, for any order of summation.

    A dot product of length K plus a bias, computed in any order with or without FMA, is within
    gamma_{K+1} sum |terms| of the exact value (gamma_n = n u / (1 - n u), u = 2^-53); tanh is
    1-Lipschitz and NumPy's tanh is within 2 ulp (<= 4u here, |tanh| < 1); the first layer's error
    reaches the second through the column sums of |W2|. Two computations differ by at most twice this.
    """
    u = 2.0 ** -53
    gamma = lambda n: n * u / (1 - n * u)
    z = 2.0 * normalise_state(states) - 1.0
    W1, b1, W2, b2 = params["W1"], params["b1"], params["W2"], params["b2"]
    h1 = np.tanh(z @ W1 + b1)
    e1 = gamma(W1.shape[0] + 1) * (np.abs(z) @ np.abs(W1) + np.abs(b1)).max() + 4 * u
    e2 = gamma(W2.shape[0] + 1) * ((np.abs(h1) + e1) @ np.abs(W2) + np.abs(b2)).max()
    return e2 + np.abs(W2).sum(0).max() * e1 + 4 * u


@pytest.mark.bitwise
def test_mlp_features_are_a_frozen_hidden_layer_that_fits_its_targets():
    """Bit-identity is asserted only where it holds on any machine: the same states in the same
    shape give the same features (one BLAS kernel per shape and thread count), and the constant
    feature is a stored 1.0 (no arithmetic). Another batch shape is compared within the rounding
    bound of ``hidden_rounding_bound``."""
    rng = np.random.default_rng(1)
    S = states(rng, (600,)) / 1.3
    target = 10 + 5 * np.tanh(3 * normalise_state(S)[:, 0] - 1.5)   # a smooth function of x
    f = train_mlp_features(S, target, np.random.default_rng(2), hidden=8, steps=800)
    assert f.training["final_loss"] < 0.1 * f.training["initial_loss"]
    X = f(S)
    assert X.shape == (600, 9) == (600, f.n_features)
    np.testing.assert_array_equal(X[:, -1], 1.0)
    assert np.all(np.abs(X[:, :-1]) < 1.0)
    w = np.linalg.lstsq(X, target, rcond=None)[0]                  # a linear head on the frozen layer
    assert np.sqrt(np.mean((X @ w - target) ** 2)) < 0.3 * target.std()
    np.testing.assert_array_equal(f(S), X)                         # frozen: same features every call
    # A 3-row batch takes other BLAS paths than the 600-row one (kernels and blocking depend on the
    # shape), so its dot products may round differently; both are within the forward error bound.
    np.testing.assert_allclose(f(S[:3]), X[:3], rtol=0, atol=2 * hidden_rounding_bound(f.params, S[:3]))
    with pytest.raises(ValueError, match="targets"):
        train_mlp_features(S, target[:-1], rng)


@pytest.mark.bitwise
def test_observation_identity_hidden_velocities_and_noise_on_the_normalised_state():
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows. The same generator gives the same noise."""
    from rvf_tabular.linear.features import Observation
    rng = np.random.default_rng(3)
    S = states(rng, (4000,)) / 1.3
    np.testing.assert_array_equal(Observation()(S), S)
    hid = Observation(hide_velocities=True)(S)
    np.testing.assert_array_equal(hid[:, [0, 2]], S[:, [0, 2]])
    np.testing.assert_array_equal(hid[:, [1, 3]], 0.0)
    assert np.ptp(FourierBasis(2)(hid + np.array([0, 1.0, 0, 1.0])) - FourierBasis(2)(hid)) > 0  # velocities matter
    noisy = Observation(noise=0.05)(S, np.random.default_rng(4))
    dz = normalise_state(noisy) - normalise_state(S)
    inner = (normalise_state(S) > 0.2) & (normalise_state(S) < 0.8)       # far from the clip at 0 and 1
    assert abs(dz[inner].std() - 0.05) < 0.002 and abs(dz[inner].mean()) < 0.002
    np.testing.assert_array_equal(noisy, Observation(noise=0.05)(S, np.random.default_rng(4)))
    assert Observation(noise=0.1).name == "noise sigma=0.1"
    for bad, match in [(dict(noise=-0.1), "noise must be a finite standard deviation >= 0"),
                       (dict(noise=float("nan")), "noise"), (dict(hide_velocities=1), "hide_velocities")]:
        with pytest.raises(ValueError, match=match):
            Observation(**bad)
    with pytest.raises(ValueError, match="needs rng"):
        Observation(noise=0.1)(S)


@pytest.mark.bitwise
def test_observed_streams_see_one_observation_per_time_step():
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows. Each sample's noise comes from its own
    generator; the rest are copies."""
    from rvf_tabular.linear.cartpole import LinearPolicy, sample_streams
    from rvf_tabular.linear.features import Observation, observe_stream
    stream = sample_streams(LinearPolicy(), [np.random.default_rng(s) for s in (0, 1)], 300)
    rngs = lambda: [np.random.default_rng(s) for s in (7, 8)]
    obs = observe_stream(stream, Observation(noise=0.1), rngs())
    inside = ~stream.terminated[:, :-1]
    # s_{t+1} of transition t is s_t of transition t + 1: the same noisy observation
    np.testing.assert_array_equal(obs.next_states[:, :-1][inside], obs.states[:, 1:][inside])
    assert not np.allclose(obs.states, stream.states)
    np.testing.assert_array_equal(obs.rewards, stream.rewards)
    np.testing.assert_array_equal(obs.starts, stream.starts)
    alone = observe_stream(sample_streams(LinearPolicy(), [np.random.default_rng(1)], 300), Observation(noise=0.1),
                           [np.random.default_rng(8)])
    np.testing.assert_array_equal(alone.states[0], obs.states[1])   # a sample's noise is its own
    same = observe_stream(stream, Observation(), rngs())
    np.testing.assert_array_equal(same.states, stream.states)
    np.testing.assert_array_equal(same.next_states, stream.next_states)
    with pytest.raises(ValueError, match="one generator per sample"):
        observe_stream(stream, Observation(), rngs()[:1])


def test_mean_squared_norm_is_the_number_of_tilings_for_tiles_and_at_most_F_for_fourier():
    from rvf_tabular.linear.features import mean_squared_norm
    S = states(np.random.default_rng(5), (500,))
    assert mean_squared_norm(TileCoding(8, 4), S) == 8.0
    f = FourierBasis(2)
    assert mean_squared_norm(f, -B[None]) == pytest.approx(81.0)              # z = 0: every cosine is 1
    assert 1.0 < mean_squared_norm(f, S) < 81.0
