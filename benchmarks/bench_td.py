"""Speed-up of the vectorised TD learners over a straightforward per-seed Python loop.

19-state random walk, 10 episodes, alpha 0.2, lambda 0.8, at 100 seeds (the issue's setting) and at
1000 seeds. The baseline is the textbook loop: one seed at a time, one transition at a time, tabular
updates on a NumPy vector. Both run on the same sampled episodes and must give the same values
(checked), so only the speed differs. A lock-step NumPy step costs a roughly constant few tens of
microseconds up to about a thousand rows, while the scalar loop pays about 2 us per transition per
seed, so the ratio grows with the batch; the lock-step loop also runs as long as the seed with the
most transitions (about twice the mean here).

    python -m benchmarks.bench_td
"""
from __future__ import annotations

import time

import numpy as np

from rvf_tabular.envs import random_walk
from rvf_tabular.sampling import sample_episodes, seed_streams
from rvf_tabular.td import td0, td_lambda, true_online_td_lambda


def loop_td_lambda(ep, n_states, alpha, lam, gamma):
    """Per-seed, per-step accumulating TD(lambda) on a table: the loop a newcomer would write."""
    B, E, _ = ep.shape
    out = np.zeros((B, n_states + 1))
    for b in range(B):
        v = np.zeros(n_states + 1)
        for e in range(E):
            z = np.zeros(n_states + 1)
            for t in range(int(ep.lengths[b, e])):
                s, s1 = ep.states[b, e, t], ep.states[b, e, t + 1]
                delta = ep.rewards[b, e, t] + ep.discounts[b, e, t] * v[s1] - v[s]
                z *= gamma * lam
                z[s] += 1.0
                v += alpha * delta * z
                v[n_states] = 0.0
        out[b] = v
    return out[:, :n_states]


def loop_td0(ep, n_states, alpha):
    B, E, _ = ep.shape
    out = np.zeros((B, n_states + 1))
    for b in range(B):
        v = np.zeros(n_states + 1)
        for e in range(E):
            for t in range(int(ep.lengths[b, e])):
                s, s1 = ep.states[b, e, t], ep.states[b, e, t + 1]
                v[s] += alpha * (ep.rewards[b, e, t] + ep.discounts[b, e, t] * v[s1] - v[s])
        out[b] = v
    return out[:, :n_states]


def timed(fn, repeats=3):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        best = min(best, time.perf_counter() - t0)
    return best, res


def compare(n_seeds):
    mdp = random_walk(19)
    ep = sample_episodes(mdp, seed_streams(0, n_seeds), 10)
    phi = mdp.one_hot_features()
    rows = []
    t_vec, w = timed(lambda: td_lambda(ep, phi, alpha=0.2, lam=0.8, gamma=1.0).weights[:, -1])
    t_loop, v = timed(lambda: loop_td_lambda(ep, 19, 0.2, 0.8, 1.0), repeats=1)
    np.testing.assert_allclose(w, v, atol=1e-10)
    rows.append(("td_lambda (accumulating)", t_loop, t_vec))
    t_vec, w = timed(lambda: td0(ep, phi, alpha=0.2).weights[:, -1])
    t_loop, v = timed(lambda: loop_td0(ep, 19, 0.2), repeats=1)
    np.testing.assert_allclose(w, v, atol=1e-10)
    rows.append(("td0", t_loop, t_vec))
    t_one = 0.0
    for i in range(min(n_seeds, 100)):
        t_one += timed(lambda: true_online_td_lambda(ep.select([i]), phi, alpha=0.2, lam=0.8, gamma=1.0),
                       repeats=1)[0]
    t_one *= n_seeds / min(n_seeds, 100)
    t_vec, _ = timed(lambda: true_online_td_lambda(ep, phi, alpha=0.2, lam=0.8, gamma=1.0))
    rows.append(("true_online (vs itself 1 seed at a time)", t_one, t_vec))
    print(f"{n_seeds} seeds x 10 episodes, 19-state random walk, {int(ep.lengths.sum())} transitions")
    for name, tl, tv in rows:
        print(f"  {name:42s} loop {tl:7.3f} s   vectorised {tv:7.4f} s   speed-up {tl / tv:6.1f}x")


def main():
    for n in (100, 1000):
        compare(n)


if __name__ == "__main__":
    main()
