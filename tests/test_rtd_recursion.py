"""The RVF recursion and its gradients as pure functions (rvf_tabular.learners.rtd)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular.core.returns import lambda_returns
from rvf_tabular.learners.rtd import (omega_local_gradient, omega_trace_step, rtd_td_error, rvf_backward,
                                      rvf_trace_step, rvf_values, rvf_weights, sigmoid)

seeds = st.integers(0, 2**31 - 1)


def _central_difference(f, x, h=1e-6):
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        old = x[i]
        x[i] = old + h
        fp = f(x)
        x[i] = old - h
        fm = f(x)
        x[i] = old
        g[i] = (fp - fm) / (2 * h)
    return g


def _rel_err(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(a) + np.linalg.norm(b), 1e-300)


def test_rvf_values_matches_hand_computed_vector():
    v = np.array([1.0, 2.0, 3.0, 4.0])
    beta = np.array([0.3, 0.5, 0.0, 1.0])  # beta_0 is ignored: V^beta(s_0) = V(s_0)
    np.testing.assert_allclose(rvf_values(v, beta), [1.0, 1.5, 1.5, 4.0], rtol=0, atol=1e-15)


def test_reward_adjusted_rvf_values_match_hand_computed_vector():
    v = np.array([1.0, 2.0, 3.0, 4.0])
    beta = np.array([1.0, 0.5, 0.0, 1.0])
    r = np.array([0.1, 0.2, 0.3])  # r[t] is received on s_t -> s_{t+1}
    # V1 = .5*2 + .5*(1 - .1) = 1.45 ; V2 = 1.45 - .2 = 1.25 ; V3 = 4
    np.testing.assert_allclose(rvf_values(v, beta, r), [1.0, 1.45, 1.25, 4.0], rtol=0, atol=1e-15)


def test_sigmoid_is_exactly_one_for_large_arguments_and_stable():
    assert sigmoid(40.0) == 1.0
    assert sigmoid(-800.0) == 0.0 and np.isfinite(sigmoid(-800.0))
    np.testing.assert_allclose(sigmoid(np.array([-2.0, 0.0, 2.0])), 1 / (1 + np.exp([2.0, 0.0, -2.0])), rtol=1e-15)


@settings(max_examples=40)
@given(seed=seeds, T=st.integers(1, 9))
def test_vbeta_is_a_convex_combination_of_the_values_along_the_trajectory(seed, T):
    rng = np.random.default_rng(seed)
    beta = rng.random((3, T))
    beta[0, rng.random(T) < 0.3] = 0.0  # include the edges of [0, 1]
    beta[1, rng.random(T) < 0.3] = 1.0
    v = rng.standard_normal((3, T))
    c = rvf_weights(beta)
    assert np.all(c >= 0.0)
    assert np.all(np.triu(np.ones((T, T)), 1)[None] * c == 0.0)  # no weight on the future
    np.testing.assert_allclose(c.sum(-1), 1.0, rtol=0, atol=1e-12)
    vb = rvf_values(v, beta)
    np.testing.assert_allclose(vb, np.einsum("btj,bj->bt", c, v), rtol=0, atol=1e-12)
    for t in range(T):
        assert np.all(vb[:, t] <= v[:, : t + 1].max(-1) + 1e-12)
        assert np.all(vb[:, t] >= v[:, : t + 1].min(-1) - 1e-12)


def test_eligibility_matches_the_convergence_section_example():
    # beta_1 = 0.9, beta_2 = 0.1, beta_3 = 0.1 (paper, after Eq. (decompose)); index 0 is the start.
    c = rvf_weights(np.array([1.0, 0.9, 0.1, 0.1]))
    # C_3(s_3) = 0.1, C_3(s_2) = beta_2 (1 - beta_3) = 0.09, C_3(s_1) = 0.9 * 0.9 * 0.9 = 0.729,
    # C_3(s_0) = 1 * 0.1 * 0.9 * 0.9 = 0.081 (the start, beta_0 := 1)
    np.testing.assert_allclose(c[3, 1:], [0.9 * 0.9 * 0.9, 0.1 * 0.9, 0.1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(c[3, 0], 0.1 * 0.9 * 0.9, rtol=0, atol=1e-15)


@settings(max_examples=30)
@given(seed=seeds, T=st.integers(1, 8), F=st.integers(1, 5))
def test_trace_equals_the_exact_gradient_of_vbeta_when_beta_is_fixed(seed, T, F):
    """Eq. (trace) == Eq. (grad_rvf) (backprop) == central differences of Eq. (value) w.r.t. theta."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((1, T, F))
    beta = rng.random((1, T))
    beta[0, 0] = 1.0
    theta = rng.standard_normal((1, F))
    e = np.zeros((1, F))
    for t in range(T):
        e = rvf_trace_step(e, X[:, t], beta[:, t])
        # exact gradient by backpropagation of L = V^beta_t
        g = np.zeros((1, T))
        g[0, t] = 1.0
        v = np.einsum("btf,bf->bt", X, theta)
        g_v, _ = rvf_backward(g, v, beta, rvf_values(v, beta))
        exact = np.einsum("bt,btf->bf", g_v, X)
        np.testing.assert_allclose(e, exact, rtol=1e-12, atol=1e-13)
        fd = _central_difference(lambda th: rvf_values(np.einsum("btf,bf->bt", X, th), beta)[0, t], theta.copy())
        np.testing.assert_allclose(e, fd, rtol=1e-7, atol=1e-9)


