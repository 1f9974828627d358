"""``TransitionStream`` checks its arrays when it is built: every field, one line naming it and what it
allows; every stream the library builds passes, and the checks cost little next to building it."""
import time

import numpy as np
import pytest

from rvf_tabular.processes.envs import random_walk, y_chain
from rvf_tabular.processes.sampling import TransitionStream, check_stream, per_visit, sample_episodes, seed_streams
from rvf_tabular.processes.tasks import make_task, sample_feature_streams


def tabular(**change):
    """Two rows of the 5-state walk laid end to end, as ``Episodes.as_streams`` gives them, with ``change``."""
    s = sample_episodes(random_walk(5), seed_streams(0, 2), 3).as_streams()
    fields = dict(states=s.states, next_states=s.next_states, rewards=s.rewards, terminated=s.terminated,
                  starts=s.starts, valid=s.valid, discounts=s.discounts, n_states=s.n_states, gamma=1.0)
    fields.update(change)
    return TransitionStream(**fields)


S = sample_episodes(random_walk(5), seed_streams(0, 2), 3).as_streams()
B, T = S.shape


def _set(a, idx, value):
    a = a.copy()
    a[idx] = value
    return a


LAST = int(S.valid[0].sum()) - 1           # row 0's last valid transition (it terminates)
PAD = (1, T - 1) if not S.valid[1, -1] else None


@pytest.mark.parametrize("change, message", [
    (dict(rewards=S.rewards[:, :-1]), r"rewards must have shape \(2, \d+\) \(rows, transitions\) like states, got \(2, \d+\)"),
    (dict(next_states=S.next_states[:-1]), r"next_states must have shape \(2, \d+\)"),
    (dict(valid=S.valid[:, :, None]), "valid must have shape"),
    (dict(discounts=S.discounts.T), "discounts must have shape"),
    (dict(rewards=S.rewards.astype(complex)), "rewards must be of real numbers, got dtype complex128"),
    (dict(rewards=S.rewards.tolist()), "rewards must be a NumPy array of real numbers, got list"),
    (dict(terminated=S.terminated.astype(int)), "terminated must be of booleans, got dtype int64"),
    (dict(starts=S.starts.astype(float)), "starts must be of booleans, got dtype float64"),
    (dict(states=S.states.astype(float)), r"states must be a \(rows, transitions\) integer array of state indices"),
    (dict(states=_set(S.states, (0, 1), -1)), r"states must be state indices in \[0, 5\] \(5: terminal\), got -1 at row 0, transition 1"),
    (dict(next_states=_set(S.next_states, (1, 0), 6)), r"next_states must be state indices in \[0, 5\] .* got 6 at row 1, transition 0"),
    (dict(states=_set(S.states, (0, 1), 5)), "states must be below 5 on valid transitions"),
    (dict(terminated=_set(S.terminated, (0, LAST), False)), "terminated must be True exactly where next_states is the terminal state 5"),
    (dict(rewards=_set(S.rewards, (1, 2), np.nan)), "rewards must be finite, got NaN or inf at row 1, transition 2"),
    (dict(discounts=_set(S.discounts, (0, 0), 1.5)), r"discounts must be in \[0, 1\], got a discount of 1.5 at row 0, transition 0"),
    (dict(discounts=_set(S.discounts, (0, 0), -0.1)), r"discounts must be in \[0, 1\]"),
    (dict(discounts=_set(S.discounts, (0, 0), np.inf)), "discounts must be finite"),
    (dict(starts=_set(S.starts, (0, 0), False)), "starts must be True on each row's first transition, got False in row 0"),
    (dict(starts=_set(S.starts, (0, LAST + 1), False)) if LAST + 1 < T and S.valid[0, LAST + 1] else
     dict(starts=_set(S.starts, (1, int(np.flatnonzero(S.terminated[1] & S.valid[1])[0]) + 1), False)),
     "starts must be True after a terminated transition"),
    (dict(valid=_set(S.valid, (0, 0), False)), r"valid must mark a prefix of each row \(padding at the end only\)"),
    (dict(n_states=0), r"n_states must be an integer >= 1, got 0"),
    (dict(n_states=True), "n_states must be an integer >= 1, got True"),
    (dict(gamma=1.5), r"gamma must be a number in \[0, 1\], got 1.5"),
    (dict(gamma="0.9"), "gamma must be a number"),
    (dict(states=S.states[:, :0], next_states=S.next_states[:, :0], rewards=S.rewards[:, :0],
          terminated=S.terminated[:, :0], starts=S.starts[:, :0], valid=S.valid[:, :0], discounts=S.discounts[:, :0]),
     r"at least one row and one transition \(T > 0\)"),
    (dict(x=np.zeros((B, T, 2))), "x and x_next go together"),
    (dict(x=np.zeros((B, T, 2)), x_next=np.zeros((B, T, 3))), r"x_next must have shape \(2, \d+, 2\)"),
    (dict(x=np.zeros((B, T - 1, 2)), x_next=np.zeros((B, T - 1, 2))), r"x must be a \(rows, transitions, F\) array"),
    (dict(x=np.zeros((B, T, 0)), x_next=np.zeros((B, T, 0))), "F >= 1"),
    (dict(x=_set(np.zeros((B, T, 2)), (0, 3, 1), np.inf), x_next=np.zeros((B, T, 2))), "x must be finite, got NaN or inf at row 0, transition 3"),
])
def test_a_stream_that_breaks_its_contract_is_one_line_naming_the_field(change, message):
    with pytest.raises(ValueError, match=message) as exc:
        tabular(**change)
    assert str(exc.value).startswith("TransitionStream: ") and "\n" not in str(exc.value)


