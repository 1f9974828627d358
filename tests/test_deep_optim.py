"""Adam with parameter groups and global-norm clipping against hand-computed values."""
import math

import numpy as np
import pytest

from rvf_tabular.deep.optim import Adam, ParamGroup, clip_by_global_norm


def test_clip_by_global_norm_scales_to_max_norm_and_returns_the_norm():
    g = np.array([3.0, 4.0])
    norm = clip_by_global_norm(g, max_norm=0.5)
    assert norm == 5.0
    np.testing.assert_allclose(g, np.array([3.0, 4.0]) * 0.5 / (5.0 + 1e-6), rtol=0, atol=1e-16)


def test_clip_by_global_norm_leaves_small_gradients_alone():
    g = np.array([0.3, -0.4])
    assert clip_by_global_norm(g, max_norm=1.0) == pytest.approx(0.5)
    np.testing.assert_array_equal(g, [0.3, -0.4])


def test_adam_two_steps_match_hand_computation():
    p = np.array([1.0, -2.0])
    opt = Adam(2, [ParamGroup("all", slice(0, 2), lr=0.1)], betas=(0.9, 0.999), eps=1e-5, dtype=np.float64)
    opt.step(p, np.array([0.5, -0.1]))
    # step 1: m_hat = g, v_hat = g^2 -> p -= lr * g / (|g| + eps)
    expected1 = np.array([1.0 - 0.1 * 0.5 / (0.5 + 1e-5), -2.0 + 0.1 * 0.1 / (0.1 + 1e-5)])
    np.testing.assert_allclose(p, expected1, rtol=1e-14)
    opt.step(p, np.array([-0.5, 0.2]))
    # step 2 by hand: m = 0.9 m1 + 0.1 g2, v = 0.999 v1 + 0.001 g2^2
    m = np.array([0.9 * 0.05 + 0.1 * -0.5, 0.9 * -0.01 + 0.1 * 0.2])          # [-0.005, 0.011]
    v = np.array([0.999 * 0.00025 + 0.001 * 0.25, 0.999 * 0.00001 + 0.001 * 0.04])
    bc1, bc2 = 1 - 0.9**2, 1 - 0.999**2
    expected2 = expected1 - 0.1 / bc1 * m / (np.sqrt(v) / math.sqrt(bc2) + 1e-5)
    np.testing.assert_allclose(p, expected2, rtol=1e-13)
    np.testing.assert_allclose(m, [-0.005, 0.011], rtol=1e-12)
    assert opt.t == 2


def test_adam_groups_have_their_own_learning_rate_and_clip():
    p = np.zeros(4)
    groups = [ParamGroup("a", slice(0, 2), lr=0.1, max_grad_norm=0.5), ParamGroup("b", slice(2, 4), lr=0.01)]
    opt = Adam(4, groups, eps=1e-5, dtype=np.float64)
    g = np.array([3.0, 4.0, 3.0, 4.0])
    norms = opt.step(p, g)
    assert norms == {"a": 5.0}
    # group a is clipped to norm 0.5, but Adam's first step is invariant to gradient scale:
    # each coordinate moves by lr * g / (|g| + eps), with g the clipped gradient
    ga = np.array([3.0, 4.0]) * 0.5 / (5.0 + 1e-6)
    np.testing.assert_allclose(p[:2], -0.1 * ga / (np.abs(ga) + 1e-5), rtol=1e-14)
    np.testing.assert_allclose(p[2:], -0.01 * np.array([3.0, 4.0]) / (np.array([3.0, 4.0]) + 1e-5), rtol=1e-14)
    np.testing.assert_allclose(g[:2], ga, rtol=1e-15)      # clipping happened in place on the slice
    np.testing.assert_array_equal(g[2:], [3.0, 4.0])


def test_linear_annealing_sets_every_group_to_a_fraction_of_its_base_lr():
    opt = Adam(3, [ParamGroup("a", slice(0, 2), 3e-4), ParamGroup("b", slice(2, 3), 1e-3)])
    opt.set_lr_fraction(0.25)
    assert [g.lr for g in opt.groups] == [pytest.approx(7.5e-5), pytest.approx(2.5e-4)]


def test_bad_groups_are_rejected():
    with pytest.raises(ValueError, match="lr"):
        ParamGroup("a", slice(0, 1), lr=0.0)
    with pytest.raises(ValueError, match="max_grad_norm"):
        ParamGroup("a", slice(0, 1), lr=1e-3, max_grad_norm=-1.0)
    with pytest.raises(ValueError, match="overlap"):
        Adam(3, [ParamGroup("a", slice(0, 2), 1e-3), ParamGroup("b", slice(1, 3), 1e-3)])


def _adam_per_group(p, m, v, g, groups, t, b1=0.9, b2=0.999, eps=1e-5):
    """Reference: the Adam step written group by group, in the step's order of float32 operations."""
    bc1, bc2_sqrt = 1.0 - b1 ** t, math.sqrt(1.0 - b2 ** t)
    for sl, lr in groups:
        m[sl] = m[sl] * b1 + g[sl] * (1.0 - b1)
        v[sl] = v[sl] * b2 + (g[sl] * g[sl]) * (1.0 - b2)
        p[sl] -= m[sl] / (np.sqrt(v[sl]) / bc2_sqrt + eps) * (lr / bc1)


@pytest.mark.bitwise
def test_adam_one_pass_over_adjacent_groups_is_bit_identical_to_a_pass_per_group_and_skips_gaps():
    """Bit-identical on any machine: elementwise arithmetic, the same operations in the same order per
    element, no BLAS and no reduction across rows."""
    rng = np.random.default_rng(3)
    size, groups = 9, [(slice(5, 8), 1e-3), (slice(0, 2), 3e-4), (slice(2, 5), 7e-2)]   # index 8 in no group
    opt = Adam(size, [ParamGroup(str(i), sl, lr) for i, (sl, lr) in enumerate(groups)])
    assert opt._runs == [slice(0, 8)]
    p = rng.standard_normal(size).astype(np.float32)
    ref_p, ref_m, ref_v = p.copy(), np.zeros(size, np.float32), np.zeros(size, np.float32)
    for t in range(1, 4):
        g = rng.standard_normal(size).astype(np.float32)
        opt.step(p, g.copy())
        _adam_per_group(ref_p, ref_m, ref_v, g, groups, t)
        np.testing.assert_array_equal(p, ref_p)
        np.testing.assert_array_equal(opt.m, ref_m)
    assert opt.m[8] == 0.0 and opt.v[8] == 0.0
