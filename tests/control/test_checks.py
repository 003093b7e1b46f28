"""Check trials (clinical mode, fesapp.control.clinical.checks): with the learned input the
arm follows the intended movement whatever k is, so a fading effort is invisible; a check
trial applies a fraction of the learned input so that the patient's own effort acts on an
error and k is measured again (issue 13)."""

import numpy as np
import pytest

from fesapp.control.clinical.checks import CheckPolicy
from fesapp.control.config import CLINICAL_MODE, PAPER_MODE, engine_config, with_options
from fesapp.control.noilc import CheckStepper
from fesapp.control.patient import PatientPhase
from fesapp.control.plant import CandidateParams
from fesapp.control.scenario import Scenario, simulate

N, TS = 200, 0.01
GRID = {"zeta": [0.6, 0.9, 1.2], "omega": [4, 6, 8], "k": [0.2, 0.4, 0.6], "T": [100, 120, 140]}
ARM = (0.9, 6.0, 120)  # zeta, omega, T: the arm's mechanics and timing


def _run(ks_by_trial, trials, mode=CLINICAL_MODE, **options):
    config = engine_config(N=N, Ts=TS, kernel=(2.0,), Q=10.0)
    z, w, T = ARM
    sched = tuple(PatientPhase(t, CandidateParams(z, w, k, T)) for t, k in ks_by_trial)
    sc = Scenario("t", config, GRID, sched, trials)
    return simulate(sc, with_options(config, **{**mode, **options}))


def test_a_check_stepper_applies_the_fraction_open_loop_in_order():
    planned = np.linspace(0, 1, 10)[:, None]
    s = CheckStepper(planned, 0.8)
    assert np.allclose(s.planned_input(), 0.8 * planned)
    for t in range(10):
        assert np.allclose(s.input(t), 0.8 * planned[t])
        s.update(t, s.input(t) * 0.5, np.zeros(1))  # what was applied does not feed back
    with pytest.raises(ValueError, match="in order"):
        CheckStepper(planned, 0.8).input(3)
    with pytest.raises(ValueError, match="assistance"):
        CheckStepper(planned, 1.0)


def test_the_policy_waits_for_a_stale_k_and_backs_off_while_checks_confirm_it():
    p = CheckPolicy(after=10, lowest=0.7)
    assert not p.due(12, measured=5, last_change=4, last_check=None, wait=10)  # change too recent
    assert not p.due(20, measured=15, last_change=1, last_check=None, wait=10)  # k is fresh
    assert p.due(20, measured=10, last_change=1, last_check=None, wait=10)
    assert p.due(20, measured=None, last_change=1, last_check=None, wait=10)
    assert not p.due(20, measured=5, last_change=1, last_check=15, wait=10)
    assert p.due(20, measured=19, last_change=1, last_check=None, wait=10, uncertain=True)
    assert p.next_wait(10, 0.40, 0.42) == 20 and p.next_wait(20, 0.40, 0.42) == 40
    assert p.next_wait(40, 0.40, 0.30) == 10  # the check moved k: check again soon
    assert p.next_wait(10, 0.40, 0.47, se=0.04) == 20  # within 2 of the check's errors
    capped = CheckPolicy(after=10, lowest=0.7, wait_max=15)
    assert capped.next_wait(10, 0.40, 0.42) == 15 and capped.next_wait(15, 0.40, 0.42) == 15
    assert capped.next_wait(15, 0.40, 0.30) == 10
    assert CheckPolicy(after=10, lowest=0.7, wait_max=5).next_wait(10, 0.4, 0.4) == 10


def test_the_reduction_is_sized_by_the_predicted_error_of_k_within_its_limits():
    p = CheckPolicy(after=10, lowest=0.7, target_se=0.03, least=0.02)
    assert p.assistance(0.03) == pytest.approx(
        1 - CheckPolicy.probe
    )  # se at the probe is the target
    assert p.assistance(0.045) == pytest.approx(1 - 1.5 * CheckPolicy.probe)  # se ~ 1 / reduction
    assert p.assistance(1e-6) == pytest.approx(0.98)  # never below the least reduction
    assert p.assistance(1.0) == pytest.approx(0.7) and p.assistance(np.inf) == 0.7


def test_check_options_are_validated():
    with pytest.raises(ValueError, match="clinical-mode option"):
        engine_config(check_after=10)  # the mode is explicit: paper mode has no check trials
    with pytest.raises(ValueError, match="refine"):
        engine_config("clinical", refine=False, drift_score=None, fit_gain=False, check_after=10)
    with pytest.raises(ValueError, match="check_assistance"):
        engine_config("clinical", check_after=10, check_assistance=1.0)
    with pytest.raises(ValueError, match="check_after"):
        engine_config("clinical", check_after=1)


