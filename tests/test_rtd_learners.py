"""RTD / O-RTD learners: reduction to TD at beta = 1, options, shapes, errors, divergence."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvf_tabular import evaluate
from tests import learner_calls as td
from rvf_tabular.processes.envs import Y_CHAIN_ORTD_BETA, random_episodic_chain, random_walk, y_chain
from rvf_tabular.core.errors import DivergenceError
from rvf_tabular.processes.mdp import TabularMDP
from rvf_tabular.core.returns import lambda_returns
from rvf_tabular.learners.rtd import ortd, rtd, rvf_values, sigmoid
from rvf_tabular.processes.sampling import sample_episodes, seed_streams

YC_PROBE = np.array([[0, 1, 2, 3, 4], [0, 1, 2, 6, 7]])


def _process(seed, n_obs_aliased):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6))
    mdp = random_episodic_chain(n, rng, p_terminate=0.35, n_obs=max(1, n - 1) if n_obs_aliased else None)
    return mdp, sample_episodes(mdp, seed_streams(seed, 2), 4)


def _offline_sum_lambda_return(episodes, phi, alpha, lam):
    """Offline lambda-return with every update of an episode from its starting weights, summed
    (Sutton 1988's offline TD(lambda)): the TD method that RTD with grad="exact" extends."""
    B, E, T = episodes.shape
    w = np.zeros((B, phi.shape[1]))
    W = [w.copy()]
    for e in range(E):
        X = phi[episodes.states[:, e]]
        v = np.einsum("btf,bf->bt", X, w)
        G = lambda_returns(episodes.rewards[:, e], episodes.discounts[:, e], v[:, 1:], lam)
        err = np.where(episodes.mask[:, e], G - v[:, :T], 0.0)
        w = w + alpha * np.einsum("bt,btf->bf", err, X[:, :T])
        W.append(w.copy())
    return np.stack(W, axis=1)


variants = st.fixed_dictionaries(dict(
    learned=st.booleans(), bootstrap=st.sampled_from(["vbeta", "v"]), threshold=st.sampled_from([0.0, 0.5]),
    reward_adjust=st.booleans()))


@settings(max_examples=30)
@given(seed=st.integers(0, 10_000), lam=st.sampled_from([0.0, 0.3, 0.9, 1.0]) | st.floats(0.0, 1.0),
       alpha=st.floats(0.01, 0.5), aliased=st.booleans(), var=variants)
@pytest.mark.bitwise
def test_beta_one_everywhere_gives_exactly_the_td_method_it_extends(seed, lam, alpha, aliased, var):
    """beta = 1: online trace == TD(lambda) (and TD(0) at lambda = 0), offline forward view == the
    offline lambda-return algorithm, bit for bit; exact gradient == offline summed TD(lambda).

    Bit-identical on any machine: with one-hot features every dot product has one nonzero term
    (exact in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS. beta = 1.0 exactly (sigmoid(40) in float64) turns the RVF mix into a copy.
    """
    mdp, ep = _process(seed, aliased)
    phi = mdp.one_hot_features()
    if var["learned"]:  # sigmoid(40) == 1.0 exactly and its derivative is 0: omega never moves
        kw = dict(alpha_beta=1.0, omega0=40.0, beta_reg=0.1)
        fn = rtd
    else:
        kw = dict(beta=np.ones(mdp.n_obs))
        fn = ortd
    kw.update(bootstrap=var["bootstrap"], threshold=var["threshold"], reward_adjust=var["reward_adjust"],
              gamma=mdp.gamma, mdp=mdp)
    online = fn(ep, phi, alpha=alpha, lam=lam, view="online", **kw)
    np.testing.assert_array_equal(online.weights, td.td_lambda(ep, phi, alpha=alpha, lam=lam, gamma=mdp.gamma).weights)
    if lam == 0.0:
        np.testing.assert_array_equal(online.weights, td.td0(ep, phi, alpha=alpha).weights)
    offline = fn(ep, phi, alpha=alpha, lam=lam, view="offline", **kw)
    np.testing.assert_array_equal(offline.weights, td.lambda_return(ep, phi, alpha=alpha, lam=lam).weights)
    exact = fn(ep, phi, alpha=alpha, lam=lam, grad="exact", **kw)
    np.testing.assert_allclose(exact.weights, _offline_sum_lambda_return(ep, phi, alpha, lam), rtol=1e-12, atol=1e-12)
    if var["learned"]:
        for out in (online, offline, exact):
            assert np.all(out.extras["omega"] == 40.0)


def test_views_and_gradients_coincide_on_the_ychain():
    """No observation repeats within a Y-chain episode, so an update never changes a value that the
    rest of the episode reads: online, offline forward view and exact backprop agree (to round-off)."""
    mdp = y_chain()
    ep = sample_episodes(mdp, seed_streams(3, 4), 40)
    phi = mdp.one_hot_features()
    kw = dict(alpha=0.5, alpha_beta=1.0, lam=0.9, gamma=mdp.gamma, mdp=mdp, probe=YC_PROBE)
    outs = [rtd(ep, phi, view="online", **kw), rtd(ep, phi, view="offline", **kw), rtd(ep, phi, grad="exact", **kw)]
    for o in outs[1:]:
        np.testing.assert_allclose(o.weights, outs[0].weights, rtol=0, atol=1e-10)
        np.testing.assert_allclose(o.extras["omega"], outs[0].extras["omega"], rtol=0, atol=1e-10)


def test_threshold_skips_updates_with_small_eligibility():
    """Fixed beta = 0.5 off the start: every eligibility c_{t,k} with t >= 1 is <= 0.5 except
    c_{t,0} = 0.5, so C = 0.6 leaves only the start state's own update (its c_{0,0} = 1)."""
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(0, 2), 3)
    beta = np.full(mdp.n_obs, 0.5)
    w0 = np.arange(1.0, mdp.n_obs + 1)
    out = ortd(ep, mdp.one_hot_features(), w0, alpha=0.3, lam=0.0, gamma=1.0, beta=beta, threshold=0.6,
               view="online")
    changed = np.any(out.weights[:, -1] != w0, axis=0)
    start_obs = mdp.obs[np.flatnonzero(mdp.start)[0]]
    assert changed[start_obs] and changed.sum() == 1


