"""What a therapist reads on a (mock) rig: the patient's k and steady stimulation over a
session, through the real drivers, wire protocols and the virtual arm.

The rig differs from the model in ways a real one does too: the ramp's map is not exact (the
virtual muscle moves gain_us / 80 units per unit of input, about 1.035), pulses reach the muscle
at 25 Hz, not at the model's 100 Hz, and FES cannot pull. Before the clinical estimator fitted
the stimulation's effectiveness g, the k shown ran to the fit's bound (1.15, uncertain) from the
second stimulated trial on; without the Q-filter the learned input grew until the pulse-width
limit."""

import numpy as np
import pytest

from fesapp.session.state import State

ARM_US_PER_UNIT = 80.0  # MockArmSettings: 2400 nC per unit at 30 mA


def _session(tmp_path_factory, **config):
    from fesapp.demo import open_demo_store
    from fesapp.session.setup import SessionConfig, build_session

    db = tmp_path_factory.mktemp("est") / "est.db"
    store, actor, patient_id = open_demo_store(f"sqlite:///{db}")
    runner = build_session(store, actor, patient_id, SessionConfig(**config))
    runner.calibrate()
    ramp = runner.calibrate_ramp()
    assert runner.state is State.READY and ramp.target_us is not None
    for _ in range(24):
        assert runner.run_trial().status == "complete"
    return runner, ramp, store, actor


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """The mock rig as it is delivered: the muscle's 30 ms electromechanical delay."""
    runner, ramp, store, actor = _session(tmp_path_factory)
    yield runner, ramp, store, actor
    runner.close()
    store.close()


@pytest.fixture(scope="module")
def session_no_delay(tmp_path_factory):
    """The same rig with a muscle that answers at once (the mock before issue 24)."""
    runner, ramp, store, actor = _session(tmp_path_factory, muscle_delay_ms=0.0)
    yield runner, ramp, store, actor
    runner.close()
    store.close()


def _k_before_and_after(runner):
    by_index = {t.index: t for t in runner.trials}
    # the paper's patient: k 0.5 until the engine's trial 15 (session trial 14), then 0.3
    before = [by_index[i].update.clinical for i in range(2, 14) if not by_index[i].check_trial]
    after = [by_index[i].update.clinical for i in range(17, 25) if not by_index[i].check_trial]
    return before, after


def _certain_when_measured(update) -> bool:
    """The k shown was certain at its measurement: its error without the walk since
    (clinical.k_shown.aged) within k_se_max. The error shown grows with the trials since."""
    from fesapp.control.clinical import ClinicalConfig

    c, config = update.clinical, ClinicalConfig()
    if c.k_measured_trial is None:
        return False
    age = update.trial - c.k_measured_trial
    return c.k_se**2 - age * config.k_walk**2 <= config.k_se_max**2 + 1e-12


@pytest.mark.slow  # a 24-trial session evaluated
def test_the_k_shown_is_the_virtual_patients_and_certain(session_no_delay):
    runner = session_no_delay[0]
    by_index = {t.index: t for t in runner.trials}
    before = [by_index[i].update for i in range(2, 14) if not by_index[i].check_trial]
    after = [by_index[i].update for i in range(17, 25) if not by_index[i].check_trial]
    assert all(u.clinical.k_shown == pytest.approx(0.5, abs=0.05) for u in before)
    assert all(u.clinical.k_shown == pytest.approx(0.3, abs=0.07) for u in after)
    assert all(_certain_when_measured(u) for u in before + after)


@pytest.mark.slow  # a 24-trial session evaluated
def test_the_k_shown_follows_the_change_with_the_muscles_delay(session):
    # Before the cut guards used the k shown's (Newey-West) standard error, the converged
    # trials after the change seemed to determine k (0.047) and the first trial after it was
    # cut as stale: the k shown read 0.09-0.26 for a true 0.3.
    runner = session[0]
    _, after = _k_before_and_after(runner)
    first_check = min(t.index for t in runner.trials if t.check_trial)
    before = [t.update.clinical for t in runner.trials if 2 <= t.index < first_check]
    assert len(before) >= 8
    assert all(u.k_shown == pytest.approx(0.5, abs=0.05) for u in before)
    assert all(u.k_shown == pytest.approx(0.3, abs=0.07) for u in after)


@pytest.mark.slow  # a 24-trial session evaluated
def test_a_check_trial_that_mildly_disagrees_widens_the_error_instead_of_replacing_k(session):
    # The check trial before the change measures 0.58 +- 0.04 for a true 0.5 on this rig (its
    # error is white-noise only; the model's whole-sample delay is half a sample off the rig's).
    # It replaced the k shown (0.50 +- 0.002) until the change; now the two are combined and
    # the error shown spans both (checks.weigh). Since the k shown's error holds its age
    # (clinical.k_shown.aged: 10 trials after its measurement about 0.05), the check weighs
    # more against it: the two are combined by their errors, within the tolerance of 0.5 and
    # covering it.
    runner = session[0]
    before, _ = _k_before_and_after(runner)
    assert all(u.k_shown == pytest.approx(0.5, abs=0.1) for u in before)
    check = next(t.update.clinical for t in runner.trials if t.check_trial and t.index < 14)
    assert 0.5 < check.k_shown < 0.56 and abs(check.k_shown - 0.5) <= 2 * check.k_se
    assert 0.02 < check.k_se <= 0.05 and not check.k_uncertain


@pytest.mark.slow  # a 24-trial session evaluated
def test_the_fit_finds_the_maps_gain_error(session):
    runner, ramp = session[:2]
    g = ramp.gain_us / ARM_US_PER_UNIT
    assert abs(g - 1.0) > 0.01  # the ramp's map is not exact: there is something to find
    for t in runner.trials[3:]:
        assert t.update.clinical.gain == pytest.approx(g, rel=0.02)


@pytest.mark.slow  # a 24-trial session evaluated
def test_the_stimulation_effect_is_stored_per_trial_from_the_first_stimulated_one(session):
    runner, ramp, store, actor = session
    with store.unit_of_work(actor) as repo:
        trials = repo.list_trials(runner.recorder.session_id)
        stored = {t.trial_index: t.stim_effect for t in trials}
    assert stored[0] is None  # the voluntary trial says nothing about the stimulation
    g = ramp.gain_us / ARM_US_PER_UNIT
    assert all(stored[i] == pytest.approx(g, rel=0.02) for i in range(3, 25))


@pytest.mark.slow  # a 24-trial session evaluated
def test_the_learned_stimulation_does_not_grow_on_a_constant_patient(session):
    runner = session[0]
    peak = {t.index: float(np.max(t.result.pulse_us)) for t in runner.trials}
    settled = max(peak[i] for i in range(17, 20))
    assert max(peak[i] for i in range(20, 25)) <= 1.05 * settled
    assert max(peak.values()) < 300  # far from the pulse-width limit of 400 us


def test_a_k_the_trials_do_not_determine_is_stored_as_uncertain_without_an_error():
    # k_se is infinite where the trials do not determine k (a converged input); the store
    # takes finite numbers only, so the session stored it as an error and stopped
    from types import SimpleNamespace

    from fesapp.session.trial.record import effort_fields
    from fesapp.store.effort import effort_columns

    update = SimpleNamespace(clinical=SimpleNamespace(
        was_check=False, assistance=1.0, k_shown=0.42, k_se=float("inf"), k_uncertain=True,
        k_measured_trial=None, gain=None,
    ))  # fmt: skip
    fields = effort_fields(update, None, False, {})
    assert fields["k_se"] is None and fields["k_uncertain"] is True
    effort_columns(SimpleNamespace(**fields))  # accepted
