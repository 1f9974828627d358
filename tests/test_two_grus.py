"""The tabular GRU (``learners.gru``: one parameter set per batch row, per-row ``einsum``) and the deep
GRU policy's (``deep.recurrent_policy``: one parameter set, row-vector matmuls, resets and padding)
are the same cell equations in two floating-point orders. They stay two implementations because
either one's order is what its committed numbers were computed with (docs/DESIGN_NOTES.md, "Two
GRUs"); this test holds them to the same mathematics: hidden states and input gradients agree to
rounding on the same weights and inputs."""
import numpy as np

from rvf_tabular.deep.recurrent_policy import gru_sequence_backward, gru_sequence_forward
from rvf_tabular.learners.gru import gru_backward, gru_forward, gru_init

TOL = 1e-12   # relative: the two orders of the same sums on O(1) numbers of a 5-unit cell


def _deep_weights(p: dict):
    """The tabular row-0 parameters in the deep layout: Wx[I, 3H], U[H, 3H], b[3H], gates z, r, n."""
    Wx = np.concatenate([p["W_z"][0].T, p["W_r"][0].T, p["W_n"][0].T], axis=1)
    U = np.concatenate([p["U_z"][0].T, p["U_r"][0].T, p["U_n"][0].T], axis=1)
    b = np.concatenate([p["b_z"][0], p["b_r"][0], p["b_n"][0]])
    return Wx, U, b


def _setup(L=7, N=3, I=4, H=5):
    rng = np.random.default_rng(3)
    p = gru_init([np.random.default_rng(11)], I, H)
    x = rng.standard_normal((1, N, L, I))                 # tabular: (B, N, T, I); deep: (L, N, I)
    return p, x, x[0].transpose(1, 0, 2).copy(), L, N


def test_same_hidden_states():
    p, x, xd, L, N = _setup()
    _, cache = gru_forward(p, x)
    hs_tab = np.stack(cache["h"][1:], axis=0)[:, 0]       # (T, N, H)
    Wx, U, b = _deep_weights(p)
    hs, _ = gru_sequence_forward(Wx, U, b, xd, np.zeros((N, U.shape[0])), np.zeros((L, N), bool),
                                 np.ones((L, N), bool))
    np.testing.assert_allclose(hs, hs_tab, rtol=TOL, atol=TOL)
    assert not np.array_equal(hs, np.zeros_like(hs))


def test_same_input_weight_gradients():
    """dL/dW_x through time for L = sum_t g_t . v_t (the tabular head) equals the deep backward fed
    dL/dh_t = g_t w (the head's gradient), gate by gate."""
    p, x, xd, L, N = _setup()
    values, cache = gru_forward(p, x)
    g = np.random.default_rng(5).standard_normal(values.shape)
    grads = gru_backward(p, cache, g)
    Wx, U, b = _deep_weights(p)
    _, dcache = gru_sequence_forward(Wx, U, b, xd, np.zeros((N, U.shape[0])), np.zeros((L, N), bool),
                                     np.ones((L, N), bool))
    dhs = g[0].T[:, :, None] * p["w"][0][None, None, :]   # (L, N, H)
    dWx, dU, db, _ = gru_sequence_backward(U, dcache, dhs)
    H = U.shape[0]
    for k, gate in enumerate("zrn"):
        np.testing.assert_allclose(dWx[:, k * H:(k + 1) * H], grads["W_" + gate][0].T, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(dU[:, k * H:(k + 1) * H], grads["U_" + gate][0].T, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(db[k * H:(k + 1) * H], grads["b_" + gate][0], rtol=TOL, atol=TOL)
