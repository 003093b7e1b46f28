import numpy as np
import pytest

from fesapp.control.switching import argmin_lowest, select


def test_first_selection_is_always_taken_and_sets_last_switch():
    s = select(1, np.array([3.0, 1.0, 2.0]), None, dwell=5)
    assert (s.q_f, s.q, s.switched, s.last_switch) == (1, 1, False, 1)


def test_ties_go_to_the_lowest_index():
    assert argmin_lowest(np.array([2.0, 1.0, 1.0, 1.0])) == 1
    assert select(1, np.array([0.5, 0.5]), None, 1).q == 0


def test_dwell_one_follows_the_argmin_every_trial():
    s = select(1, np.array([1.0, 2.0]), None, 1)
    s = select(2, np.array([3.0, 2.0]), s, 1)
    assert s.q == 1 and s.switched and s.last_switch == 2
    s = select(3, np.array([1.0, 2.0]), s, 1)
    assert s.q == 0 and s.switched and s.last_switch == 3


def test_dwell_holds_the_selection_until_k_minus_ks_reaches_dwell():
    s = select(1, np.array([1.0, 2.0]), None, 3)  # k_s = 1
    s = select(2, np.array([3.0, 2.0]), s, 3)  # 2 - 1 < 3: hold
    assert (s.q_f, s.q, s.switched) == (1, 0, False)
    s = select(3, np.array([3.0, 2.0]), s, 3)  # 3 - 1 < 3: hold
    assert s.q == 0
    s = select(4, np.array([3.0, 2.0]), s, 3)  # 4 - 1 >= 3: switch
    assert (s.q, s.switched, s.last_switch) == (1, True, 4)
    s = select(5, np.array([1.0, 2.0]), s, 3)  # 5 - 4 < 3: hold the new one
    assert (s.q, s.switched) == (1, False)


def test_staying_on_the_argmin_is_not_a_switch_and_keeps_last_switch():
    s = select(1, np.array([1.0, 2.0]), None, 2)
    s = select(2, np.array([1.0, 2.0]), s, 2)
    s = select(3, np.array([1.0, 2.0]), s, 2)
    assert (s.q, s.switched, s.last_switch) == (0, False, 1)


@pytest.mark.parametrize("bad", [np.array([]), np.array([1.0, np.nan])])
def test_unusable_residuals_are_refused(bad):
    with pytest.raises(ValueError):
        argmin_lowest(bad)


def test_dwell_must_be_positive():
    with pytest.raises(ValueError, match="dwell"):
        select(1, np.array([1.0]), None, 0)
