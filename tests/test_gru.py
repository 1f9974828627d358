"""The GRU baseline: manual BPTT against central differences, batching, options, errors."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular import evaluate
from rvf_tabular.processes.envs import y_chain
from rvf_tabular.learners.gru import PARAM_NAMES, gru, gru_backward, gru_forward, gru_init
from rvf_tabular.processes.sampling import sample_episodes, seed_streams


def gru_loss_and_grad(params: dict, obs: np.ndarray, targets: np.ndarray, mask: np.ndarray):
    """``L_b = 1/2 sum_{n,t} mask (G - v)^2`` per row, with fixed ``targets``; returns ``(L (B,), grads, values)``."""
    values, cache = gru_forward(params, obs)
    err = np.where(mask, targets - values, 0.0)
    grads = gru_backward(params, cache, -err)
    return 0.5 * (err ** 2).sum(axis=(1, 2)), grads, values


@settings(max_examples=8)
@given(seed=st.integers(0, 2**31 - 1), hidden=st.integers(1, 4), T=st.integers(2, 5))
def test_every_gru_gradient_matches_central_differences(seed, hidden, T):
    """float64, relative error < 1e-6 for every parameter array, several rows and sequences at once."""
    rng = np.random.default_rng(seed)
    B, N, I = 2, 2, 3
    params = gru_init([np.random.default_rng(seed + i) for i in range(B)], I, hidden)
    for name in params:  # larger weights than the init, so that the gates are not all near-linear
        params[name] = params[name] * 3.0
    obs = rng.integers(0, I, (B, N, T))
    G = rng.standard_normal((B, N, T))
    mask = rng.random((B, N, T)) < 0.8
    mask[:, :, 0] = True
    _, grads, _ = gru_loss_and_grad(params, obs, G, mask)
    h = 1e-6
    for name in PARAM_NAMES:
        p = params[name]
        num = np.zeros_like(p)
        flat, nflat = p.reshape(B, -1), num.reshape(B, -1)
        for k in range(flat.shape[1]):
            old = flat[:, k].copy()
            flat[:, k] = old + h
            lp = gru_loss_and_grad(params, obs, G, mask)[0]
            flat[:, k] = old - h
            lm = gru_loss_and_grad(params, obs, G, mask)[0]
            flat[:, k] = old
            nflat[:, k] = (lp - lm) / (2 * h)  # each row's loss depends only on its own parameters
        a = grads[name]
        assert np.linalg.norm(num) > 1e-8, name  # not vacuous (T >= 2: the reset gate acts on h_0)
        rel = np.linalg.norm(a - num) / max(np.linalg.norm(a) + np.linalg.norm(num), 1e-300)
        assert rel < 1e-6, (name, rel)
        # Per component as well; the floor is the difference quotient's round-off, eps * |L| / h ~ 1e-9.
        np.testing.assert_allclose(a, num, rtol=1e-5, atol=1e-8, err_msg=name)


def test_gru_rows_run_in_lock_step_exactly_as_alone():
    mdp = y_chain()
    ep = sample_episodes(mdp, seed_streams(0, 3), 15)
    probe = np.array([[0, 1, 2, 3, 4]])
    both = gru(ep, alpha=np.array([0.5, 0.2, 0.5]), lam=0.9, hidden=4, init_seed=7, probe=probe, mdp=mdp)
    alone = gru(ep.select(2), alpha=0.5, lam=0.9, hidden=4, init_seed=7, init_rows=np.array([2]), probe=probe, mdp=mdp)
    np.testing.assert_allclose(both.extras["probe_predictions"][2:], alone.extras["probe_predictions"], rtol=1e-13, atol=1e-14)
    for name in PARAM_NAMES:
        np.testing.assert_allclose(both.extras["params"][name][2:], alone.extras["params"][name], rtol=1e-13, atol=1e-14)


@pytest.mark.bitwise
def test_gru_with_zero_learning_rate_keeps_its_predictions_and_is_reproducible():
    """Bit-identical on any machine: alpha = 0 adds exact zeros; the rerun is both runs do the same
    operations on arrays of the same shapes in one process, and NumPy and BLAS use one kernel per
    shape and thread count."""
    mdp = y_chain()
    ep = sample_episodes(mdp, seed_streams(1, 2), 4)
    probe = np.array([[0, 1, 2, 6, 7]])
    out = gru(ep, alpha=0.0, lam=0.9, probe=probe, mdp=mdp)
    pv = out.extras["probe_predictions"]
    np.testing.assert_array_equal(pv, np.broadcast_to(pv[:, :1], pv.shape))
    again = gru(ep, alpha=0.5, lam=0.9, probe=probe, mdp=mdp)
    np.testing.assert_array_equal(gru(ep, alpha=0.5, lam=0.9, probe=probe, mdp=mdp).extras["probe_predictions"],
                                  again.extras["probe_predictions"])


def test_gru_mean_loss_is_the_sum_divided_by_the_episode_length():
    mdp = y_chain()  # every episode has 6 steps
    ep = sample_episodes(mdp, seed_streams(2, 1), 1)
    m = gru(ep, alpha=0.6, lam=0.9, loss="mean").extras["params"]
    s = gru(ep, alpha=0.1, lam=0.9, loss="sum").extras["params"]
    for name in PARAM_NAMES:
        np.testing.assert_allclose(m[name], s[name], rtol=1e-12, atol=1e-15)


def test_gru_through_evaluate_has_no_value_table():
    res = evaluate(y_chain(), "gru", episodes=2, seeds=2, alpha=0.5, lam=0.9)
    assert np.all(np.isnan(res.values)) and res.extras["predictions"].shape == (2, 2, 6)


@pytest.mark.parametrize("kwargs, argument", [
    (dict(alpha=-0.1), "alpha"), (dict(lam=2.0), "lam"), (dict(hidden=0), "hidden"),
    (dict(loss="max"), "loss"), (dict(probe=np.array([[0, 1]])), "probe"), (dict(init_seed=-1), "init_seed"),
])
def test_gru_bad_input_names_the_argument(kwargs, argument):
    ep = sample_episodes(y_chain(), seed_streams(0, 1), 1)
    kw = dict(alpha=0.5, lam=0.9)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{argument}") as info:
        gru(ep, **kw)
    assert "\n" not in str(info.value)
