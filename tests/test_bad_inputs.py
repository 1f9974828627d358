"""Bad inputs of the learners and evaluate give one-line errors naming the argument."""
import numpy as np
import pytest

from rvf_tabular import evaluate
from rvf_tabular.envs import y_chain
from rvf_tabular.rtd import RTDConfig, rtd
from rvf_tabular.sampling import sample_episodes, seed_streams
from rvf_tabular.td import td_lambda


def _batch():
    mdp = y_chain()
    return mdp, sample_episodes(mdp, seed_streams(0, 2), 2)


def _nan_at(table, row, col=0):
    t = np.array(table, dtype=float)
    t[row, col] = np.nan
    return t


@pytest.mark.parametrize("call, message", [
    (lambda m, ep: rtd(ep, _nan_at(m.one_hot_features(), 2), alpha=0.5, lam=0.9, gamma=1.0),
     r"phi must be finite, got NaN or inf in rows \[2\]"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0,
                       beta_features=_nan_at(m.one_hot_features(), 1)), r"beta_features must be finite"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), w0=np.full(8, np.inf), alpha=0.5, lam=0.9, gamma=1.0),
     "w0 must be finite"),
    (lambda m, ep: td_lambda(ep, np.ones(10), alpha=0.1, lam=0.5, gamma=1.0),
     r"phi must have shape \(n_states \+ 1, F\) = \(10, F\) with F >= 1, got shape \(10,\)"),
    (lambda m, ep: td_lambda(ep, np.zeros((10, 0)), alpha=0.1, lam=0.5, gamma=1.0), r"F >= 1, got shape \(10, 0\)"),
    (lambda m, ep: td_lambda(ep, m.one_hot_features(), w0=np.zeros(3), alpha=0.1, lam=0.5, gamma=1.0),
     r"w0 must be a scalar or have shape \(8,\), got shape \(3,\)"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=np.zeros(3), lam=0.9, gamma=1.0),
     r"alpha must be a scalar or have shape \(2,\)"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, omega0=np.zeros(2)),
     r"omega0 must be a finite scalar or have shape \(8,\)"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, stepsize=1),
     r"rtd got unknown options \['stepsize'\]"),
    (lambda m, ep: rtd(ep, m.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, threshold="high"),
     r"threshold must be a number, got 'high'"),
    (lambda m, ep: evaluate(m, "td0", episodes=1, features=np.ones(10)), r"features must have shape"),
    (lambda m, ep: evaluate(m, "td0", episodes=1, features=_nan_at(m.one_hot_features(), 0)),
     r"features must be finite"),
])
def test_bad_learner_input_is_one_line_naming_the_argument(call, message):
    mdp, ep = _batch()
    with pytest.raises((ValueError, TypeError), match=message) as info:
        call(mdp, ep)
    assert "\n" not in str(info.value)


@pytest.mark.bitwise
def test_rtd_config_validates_once_and_is_reusable():
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    mdp, ep = _batch()
    cfg = RTDConfig(alpha=0.5, lam=0.9, gamma=1.0)
    a = rtd(ep, mdp.one_hot_features(), config=cfg)
    b = rtd(ep, mdp.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0)
    np.testing.assert_array_equal(a.weights, b.weights)
    with pytest.raises(ValueError, match="bootstrap must be one of"):
        RTDConfig(bootstrap="q")
    with pytest.raises(TypeError, match="config must be an RTDConfig"):
        rtd(ep, mdp.one_hot_features(), config={"alpha": 0.5})


def test_learners_given_an_mdp_check_their_probe_paths():
    from rvf_tabular.gru import gru
    mdp, ep = _batch()
    with pytest.raises(ValueError, match=r"probe\[0\] takes an impossible step 1 -> 6"):
        rtd(ep, mdp.one_hot_features(), alpha=0.5, lam=0.9, gamma=1.0, probe=[[0, 1, 6]], mdp=mdp)
    with pytest.raises(ValueError, match=r"probe\[0\] must start in a start state"):
        gru(ep, alpha=0.5, lam=0.9, probe=[[2, 3]], mdp=mdp)
