"""RTD's whole-episode kernel by state index (``rtd.Indexed``, ``rtd._index_forward``, ``rtd._at_columns``)
gives the dense path's floats bit for bit on one-hot features: the suite's 19-state random walk (per-visit
features one-hot of the state) and a one-hot table, RTD with beta on the value's features and on the
observation type, O-RTD, the forward view with both bootstraps, per-row settings, rows that diverge and
beta saturating at 1. The dense path is the same code with the columns withheld (``visit_columns`` None)."""
import numpy as np
import pytest

from rvf_tabular.learners import rtd as R
from rvf_tabular.learners import run
from rvf_tabular.processes.sampling import sample_episodes, seed_streams
from rvf_tabular.processes.tasks import make_task, sample_feature_streams

pytestmark = pytest.mark.bitwise

TASK = make_task("random_walk", 19)
ALPHA = np.array([0.05, 0.3, 1.0, 30.0, 300.0, 3000.0])          # the last three diverge


def bits(a):
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).view(np.uint64)


def assert_same(a, b):
    assert a.weights.shape == b.weights.shape
    assert np.array_equal(bits(a.weights), bits(b.weights))
    assert np.array_equal(a.diverged_at, b.diverged_at)
    assert sorted(a.extras) == sorted(b.extras)
    for k in a.extras:
        assert np.array_equal(bits(a.extras[k]), bits(b.extras[k])), k


def dense(monkeypatch, fn):
    """``fn()`` with the one-hot columns withheld: the dense path."""
    with monkeypatch.context() as m:
        m.setattr(R, "visit_columns", lambda stream: None)
        return fn()


def feature_stream():
    return sample_feature_streams(TASK, seed=3, seeds=ALPHA.size, episodes=40)


def table_stream():
    return sample_episodes(TASK.mdp, seed_streams(5, ALPHA.size), 40).as_streams()


SETTINGS = [
    ("rtd", dict(alpha_beta=np.array([0.1, 1.0, 10.0, 1.0, 1.0, 1.0]))),
    ("rtd", dict(alpha_beta=3.0, bootstrap="v", beta_reg=0.2)),
    ("rtd", dict(alpha_beta=np.array([0.1, 1.0, 10.0, 100.0, 1000.0, 30.0]), omega0=37.0)),   # beta = 1
    ("rtd", dict(alpha_beta=10.0, reward_adjust=True, lam=0.5)),
    ("rtd:beta_features=observation_type", dict(alpha_beta=np.array([0.1, 1.0, 10.0, 100.0, 1.0, 1.0]))),
    ("rtd:beta_features=observation_type", dict(alpha_beta=30.0, omega0=36.5, bootstrap="v")),
    ("ortd", dict(beta=0.4)),
    ("ortd", dict(beta=1.0, bootstrap="v")),
    ("ortd", dict(beta=np.linspace(0.0, 1.0, 19), reward_adjust=True)),
]


def _run(method, data, features, kw):
    kw = dict(kw)
    if "beta_features" in method:
        method, kw["beta_features"] = "rtd", TASK.observation_type_features()
    return run(method, data, features, gamma=1.0, on_divergence="mark", view="offline",
               **{"lam": 0.9, "alpha": ALPHA, **kw})


@pytest.mark.parametrize("method, kw", SETTINGS)
@pytest.mark.parametrize("source", ["visits", "table"])
def test_forward_view_by_index_gives_the_dense_floats(monkeypatch, method, kw, source):
    data, features = (feature_stream(), None) if source == "visits" else (table_stream(), TASK.phi)
    calls = []
    with monkeypatch.context() as m:
        m.setattr(R, "_index_forward", lambda *a: calls.append(1) or _index_forward(*a))
        fast = _run(method, data, features, kw)
    assert calls                                            # the index path ran
    slow = dense(monkeypatch, lambda: _run(method, data, features, kw))
    assert_same(fast, slow)
    if "alpha_beta" in kw and "omega0" not in kw and source == "visits":
        assert (fast.diverged_at[3:] >= 0).any() and (fast.diverged_at[:2] < 0).all()


_index_forward = R._index_forward


def episode(stream, e):
    src, lengths = R.episode_slots(stream)
    L = max(int(lengths[:, e].max()), 1)
    return (*R.episode_arrays(stream, src[:, e], L), L)


@pytest.mark.parametrize("omega0", [0.0, 36.8, 37.0])
def test_the_traces_are_the_dense_ones_too(omega0):
    """The state after each episode: the parameters and V^beta bit for bit, the traces up to the sign of a
    zero (``Indexed``: omega's trace where beta saturates at 1 is where the two differ)."""
    stream = feature_stream()
    cols = R.visit_columns(stream).copy()
    cols[-1] = stream.n_features
    cfg = R.RTDConfig(alpha=ALPHA[:3] * 3, alpha_beta=np.array([3.0, 30.0, 300.0]), lam=0.9, gamma=1.0,
                      view="offline").for_batch(3)
    theta, omega = np.zeros((3, 19)), np.full((3, 19), omega0)
    for e in range(6):
        X, Ob, Rw, D, M, L = episode(stream, e)
        X, Ob, Rw, D, M = X[:3], Ob[:3], Rw[:3], D[:3], M[:3]
        Bt = lambda om, t, k: R.sigmoid(np.einsum("bkf,bf->bk", X[:, t:t + k], om))  # noqa: E731
        v = np.einsum("bkf,bf->bk", X, theta)
        G = R.lambda_returns(Rw, D, R.rvf_values(v, Bt(omega, 0, L + 1))[:, 1:], cfg.lam.reshape(-1, 1))
        start = R.RTDState.start(theta, omega)
        fast = R._fused_episode(start, X, X, Bt, Rw, D, M, L, G, cfg, (cols[Ob], cols[Ob]))
        slow = R._fused_episode(start, X, X, Bt, Rw, D, M, L, G, cfg)
        for name, a, b in zip(R.RTDState._fields, fast, slow):
            assert np.array_equal(a, b) and np.array_equal(np.isnan(a), np.isnan(b)), (e, name)
            if name in ("theta", "omega", "vbeta"):
                assert np.array_equal(bits(a), bits(b)), (e, name)
        theta, omega = slow.theta.copy(), slow.omega.copy()


def test_values_and_beta_by_column():
    rng = np.random.default_rng(0)
    w = rng.standard_normal((4, 6))
    w[0, 2] = 0.0
    C = rng.integers(0, 7, (4, 9))                            # column 6: a zero vector
    X = np.eye(7)[:, :6][C]
    assert np.array_equal(bits(R._at_columns(w, C)), bits(np.einsum("bkf,bf->bk", X, w)))


def test_negative_zero_starts_run_densely(monkeypatch):
    stream = feature_stream()
    calls = []
    monkeypatch.setattr(R, "_index_forward", lambda *a: calls.append(1) or _index_forward(*a))
    run("rtd", stream, None, w0=np.where(np.arange(19) == 4, -0.0, 0.0), gamma=1.0, view="offline", lam=0.9,
        alpha=0.1, on_divergence="mark")
    run("rtd", stream, None, gamma=1.0, view="offline", lam=0.9, alpha=0.1, omega0=-0.0, on_divergence="mark")
    assert not calls