@pytest.mark.parametrize("grad", ["trace", "exact"])
def test_a_tiny_threshold_agrees_with_the_plain_trace(grad):
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(1, 3), 6)
    kw = dict(alpha=0.2, alpha_beta=0.5, lam=0.7, gamma=1.0, grad=grad)
    a = rtd(ep, mdp.one_hot_features(), threshold=0.0, **kw)
    b = rtd(ep, mdp.one_hot_features(), threshold=1e-300, **kw)
    np.testing.assert_allclose(a.weights, b.weights, rtol=1e-12, atol=1e-12)


def test_beta_regulariser_step_matches_the_appendix_gradient():
    """With zero rewards and V = 0 the TD error is 0: only kappa * beta(s_t) acts, moving omega of a
    visited observation by -alpha_beta kappa beta (1 - beta) per visit (the start is not affected)."""
    P = np.array([[0.0, 1.0], [0.0, 0.0]])  # s0 -> s1 -> terminal, rewards 0
    mdp = TabularMDP(P=P, gamma=0.9)
    ep = sample_episodes(mdp, seed_streams(0, 1), 1)
    for grad in ("trace", "exact"):
        out = rtd(ep, mdp.one_hot_features(), alpha=0.5, alpha_beta=0.7, lam=0.0, gamma=0.9, beta_reg=0.3,
                  omega0=0.4, grad=grad)
        b = sigmoid(0.4)
        np.testing.assert_allclose(out.extras["omega"][0, -1], [0.4, 0.4 - 0.7 * 0.3 * b * (1 - b)], rtol=1e-14)


def test_reward_adjusted_recursion_is_used_when_on():
    mdp = random_episodic_chain(4, np.random.default_rng(5), p_terminate=0.3)
    ep = sample_episodes(mdp, seed_streams(2, 2), 3)
    phi = mdp.one_hot_features()
    kw = dict(alpha=0.1, alpha_beta=0.5, lam=0.5, gamma=mdp.gamma, mdp=mdp)
    on = rtd(ep, phi, reward_adjust=True, **kw)
    off = rtd(ep, phi, **kw)
    assert not np.allclose(on.weights, off.weights)
    e = 2  # extras["vbeta"] is Eq. (value) with the parameters after the episode, rewards subtracted
    v = np.einsum("btf,bf->bt", phi[ep.states[:, e]], on.weights[:, e + 1])
    beta = sigmoid(np.einsum("btf,bf->bt", phi[ep.states[:, e]], on.extras["omega"][:, e + 1]))
    T = ep.shape[2]
    expect = rvf_values(v, beta, ep.rewards[:, e])[:, :T]
    np.testing.assert_allclose(on.extras["vbeta"][:, e], np.where(ep.mask[:, e], expect, 0.0), rtol=1e-13, atol=1e-13)