def _loss(theta, omega, X, XB, G, mask, r=None):
    v = np.einsum("btf,bf->bt", X, theta)
    beta = sigmoid(np.einsum("btf,bf->bt", XB, omega))
    vb = rvf_values(v, beta, r)
    return 0.5 * float((np.where(mask, G - vb, 0.0) ** 2).sum())


def _analytic_grads(theta, omega, X, XB, G, mask, r=None):
    v = np.einsum("btf,bf->bt", X, theta)
    beta = sigmoid(np.einsum("btf,bf->bt", XB, omega))
    vb = rvf_values(v, beta, r)
    g_v, g_b = rvf_backward(np.where(mask, -(G - vb), 0.0), v, beta, vb, r)
    b = beta.copy()
    return (np.einsum("bt,btf->bf", g_v, X), np.einsum("bt,btf->bf", g_b * b * (1 - b), XB))


@settings(max_examples=25)
@given(seed=seeds, T=st.integers(2, 8), tabular=st.booleans(), adjust=st.booleans())
def test_omega_and_theta_gradients_match_central_differences(seed, T, tabular, adjust):
    """Backprop through the episode (Eq. (grad_rvf)) vs central differences, float64, rel err < 1e-6."""
    rng = np.random.default_rng(seed)
    if tabular:  # one-hot observations with repeats (aliasing), per-observation omega
        n_obs = 3
        obs = rng.integers(0, n_obs, T)
        obs[1] = (obs[0] + 1) % n_obs  # V(s_1) != V(s_0), so V^beta_1 depends on omega
        X = np.eye(n_obs)[obs][None]
        XB = X.copy()
    else:        # linear V and linear beta on different features
        X = rng.standard_normal((1, T, 4))
        XB = rng.standard_normal((1, T, 3))
    theta = rng.standard_normal((1, X.shape[-1]))
    omega = rng.standard_normal((1, XB.shape[-1]))
    G = rng.standard_normal((1, T))
    mask = np.ones((1, T), dtype=bool)
    mask[0, 2:] = rng.random(T - 2) < 0.7  # padded steps; step 1 (the first that depends on omega) stays
    r = rng.standard_normal((1, T)) if adjust else None
    g_th, g_om = _analytic_grads(theta, omega, X, XB, G, mask, r)
    fd_om = _central_difference(lambda om: _loss(theta, om, X, XB, G, mask, r), omega.copy())
    fd_th = _central_difference(lambda th: _loss(th, omega, X, XB, G, mask, r), theta.copy())
    assert np.linalg.norm(fd_om) > 1e-8  # the check is not vacuous
    assert _rel_err(g_om, fd_om) < 1e-6
    assert _rel_err(g_th, fd_th) < 1e-6
    np.testing.assert_allclose(g_om, fd_om, rtol=1e-6, atol=1e-9)  # and component by component
    np.testing.assert_allclose(g_th, fd_th, rtol=1e-6, atol=1e-9)