def test_continuous_states_are_real_finite_and_shaped_alike():
    s = tabular()
    cont = dict(rewards=s.rewards, terminated=s.terminated, starts=s.starts, valid=s.valid)
    X = np.zeros((B, T, 4))
    TransitionStream(states=X, next_states=X.copy(), **cont)                      # CartPole's layout
    with pytest.raises(ValueError, match=r"next_states must have shape \(2, \d+, 4\)"):
        TransitionStream(states=X, next_states=X[..., :3], **cont)
    with pytest.raises(ValueError, match="states must be finite"):
        TransitionStream(states=_set(X, (0, 0, 0), np.nan), next_states=X, **cont)
    with pytest.raises(ValueError, match="continuous states"):
        TransitionStream(states=X.astype(complex), next_states=X, **cont)


def test_every_stream_the_library_builds_passes_and_rows_selected_stay_valid():
    from rvf_tabular.evaluate import _stack_streams
    from rvf_tabular.linear.cartpole import LinearPolicy, sample_streams
    from rvf_tabular.linear.features import Observation, observe_stream
    ep = sample_episodes(y_chain(), seed_streams(0, 3), 4)
    s = ep.as_streams()
    for stream in (s, s.select([2, 0, 0]), per_visit(s, y_chain().one_hot_features())):
        check_stream(stream)
    tasks = [make_task("ychain", n) for n in (5, 10)]
    streams = [sample_feature_streams(t, seed=0, seeds=2, episodes=3) for t in tasks]
    check_stream(_stack_streams(streams, max(t.n_states for t in tasks), max(x.shape[1] for x in streams)))
    cp = sample_streams(LinearPolicy(), [np.random.default_rng(i) for i in range(2)], 50)
    check_stream(observe_stream(cp, Observation(noise=0.1), [np.random.default_rng(i) for i in range(2)]))
    with pytest.raises(ValueError, match=r"rows must be a non-empty list of rows in \[0, 3\)"):
        s.select([3])


def test_the_checks_cost_little_next_to_building_the_stream():
    task = make_task("elevator", 25)
    t0 = time.perf_counter()
    s = sample_feature_streams(task, seed=0, seeds=40, episodes=200)
    built = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(5):
        check_stream(s)
    assert (time.perf_counter() - t0) / 5 < 0.2 * built