@pytest.mark.bitwise
def test_evaluate_exposes_v_beta_and_vbeta_per_seed():
    """Bit-identical on any machine: aliased states read the same weight (a copy), and a fixed beta of
    0s and 1s is stored, not computed."""
    mdp = y_chain()
    res = evaluate(mdp, "rtd", episodes=7, seeds=3, alpha=0.5, lam=0.9, alpha_beta=1.0, probe=YC_PROBE)
    assert res.values.shape == (3, 8, 9)  # V per state (aliased states share their observation's value)
    np.testing.assert_array_equal(res.values[..., 4], res.values[..., 7])
    assert res.extras["omega"].shape == (3, 8, 8)
    np.testing.assert_allclose(res.extras["beta_obs"], sigmoid(res.extras["omega"]), rtol=1e-15)
    assert res.extras["vbeta"].shape == (3, 7, res.episodes.shape[2])
    assert res.extras["probe_predictions"].shape == (3, 8, 2, 5)
    # probe: Eq. (value) along L0 L1 L2 T0 T1 with the weights after the last episode
    th, om = res.weights[:, -1], res.extras["omega"][:, -1]
    path_obs = mdp.obs[YC_PROBE[0]]
    expect = rvf_values(th[:, path_obs], sigmoid(om[:, path_obs]))
    np.testing.assert_allclose(res.extras["probe_predictions"][:, -1, 0], expect, rtol=1e-14)
    o = evaluate(mdp, "ortd", episodes=3, seeds=2, alpha=0.5, lam=0.9, beta=Y_CHAIN_ORTD_BETA, probe=YC_PROBE)
    np.testing.assert_array_equal(o.extras["beta_obs"][0, -1], Y_CHAIN_ORTD_BETA)


@pytest.mark.bitwise
def test_each_seed_and_step_size_row_is_independent_of_the_batch():
    """Bit-identical on any machine: with one-hot features every dot product has one nonzero term (exact
    in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS."""
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(4, 3), 5)
    phi = mdp.one_hot_features()
    alphas = np.array([0.1, 0.3, 0.5])
    both = rtd(ep, phi, alpha=alphas, alpha_beta=np.array([0.2, 0.0, 1.0]), lam=0.8, gamma=1.0)
    one = rtd(ep.select(1), phi, alpha=0.3, alpha_beta=0.0, lam=0.8, gamma=1.0)
    np.testing.assert_array_equal(both.weights[1:2], one.weights)
    np.testing.assert_array_equal(both.extras["omega"][1], np.zeros_like(both.extras["omega"][1]))


@pytest.mark.bitwise
def test_divergence_is_reported_per_seed_and_other_seeds_finish():
    """Bit-identical on any machine: with one-hot features every dot product has one nonzero term (exact
    in any summation order, with or without FMA), and np.einsum (optimize=False, the default)
    never calls BLAS."""
    mdp = random_walk(5)
    ep = sample_episodes(mdp, seed_streams(0, 2), 30)
    phi = mdp.one_hot_features()
    # A fixed beta keeps the dynamics linear, so a huge step size overflows within a few episodes (a
    # learned beta saturates and slows the blow-up down).
    kw = dict(lam=0.9, gamma=1.0, beta=np.full(mdp.n_obs, 0.5))
    out = ortd(ep, phi, alpha=np.array([0.1, 1e6]), on_divergence="mark", **kw)
    assert out.diverged_at[0] == -1 and out.diverged_at[1] >= 0
    assert np.all(np.isfinite(out.weights))
    alone = ortd(ep.select(0), phi, alpha=0.1, **kw)
    np.testing.assert_array_equal(out.weights[0], alone.weights[0])
    with pytest.raises(DivergenceError, match=r"ortd diverged .* seed 1 in episode"):
        ortd(ep, phi, alpha=np.array([0.1, 1e6]), **kw)


@pytest.mark.parametrize("kwargs, argument", [
    (dict(method="ortd", beta=np.ones(3)), "beta"),
    (dict(method="ortd", beta=np.full(8, 1.5)), "beta"),
    (dict(method="ortd", beta=np.full(8, -0.1)), "beta"),
    (dict(method="rtd", alpha=-0.5), "alpha"),
    (dict(method="rtd", alpha_beta=-1.0), "alpha_beta"),
    (dict(method="rtd", lam=1.5), "lam"),
    (dict(method="rtd", grad="autograd"), "grad"),
    (dict(method="rtd", grad="exact", view="online"), "view"),
    (dict(method="rtd", bootstrap="q"), "bootstrap"),
    (dict(method="rtd", threshold=2.0), "threshold"),
    (dict(method="rtd", beta_reg=-1.0), "beta_reg"),
    (dict(method="rtd", probe=np.array([[0, 99]])), "probe"),
    (dict(method="rtd_lambda"), "method"),
])
def test_bad_input_gives_a_one_line_error_naming_the_argument(kwargs, argument):
    kw = dict(episodes=2, seeds=1, alpha=0.5, lam=0.9)
    kw.update(kwargs)
    method = kw.pop("method")
    with pytest.raises(ValueError) as info:
        evaluate(y_chain(), method, **kw)
    msg = str(info.value)
    assert msg.startswith(argument) or f"{argument} must" in msg or f"{argument}=" in msg
    assert "\n" not in msg
