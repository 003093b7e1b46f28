"""The k shown ages and a vague k does not replace a good one (clinical step 10, k_shown.aged
and k_shown.consistent_k): between measurements the patient's k walks, so the error shown
grows with the trials since the measurement; a new uncertain k that agrees with the last
confident one is combined with it (a Kalman step) instead of replacing it."""

import numpy as np
import pytest

from fesapp.control.clinical import ClinicalConfig
from fesapp.control.clinical.estimate import KReport
from fesapp.control.clinical.k_shown import aged, consistent_k

WALK = 0.016


def test_the_error_shown_grows_as_a_random_walk_from_the_measurement():
    r = KReport(k=0.6, se=0.003, measured_trial=14)
    assert aged(r, 14, WALK).se == pytest.approx(0.003)
    a = aged(r, 24, WALK)
    assert a.se == pytest.approx(np.sqrt(0.003**2 + 10 * WALK**2))
    assert a.k == 0.6 and a.measured_trial == 14 and a.se_measured == 0.003
    # aging again starts from the measurement's error, not from the aged one
    assert aged(a, 30, WALK).se == pytest.approx(np.sqrt(0.003**2 + 16 * WALK**2))
    # a perfect measurement is flagged uncertain once the walk alone exceeds the limit
    assert not aged(r, 23, WALK).uncertain and aged(r, 25, WALK).uncertain


def test_a_report_without_a_measurement_or_a_walk_is_not_aged():
    vague = KReport(k=0.3, se=0.2, measured_trial=None)
    assert aged(vague, 40, WALK) == vague
    r = KReport(k=0.6, se=0.01, measured_trial=3)
    assert aged(r, 40, 0.0) == r


def test_the_default_walk_is_a_plausible_drift_of_effort_over_a_session():
    c = ClinicalConfig()
    # a k measured perfectly is uncertain (2 se above 0.1) after the check policy's wait
    assert c.k_walk * np.sqrt(c.check_after) == pytest.approx(c.k_se_max, rel=0.02)
    # and over a 60-trial session the walk's spread is about 0.1 of k
    assert 0.08 < c.k_walk * np.sqrt(60) < 0.16


def test_an_uncertain_k_that_agrees_is_combined_with_the_confident_one():
    good = KReport(k=0.40, se=0.01, measured_trial=3)
    new = KReport(k=0.268, se=0.594)  # the fatigue case: consistent, but vague
    out = consistent_k(good, new, 3, WALK)
    w0, w1 = 1 / 0.01**2, 1 / 0.594**2
    assert out.k == pytest.approx((w0 * 0.40 + w1 * 0.268) / (w0 + w1))
    assert out.se == pytest.approx(1 / np.sqrt(w0 + w1))
    assert abs(out.k - 0.40) < 0.001 and not out.uncertain and out.measured_trial == 3
    # many trials later the old one has aged: the combination is honest and flagged
    later = consistent_k(good, new, 20, WALK)
    old_se = np.sqrt(0.01**2 + 17 * WALK**2)
    assert later.se == pytest.approx(1 / np.sqrt(1 / old_se**2 + w1))
    assert later.uncertain and later.measured_trial is None
    assert abs(later.k - 0.40) < 0.01
    # an undetermined new k (infinite error) leaves the confident one, aged
    blind = consistent_k(good, KReport(k=0.1, se=np.inf), 20, WALK)
    assert blind.k == pytest.approx(0.40) and blind.se == pytest.approx(old_se)


def test_a_new_k_that_contradicts_or_is_certain_or_meaningless_is_not_combined():
    good = KReport(k=0.40, se=0.01, measured_trial=3)
    assert consistent_k(good, KReport(k=0.10, se=0.12), 5, WALK) is None  # 2.5 own errors off
    assert consistent_k(good, KReport(k=0.30, se=0.02, measured_trial=5), 5, WALK) is None
    assert consistent_k(good, KReport(k=0.80, se=0.3, at_bound=True), 5, WALK) is None
    assert consistent_k(good, KReport(k=0.35, se=0.1, disputed=True), 5, WALK) is None
    assert consistent_k(None, KReport(k=0.35, se=0.1), 5, WALK) is None


def test_after_a_detected_change_the_confident_k_counts_with_the_jump_allowance():
    good = KReport(k=0.293, se=0.032, measured_trial=13)
    new = KReport(k=0.459, se=0.107)  # the first trial after a change of k to 0.55
    plain = consistent_k(good, new, 19, WALK)
    assert not plain.uncertain  # without the allowance: confidently the old k
    out = consistent_k(good, new, 19, WALK, jump=0.1)
    old_se = np.hypot(np.sqrt(0.032**2 + 6 * WALK**2), 0.1)
    assert out.se == pytest.approx(1 / np.sqrt(1 / old_se**2 + 1 / 0.107**2))
    assert out.uncertain and out.k > plain.k + 0.04
    # a vague new k still leaves the old one
    vague = consistent_k(good, KReport(k=0.2, se=0.6), 19, WALK, jump=0.1)
    assert abs(vague.k - 0.293) < 0.01


def test_a_check_is_weighed_against_the_aged_k_shown_not_against_its_old_precision():
    from fesapp.control.clinical.checks import weigh

    shown = aged(KReport(k=0.50, se=0.002, measured_trial=2), 12, WALK)  # 10 trials old
    assert shown.uncertain  # by its age alone
    check = KReport(k=0.56, se=0.037, measured_trial=12, check_trial=12)
    out, kept = weigh(shown, check, None, 12, stale_z=3.0)
    w_s, w_c = 1 / shown.se**2, 1 / 0.037**2
    assert out.k == pytest.approx((w_s * 0.50 + w_c * 0.56) / (w_s + w_c))
    assert out.se == pytest.approx(1 / np.sqrt(w_s + w_c)) and kept is out
    assert out.measured_trial == 12 and not out.uncertain
    # against the same k measured on the last trial the check hardly moves it
    fresh, _ = weigh(KReport(k=0.50, se=0.002, measured_trial=11), check, None, 12, 3.0)
    assert abs(fresh.k - 0.50) < 0.001
