"""Parameter counts of the deep agents and the width of the larger PPO."""
import pytest
from hypothesis import given, settings, strategies as st

from rvf_tabular.deep.capacity import matching_ppo_width, param_count


def test_rppo_count_on_hopper_dimensions_matches_a_hand_count():
    D, A = 11, 3                                       # Hopper-v4
    actor = (D * 64 + 64) + (64 * 64 + 64) + (64 * A + A) + A
    v = (D * 64 + 64) + (64 * 64 + 64) + (64 + 1)
    assert param_count(D, A, "ppo") == actor + v == 10119
    assert param_count(D, A, "rppo") == actor + 2 * v == 15112
    gru_actor = D * 192 + 64 * 192 + 192 + (64 * A + A) + A
    assert param_count(D, A, "gru_ppo_window") == param_count(D, A, "gru_ppo_episode") == gru_actor + v
    assert param_count(D, A, "a2c") == param_count(D, A, "ppo") and param_count(D, A, "ra2c") == 15112
    assert param_count(D, A, "ppo_large") == param_count(D, A, "ppo", (80, 80))     # R-PPO's count's width


def test_every_built_in_algorithm_is_counted_by_its_name():
    from rvf_tabular.deep import algos
    from rvf_tabular.deep.capacity import COUNTED

    assert set(algos.BUILT_IN) == set(COUNTED)


@settings(max_examples=10)
@given(st.integers(1, 20), st.integers(1, 8), st.integers(1, 40))
def test_the_closed_form_behind_the_width_search_is_the_real_count(D, A, H):
    target = param_count(D, A, "ppo", (H, H))
    assert matching_ppo_width(D, A, target) == H         # an exact count gives back its width


def test_matching_width_is_the_nearest_count_to_rppo():
    for D, A in ((11, 3), (17, 6), (8, 2), (11, 1)):
        target = param_count(D, A, "rppo")
        H = matching_ppo_width(D, A, target)
        err = lambda h: abs(param_count(D, A, "ppo", (h, h)) - target)
        assert err(H) <= min(err(H - 1), err(H + 1))
    assert matching_ppo_width(11, 3, 15112) == 80 and matching_ppo_width(17, 6, 16462) == 80


def test_bad_arguments_are_rejected_naming_them():
    with pytest.raises(ValueError, match="algo"):
        param_count(3, 1, "sac")
    with pytest.raises(ValueError, match="target"):
        matching_ppo_width(3, 1, 0)
