"""``gru_stream`` on streams whose per-visit features are one-hot of the state reads observation ids,
with the floats of the feature vectors, bit for bit.

The float path is forced by making ``inputs.visit_columns`` (as ``learners.gru`` sees it) answer
None; the id path must then give the same error curve, state predictions, parameters and divergence
marks (``gru._episodes`` says why: a one-hot ``einsum`` is its one product, the zero vector's +0,
the gradient sums skip zero terms only).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rvf_tabular.core.errors import DivergenceError, divergence_bound
from rvf_tabular.evaluate import run_task
from rvf_tabular.learners import gru as G
from rvf_tabular.processes.tasks import make_task, sample_feature_streams

pytestmark = pytest.mark.bitwise


def _bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.uint64) if a.dtype == np.float64 else a


def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(_bits(a), _bits(b))


def _outputs(out, err):
    ex = out.extras
    return dict(observed_error=err, state_predictions=ex["state_predictions"], unvisited=ex["unvisited"],
                diverged_at=out.diverged_at, **{k: ex["params"][k] for k in G.PARAM_NAMES})


def _spy_inputs(monkeypatch):
    """Record the dtype kind of every ``_input_block`` input (``"i"``: ids, ``"f"``: features)."""
    kinds, block = [], G._input_block

    def spy(S, obs):
        kinds.append(obs.dtype.kind)
        return block(S, obs)
    monkeypatch.setattr(G, "_input_block", spy)
    return kinds


def _both(monkeypatch, task, streams, hyper, on_divergence="mark"):
    """``run_task``'s GRU by ids (the default on one-hot streams) and on the feature vectors."""
    kinds = _spy_inputs(monkeypatch)
    ids = run_task(task, "gru", streams, hyper, on_divergence=on_divergence)
    used = set(kinds)
    with monkeypatch.context() as m:
        m.setattr(G, "visit_columns", lambda stream: None)
        kinds.clear()
        floats = run_task(task, "gru", streams, hyper, on_divergence=on_divergence)
        assert set(kinds) == {"f"}
    return _outputs(*ids), _outputs(*floats), used


@pytest.mark.parametrize("name, length", [("random_walk", 19), ("rvf_ychain", None), ("two_corridors", None)])
def test_one_hot_streams_read_ids_with_the_floats_of_the_features(monkeypatch, name, length):
    """Rows with their own alpha and lambda; rates of 60 and 200 diverge (marked, parameters restored)."""
    task = make_task(name, length)
    streams = sample_feature_streams(task, seed=0, seeds=4, episodes=5)
    hyper = dict(alpha=np.array([0.3, 60.0, 1.0, 200.0]), lam=np.array([0.9, 0.5, 0.0, 1.0]))
    ids, floats, used = _both(monkeypatch, task, streams, hyper)
    assert used == {"i"}
    assert (ids["diverged_at"] >= 0).any() and (ids["diverged_at"] < 0).any()
    for k in ids:
        assert same(ids[k], floats[k]), k


def test_episodes_of_different_lengths_run_the_zero_vector_past_their_end(monkeypatch):
    """The random walk's episodes differ in length: a row runs the step after its episode's end (the
    successor value) on the zero vector, id F, and its padded steps not at all."""
    task = make_task("random_walk", 19)
    streams = sample_feature_streams(task, seed=3, seeds=6, episodes=8)
    X, _, _, M, _, lengths = G._episodes(streams, streams.n_features)
    assert X.dtype.kind == "i" and len(set(lengths.ravel())) > 3
    assert np.all(X[~M] == streams.n_features) and np.all(X[M] < streams.n_features)
    hyper = dict(alpha=np.linspace(0.1, 2.0, 6), lam=0.9)
    ids, floats, _ = _both(monkeypatch, task, streams, hyper)
    for k in ids:
        assert same(ids[k], floats[k]), k