@pytest.mark.parametrize("k0, k1", [(0.5, 0.25), (0.2, 0.6)])
def test_a_change_of_effort_alone_is_found_by_a_check_trial_and_missed_without_one(k0, k1):
    # k moves from k0 to k1 over trials 12-19, after the learning has converged; the arm's
    # mechanics and timing stay. Without check trials the k shown stays near k0.
    fade = [(1, k0)] + [(11 + i, round(k0 + (k1 - k0) * i / 8, 4)) for i in range(1, 9)]
    without = _run(fade, 40, check_after=None)
    assert not any(r.update.clinical.was_check for r in without)
    assert abs(without[-1].update.k_estimate - k1) > 0.1  # outside the suite tolerance
    recs = _run(fade, 40)
    checks = [r.trial for r in recs if r.update.clinical.was_check]
    assert checks and min(checks) >= 11
    assert abs(recs[-1].update.k_estimate - k1) < 0.05
    assert recs[-1].update.clinical.k_measured_trial >= checks[-1]
    # a check trial applies less than the learned input, and never less than the lowest share
    for r in recs:
        if r.update.clinical.was_check:
            assert 0.7 <= r.update.clinical.assistance < 1.0
    # and it is announced: the update before it says so
    by_trial = {r.trial: r.update for r in recs}
    for t in checks:
        planned = by_trial[t - 1].clinical
        assert planned.next_check and planned.next_assistance < 1.0


def test_after_a_check_learning_resumes_from_the_last_ordinary_trial():
    # Constant patient: the input planned after the check equals the input that was planned
    # for the check trial before it was reduced (the check teaches the estimator only).
    config = engine_config(N=N, Ts=TS, kernel=(2.0,), Q=10.0)
    z, w, T = ARM
    sc = Scenario("t", config, GRID, (PatientPhase(1, CandidateParams(z, w, 0.4, T)),), 30)
    from fesapp.control.engine import EmmilcEngine
    from fesapp.control.scenario import run_trial

    engine = EmmilcEngine(sc.bank(), with_options(config, **CLINICAL_MODE))
    patient = sc.simulated_patient()
    seen = 0
    for k in range(1, 31):
        planned = engine.next_input()
        check = engine.next_is_check
        u, y = run_trial(patient, engine, k)
        up = engine.update(u, y)
        if check:
            seen += 1
            assert up.clinical.was_check and np.allclose(u, planned)
            full = planned / up.clinical.assistance
            assert np.abs(engine.next_input() - full).max() < 0.02 * np.abs(full).max()
    assert seen >= 1


def test_a_constant_patient_is_checked_rarely_and_the_cost_is_small():
    recs = _run([(1, 0.4)], 60)
    checks = [r.trial for r in recs if r.update.clinical.was_check]
    assert 1 <= len(checks) <= 3  # the wait doubles while checks confirm k
    vol = recs[0].error_intent
    assert all(r.error_intent < 0.2 * vol for r in recs if r.update.clinical.was_check)
    assert abs(recs[-1].update.k_estimate - 0.4) < 0.02


def test_paper_mode_has_no_check_trials():
    recs = _run([(1, 0.4)], 30, mode=PAPER_MODE)
    assert not any(r.update.clinical for r in recs)


def test_a_check_between_agreeing_and_contradicting_widens_the_error_of_the_k_shown():
    from fesapp.control.clinical.checks import weigh
    from fesapp.control.clinical.estimate import KReport

    shown = KReport(k=0.50, se=0.002, measured_trial=2)

    def check(k):
        return KReport(k=k, se=0.037, measured_trial=12, check_trial=12)

    agrees, _ = weigh(shown, check(0.55), None, 12, stale_z=3.0)  # 1.35 joint errors
    assert agrees.se < 0.002 and agrees.k == pytest.approx(0.50, abs=0.001)
    between, kept = weigh(shown, check(0.58), None, 12, stale_z=3.0)  # 2.2 joint, 2.2 own
    assert between.k == pytest.approx(0.50, abs=0.001) and kept is between
    assert between.se == pytest.approx(0.04, abs=0.001) and between.measured_trial == 12
    assert not between.uncertain
    stale, _ = weigh(shown, check(0.65), None, 12, stale_z=3.0)  # 4 of its own errors
    assert stale.k == 0.65 and stale.se == 0.037


def test_trials_since_a_check_that_contradict_it_leave_the_check_standing_disputed():
    """Step 10 (checks.contested): no change detected since the check, the k of the trials
    since it more than stale_z joint errors away from the check's: the check's k is shown,
    flagged disputed (uncertain, so the next check is due); a k within them stays."""
    from fesapp.control.clinical.checks import contested
    from fesapp.control.clinical.estimate import KReport

    check = KReport(k=0.25, se=0.008, measured_trial=13, check_trial=13)
    since = KReport(k=0.57, se=0.033, measured_trial=16)  # the mock rig's elbow after a cut
    shown = contested(since, check, stale_z=3.0)
    assert shown.k == 0.25 and shown.check_trial == 13 and shown.disputed and shown.uncertain
    near = KReport(k=0.30, se=0.02, measured_trial=16)  # 2.3 joint errors: the newer k stays
    assert contested(near, check, stale_z=3.0) is near
