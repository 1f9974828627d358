"""theory.simulate: tabular RTD(0) with fixed beta and threshold C, as a stochastic approximation of T^beta."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from theory.checks import adversarial_search, fixed_point
from theory.markov import random_ergodic_chains
from theory.operator import rtd_operator
from theory.simulate import simulate_rtd0


@settings(max_examples=4)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.3, 0.6]))
def test_rtd0_lands_on_the_fixed_point_of_the_operator(seed, C):
    rng = np.random.default_rng(seed)
    B, n, gamma = 6, 3, 0.6
    P = random_ergodic_chains(B, n, rng, concentration=1.0, floor=0.05)
    r = rng.uniform(1.0, 1.25, (B, n))
    beta = rng.uniform(max(C, 0.3), 1.0, (B, n))
    op = rtd_operator(P, r, beta, gamma, C)
    V_star = fixed_point(op.M, op.b)
    assert np.isfinite(V_star).all()
    V0 = V_star + rng.choice([-1.0, 1.0], (B, n))           # start at distance 1 in every state
    run = simulate_rtd0(P, r, beta, gamma, C, V0, 25_000, rng)
    err = np.abs(run.V - V_star).max(-1)
    assert (run.diverged_at < 0).all()
    assert np.all(err <= 0.03), err                          # from 1.0 to within 3% of the start distance


def test_rtd0_with_c0_beta1_is_td0_and_lands_on_the_bellman_fixed_point():
    rng = np.random.default_rng(1)
    P = random_ergodic_chains(2, 4, rng, floor=0.05)
    r = rng.uniform(1, 2, (2, 4))
    V_bellman = np.linalg.solve(np.eye(4) - 0.5 * P, r[..., None])[..., 0]
    run = simulate_rtd0(P, r, np.ones((2, 4)), 0.5, 0.0, np.zeros((2, 4)), 30_000, rng)
    assert np.abs(run.V - V_bellman).max() <= 0.03


@pytest.mark.bitwise
def test_rtd0_is_bit_identical_for_the_same_seed():
    """Bit-identical on any machine: both runs do the same operations on arrays of the same shapes in
    one process, and NumPy and BLAS use one kernel per shape and thread count."""
    rng = np.random.default_rng(2)
    P = random_ergodic_chains(3, 3, rng)
    r, beta = rng.uniform(1, 1.2, (3, 3)), rng.uniform(0.3, 1, (3, 3))
    a = simulate_rtd0(P, r, beta, 0.5, 0.2, np.ones((3, 3)), 500, np.random.default_rng(9))
    b = simulate_rtd0(P, r, beta, 0.5, 0.2, np.ones((3, 3)), 500, np.random.default_rng(9))
    assert np.array_equal(a.V, b.V) and np.array_equal(a.history, b.history)


def test_without_threshold_the_fixed_point_can_be_unstable_and_rtd0_leaves_it():
    # The search finds (C = 0) a chain whose M has a real eigenvalue > 1: the mean ODE of RTD(0) is unstable.
    # Confirm it independently with the Monte Carlo operator, then start RTD(0) exactly at V*.
    found = adversarial_search(0.5, 0.8, 0.0, 5, np.random.default_rng(0), 0.05, "max_real_eigenvalue",
                               population=32, iters=200, p_floor=0.02)
    assert found["score"] > 1.05
    P, r, beta = found["P"], found["r"], found["beta"]
    mc = rtd_operator(P, r, beta, 0.5, 0.0, method="monte_carlo", seed=4, n_steps=200_000)
    assert np.linalg.eigvals(mc.M).real.max() > 1.02
    ex = rtd_operator(P, r, beta, 0.5, 0.0)
    V_star = fixed_point(ex.M[None], ex.b[None])
    run = simulate_rtd0(P[None], r[None], beta[None], 0.5, 0.0, V_star, 100_000, np.random.default_rng(5))
    dist = np.abs(run.history[:, 0] - V_star[0]).max(-1)
    # A stable fixed point keeps RTD(0) within ~0.01 of V* (test above); this one is left by > 0.3.
    assert dist[-1] > 0.3 and dist[-1] > 100 * dist[0]