def test_a_cut_episode_reads_its_successor_value_on_the_zero_vector(monkeypatch):
    """A stream cut inside an episode: its last step's target reads the value after it (discount
    gamma, not 0), which the GRU computes on the zero vector: id F's +0 must be the einsum's."""
    task = make_task("random_walk", 19)
    full = sample_feature_streams(task, seed=1, seeds=4, episodes=6)
    k = int(full.valid.sum(axis=1).min()) * 2 // 3
    cut = {f: getattr(full, f)[:, :k] for f in ("states", "next_states", "rewards", "terminated", "starts",
                                                "valid", "discounts", "x", "x_next")}
    streams = dataclasses.replace(full, **cut)
    assert streams.valid.all() and (~streams.terminated[:, -1]).sum() >= 2     # rows cut inside an episode
    ids, floats, used = _both(monkeypatch, task, streams, dict(alpha=0.7, lam=np.array([0.9, 0.5, 0.0, 1.0])))
    assert used == {"i"}
    for k in ids:
        assert same(ids[k], floats[k]), k


def test_divergence_raises_at_the_same_row_and_episode(monkeypatch):
    task = make_task("random_walk", 19)
    streams = sample_feature_streams(task, seed=0, seeds=3, episodes=6)
    hyper = dict(alpha=np.array([0.5, 0.5, 300.0]), lam=0.9)
    raised = []
    for force_floats in (False, True):
        with monkeypatch.context() as m:
            if force_floats:
                m.setattr(G, "visit_columns", lambda stream: None)
            with pytest.raises(DivergenceError) as info:
                run_task(task, "gru", streams, hyper, on_divergence="raise")
            raised.append(str(info.value))
    assert raised[0] == raised[1]


def test_a_noisy_stream_keeps_the_feature_vectors(monkeypatch):
    task = make_task("ychain", 5)
    streams = sample_feature_streams(task, seed=0, seeds=4, episodes=5)
    assert G.visit_columns(streams) is None
    kinds = _spy_inputs(monkeypatch)
    out, _ = run_task(task, "gru", streams, dict(alpha=0.5, lam=0.9))
    assert set(kinds) == {"f"} and np.isfinite(out.extras["observed_error"]).all()


def test_evaluation_streams_must_have_the_training_features():
    task = make_task("random_walk", 19)
    streams = sample_feature_streams(task, seed=0, seeds=2, episodes=2)
    other = sample_feature_streams(make_task("random_walk", 7), seed=1, seeds=2, episodes=2)
    with pytest.raises(ValueError, match="features"):
        G.gru_stream(streams, alpha=0.5, lam=0.9, eval_streams=other, observed=[0], v_true=np.zeros(7))


def test_einsum_of_a_one_hot_or_zero_vector_is_the_gather():
    """What the id path relies on: with every ``W`` entry negative (every ``W_hi * 0`` is -0.0), the
    ``einsum`` of the zero vector is still +0, and that of ``1_c`` is column ``c`` (+0 where it is +0)."""
    rng = np.random.default_rng(0)
    for I in (1, 2, 3, 8, 19, 33, 64):
        W = -rng.uniform(0.1, 1.0, (3, 30, I))
        W[:, ::7, -1] = 0.0
        S = dict(W=W, Wt=G._stacked(dict(G.gru_init([rng] * 3, I, 10), W_z=W[:, :10], W_r=W[:, 10:20],
                                          W_n=W[:, 20:]))["Wt"])
        ids = rng.integers(0, I + 1, (3, 2, 70))
        X = np.eye(I + 1)[:, :I][ids]
        assert same(G._input_block(S, ids), G._input_block(S, X))


def test_rows_that_overflow_are_marked_alike_without_a_bound(monkeypatch):
    """With no bound (only non-finite parameters diverge) rates up to 1e300 take parameters to inf and
    gradients to inf or NaN, where the features' ``da * 0`` is NaN and the ids add nothing: the rows
    are marked at the same episode with the same parameters."""
    task = make_task("random_walk", 19)
    streams = sample_feature_streams(task, seed=2, seeds=4, episodes=6)
    ev = sample_feature_streams(task, seed=5, seeds=4, episodes=3)
    kw = dict(alpha=np.array([0.5, 1e150, 1e300, 40.0]), lam=0.9, eval_streams=ev, observed=task.observed,
              v_true=task.true_values(), on_divergence="mark")
    with divergence_bound(np.inf):
        ids = G.gru_stream(streams, **kw)
        monkeypatch.setattr(G, "visit_columns", lambda stream: None)
        floats = G.gru_stream(streams, **kw)
    assert (ids.diverged_at[1:3] >= 0).all()
    a, b = _outputs(ids, ids.extras["observed_error"]), _outputs(floats, floats.extras["observed_error"])
    for k in a:
        assert same(a[k], b[k]), k
