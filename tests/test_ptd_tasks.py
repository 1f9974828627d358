"""The PTD paper's tasks: geometry, true values, the observation model and the seed protocol."""
import numpy as np
import pytest

from rvf_tabular.processes.tasks import (make_task, ptd_elevator, ptd_y_chain, random_walk_task, rvf_y_chain_task,
                                         sample_feature_streams)


@pytest.mark.parametrize("n", [5, 10])
def test_y_chain_true_values_and_episode_length(n):
    task = ptd_y_chain(n)
    np.testing.assert_allclose(task.true_values()[task.observed], [0.5, 2.0, -1.0], atol=1e-12)
    s = sample_feature_streams(task, seed=0, seeds=3, episodes=6)
    lengths = np.bincount(s.episode[0][s.valid[0]])
    assert np.all(lengths == n + 1)  # 0 -> branch of n states -> terminal
    ends = s.states[s.last]
    assert set(ends.tolist()) <= {n, 2 * n}
    np.testing.assert_array_equal(s.rewards[s.last], np.where(ends == n, 2.0, -1.0))


@pytest.mark.parametrize("n", [5, 10])
def test_elevator_true_values_geometry_and_reward_noise(n):
    task = ptd_elevator(n)
    names = [task.mdp.state_name(i) for i in task.observed]
    assert names == ["(0,3)", f"({n+1},4)", f"({n+1},2)", f"({2*n+2},3)", f"({2*n+2},5)", f"({2*n+2},1)"]
    np.testing.assert_allclose(task.true_values()[task.observed], [2.0, 2.5, 1.5, 2.0, 3.0, 1.0], atol=1e-12)
    s = sample_feature_streams(task, seed=1, seeds=4, episodes=400)
    assert np.all(np.bincount(s.episode[0][s.valid[0]]) == 2 * n + 3)
    goal_mean = {f"({2*n+2},{y})": y / 2 + 0.5 for y in (5, 3, 1)}
    ends = s.states[s.last]
    resid = s.rewards[s.last] - np.array([goal_mean[task.mdp.state_name(i)] for i in ends])
    assert abs(resid.mean()) < 0.02 and abs(resid.std() - 0.2) < 0.01  # 1600 draws of N(0, 0.2^2)


def test_noisy_states_show_fresh_gaussian_vectors_and_observed_states_their_one_hot():
    task = ptd_y_chain(10)
    s = sample_feature_streams(task, seed=5, seeds=2, episodes=200)
    noisy = np.append(task.noisy, False)[s.states] & s.valid
    z = s.x[noisy]
    assert abs(z.mean() - 0.5) < 0.02 and abs(z.std() - 1.0) < 0.02
    assert np.unique(z[:, 0]).size == z.shape[0]  # a fresh vector at every visit
    full = ~np.append(task.noisy, True)[s.states] & s.valid
    np.testing.assert_array_equal(s.x[full], task.phi[s.states[full]])
    # x_next is the vector seen at the next step of the same episode, 0 into the terminal state.
    inner = s.valid[:, :-1] & (s.next_states[:, :-1] < task.n_states)
    np.testing.assert_array_equal(s.x_next[:, :-1][inner], s.x[:, 1:][inner])
    assert np.all(s.x_next[s.valid & (s.next_states == task.n_states)] == 0.0)


@pytest.mark.bitwise
def test_same_seed_same_streams_and_error_measure():
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    task = ptd_elevator(5)
    a = sample_feature_streams(task, seed=7, seeds=2, episodes=5)
    b = sample_feature_streams(ptd_elevator(5), seed=7, seeds=2, episodes=5)  # a fresh draw, not a kept copy
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    w_true = np.zeros(6)
    w_true[:] = task.true_values()[task.observed]  # one-hot observed states: w = v_pi is exact
    assert task.error(w_true) == pytest.approx(0.0, abs=1e-24)
    assert task.error(np.zeros(6)) == pytest.approx(np.mean(np.array([2, 2.5, 1.5, 2, 3, 1]) ** 2))


def test_paper_parameters_per_state():
    t = ptd_elevator(5)
    full = ~t.noisy
    assert np.all(t.params["beta"][full] == 1) and np.all(t.params["beta"][~full] == 0)
    assert np.all(t.params["lam_td"][~full] == 0.99) and np.all(t.params["lam_td"][full] == 0)
    np.testing.assert_array_equal(t.params["lam_etd"], 1 - t.params["beta"])
    assert np.all(ptd_y_chain(5).params["lam_td"][ptd_y_chain(5).noisy] == 1.0)
    rw = random_walk_task(19, beta=0.25)
    assert rw.n_states == 19 and np.all(rw.params["beta"] == 0.25) and not rw.noisy.any()
    assert rvf_y_chain_task().observed.size == 7


def test_bad_task_arguments_are_one_line_errors():
    with pytest.raises(ValueError, match="n .the chain length. must be an integer >= 2"):
        ptd_y_chain(1)
    with pytest.raises(ValueError, match="task must be one of"):
        make_task("maze")
    with pytest.raises(ValueError, match="seeds must be a positive integer"):
        sample_feature_streams(ptd_y_chain(5), seed=0, seeds=0)


def test_repeated_streams_are_copies_equal_to_a_fresh_draw():
    """A repeated call on one task object returns a copy of the kept streams: equal, bit for bit, to a
    draw on a new task object, and a caller's change to its copy never reaches a later call."""
    fields = ("states", "next_states", "rewards", "terminated", "starts", "valid", "discounts", "x", "x_next")
    task = random_walk_task(7)
    first = sample_feature_streams(task, seed=3, seeds=3, episodes=6)
    first.x[...] = np.nan
    first.rewards[...] = 99.0
    again = sample_feature_streams(task, seed=3, seeds=3, episodes=6)
    fresh = sample_feature_streams(random_walk_task(7), seed=3, seeds=3, episodes=6)
    for name in fields:
        np.testing.assert_array_equal(getattr(again, name), getattr(fresh, name), err_msg=name)
        assert not np.shares_memory(getattr(again, name), getattr(first, name)), name
    assert np.isfinite(again.x).all()
    other = sample_feature_streams(task, seed=4, seeds=3, episodes=6)  # another seed is another draw
    assert not np.array_equal(other.rewards, again.rewards)


def test_the_divergence_bound_is_ten_times_the_largest_true_value_and_a_run_beyond_it_is_marked():
    from dataclasses import replace

    from rvf_tabular.evaluate import run_task

    assert [make_task(*t).divergence_bound for t in (("ychain", 10), ("elevator", 25), ("random_walk", 19))] \
        == [10 * 2.0, 10 * 3.0, pytest.approx(10 * 0.9)]
    task = ptd_y_chain(5)
    assert replace(task, divergence_bound=1e3).divergence_bound == 1e3          # a given bound is kept
    streams = sample_feature_streams(task, seed=0, seeds=3, episodes=4)
    out, _ = run_task(task, "td0", streams, dict(alpha=0.0, w0=np.array([19.0, 2.0, -1.0])))
    assert (out.diverged_at == -1).all()                                      # within 10 x max |v_pi| = 20
    out, _ = run_task(task, "td0", streams, dict(alpha=0.0, w0=np.array([21.0, 2.0, -1.0])))
    assert (out.diverged_at >= 0).all()                                       # beyond it: reported, not averaged