@settings(max_examples=25)
@given(seed=seeds, T=st.integers(2, 8))
def test_omega_trace_equals_the_gradient_of_vbeta_for_fixed_parameters(seed, T):
    rng = np.random.default_rng(seed)
    obs = rng.integers(0, 3, T)
    X = np.eye(3)[obs][None]
    theta, omega = rng.standard_normal((1, 3)), rng.standard_normal((1, 3))
    v = np.einsum("btf,bf->bt", X, theta)
    beta = sigmoid(np.einsum("btf,bf->bt", X, omega))
    beta[:, 0] = 1.0
    vb = rvf_values(v, beta)
    e_om = np.zeros((1, 3))
    for t in range(T):
        prev = vb[:, t - 1] if t > 0 else np.zeros(1)
        e_om = omega_trace_step(e_om, X[:, t], beta[:, t], v[:, t], prev)

        def vb_t(om, t=t):
            b = sigmoid(np.einsum("btf,bf->bt", X, om))
            return rvf_values(v, b)[0, t]

        fd = _central_difference(vb_t, omega.copy())
        # Components whose true derivative is exactly 0 (e.g. V(s_t) == V^beta(s_{t-1})) leave only
        # round-off in the difference quotient, hence the absolute floor; all others: rel err < 1e-6.
        np.testing.assert_allclose(e_om, fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("target_above", [True, False])
@pytest.mark.parametrize("present_above", [True, False])
def test_beta_update_sign_follows_the_table_of_four_cases(target_above, present_above):
    """Table "Behaviour of beta based on the loss": beta up iff the target and V(s_t) lie on the same
    side (V^pi > V^beta and V > V^beta(s_{t-1}), or both below)."""
    rng = np.random.default_rng(int(target_above) * 2 + int(present_above))
    for _ in range(50):
        beta = rng.uniform(0.01, 0.99, 1)
        vb_prev = rng.standard_normal(1)
        v = vb_prev + (1 if present_above else -1) * rng.uniform(0.1, 2.0, 1)
        vb = beta * v + (1 - beta) * vb_prev
        target = vb + (1 if target_above else -1) * rng.uniform(0.1, 2.0, 1)
        step = (target - vb) * omega_local_gradient(beta, v, vb_prev)  # semi-gradient step on omega
        assert (step > 0) == (target_above == present_above)


@settings(max_examples=30)
@given(seed=seeds, T=st.integers(1, 8), lam=st.sampled_from([0.0, 0.4, 0.9, 1.0]),
       bootstrap=st.sampled_from(["vbeta", "v"]))
def test_backward_view_sum_equals_forward_view_for_fixed_parameters(seed, T, lam, bootstrap):
    """sum_t delta_t z_t (gamma*lambda traces of Eq. (trace)) == sum_t (G^lambda_t - V^beta_t) e_t."""
    rng = np.random.default_rng(seed)
    gamma = 0.9
    X = rng.standard_normal((1, T + 1, 3))
    X[:, T] = 0.0                                      # terminal
    theta = rng.standard_normal((1, 3))
    beta = rng.random((1, T + 1))
    beta[:, 0] = 1.0
    R = rng.standard_normal((1, T))
    D = np.full((1, T), gamma)
    D[:, -1] = 0.0
    v = np.einsum("btf,bf->bt", X, theta)
    vb = rvf_values(v, beta)
    boot = vb if bootstrap == "vbeta" else v
    G = lambda_returns(R, D, boot[:, 1:], lam)
    e, z = np.zeros((1, 3)), np.zeros((1, 3))
    backward, forward = np.zeros((1, 3)), np.zeros((1, 3))
    for t in range(T):
        e = rvf_trace_step(e, X[:, t], beta[:, t])
        z = gamma * lam * z + e
        delta = rtd_td_error(R[:, t], D[:, t], v[:, t + 1], vb[:, t + 1], vb[:, t], lam, bootstrap)
        backward += delta[:, None] * z
        forward += (G[:, t] - vb[:, t])[:, None] * e
    np.testing.assert_allclose(backward, forward, rtol=1e-10, atol=1e-10)
