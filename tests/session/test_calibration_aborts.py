"""Calibration aborts are never hidden (issue 12.3), an aborted voluntary trial's redo keeps the
voluntary role (issue 14.2), and fault specs that cannot happen are refused (issue 12)."""

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fesapp.cli import main
from fesapp.session.faults import EXTRA_KINDS, KINDS, FaultPlan, FaultSpec
from fesapp.session.state import State, TransitionError


@pytest.fixture
def demo_env(tmp_path, monkeypatch):
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    return tmp_path


@pytest.mark.parametrize("kind", ["estop", "stim-error"])
def test_an_aborted_voluntary_trial_shows_exits_3_and_is_redone_before_the_ramp(
    kind, demo_env, capsys
):
    assert main(["session", "--mock", "--trials", "2", "--fault", f"{kind}@0:1"]) == 3
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert any(line.startswith(f"trial  0: ABORTED   {kind}") for line in lines), out
    assert "trial  1: complete (voluntary)" in out
    ramp = [i for i, line in enumerate(lines) if line.startswith("ramp: motor threshold")]
    first_stimulated = lines.index(next(x for x in lines if x.startswith("trial  2: complete")))
    assert ramp and ramp[0] < first_stimulated  # the ramp is never skipped silently
    assert "summary: 4 trials (1 aborted)" in out


def test_the_redo_is_marked_voluntary_in_reports(demo_env, capsys, monkeypatch):
    assert main(["session", "--mock", "--trials", "1", "--fault", "estop@0:1"]) == 3
    capsys.readouterr()
    out = demo_env / "out"
    out.mkdir()
    assert main(["export", "1", "--mock", "--format", "json", "--out", str(out)]) == 0
    trials = json.loads((out / "session-1.json").read_text())["trials"]
    assert [(t["trial_index"], t["status"], t["voluntary"]) for t in trials] == [
        (0, "aborted", True),
        (1, "complete", True),
        (2, "complete", False),
    ]
    from fesapp.demo import open_demo_store
    from fesapp.report import load_report
    from fesapp.report.plots import figure_specs

    # the report's voluntary-only figure shows the complete trial, not the aborted attempt
    store, actor, _ = open_demo_store(f"sqlite:///{demo_env}/demo.db")
    try:
        report = load_report(store, actor, 1)
    finally:
        store.close()
    from fesapp import figures

    shown = []
    monkeypatch.setattr(figures, "trial_panels_figure", lambda p, columns: shown.append(p))
    next(s for s in figure_specs(report) if s.name == "voluntary").make()
    assert [p["label"] for p in shown[0]] == ["trial 1 (voluntary)"]


def test_on_fault_end_after_an_aborted_voluntary_trial_runs_no_stimulated_trial(demo_env, capsys):
    code = main(["session", "--mock", "--trials", "2", "--fault", "estop@0:1", "--on-fault", "end"])
    out = capsys.readouterr().out
    assert code == 3
    assert "no stimulated trial: the voluntary-only calibration trial has not completed" in out
    assert "ramp:" not in out and "trial  1" not in out
    assert "summary: 1 trials (1 aborted)" in out


def test_an_aborted_ramp_leaves_the_map_uncalibrated_until_a_complete_ramp(make_runner):
    import threading
    import time

    runner = make_runner()
    runner.calibrate()
    assert runner.stimulation_refusal() is not None
    emulator = runner.rig.emulator

    def press():  # the e-stop once the ramp stimulates (simulated time: poll for it)
        deadline = time.monotonic() + 20
        while not emulator.stimulating and time.monotonic() < deadline:
            time.sleep(0.0002)
        runner.estop("therapist pressed e-stop")

    presser = threading.Thread(target=press)
    presser.start()
    ramp = runner.calibrate_ramp()
    presser.join()
    assert ramp.status == "aborted" and ramp.abort_kind == "estop"
    assert runner.state is State.SAFE_STOP and runner.map_source is None
    runner.rearm()
    with pytest.raises(TransitionError, match="not calibrated"):
        runner.run_trial()
    assert runner.calibrate_ramp().status == "complete"
    assert runner.map_source == "ramp" and runner.run_trial().status == "complete"


def test_no_stimulated_trial_on_a_map_that_was_neither_calibrated_nor_confirmed(make_runner):
    runner = make_runner()
    with pytest.raises(TransitionError, match="now setup"):
        runner.run_trial()
    runner.calibrate()
    with pytest.raises(TransitionError, match="not calibrated in this session"):
        runner.run_trial()
    with pytest.raises(TransitionError, match="not calibrated in this session"):
        runner.start_trial()
    with pytest.raises(TransitionError, match="already complete"):
        runner.calibrate()
    runner.confirm_map("therapist A", "map of the last session")
    assert runner.map_source == "confirmed"
    assert runner.run_trial().status == "complete"
    with runner.recorder.store.unit_of_work(runner.recorder.actor) as repo:
        events = repo.list_events(runner.recorder.session_id)
    assert any("confirmed by therapist A" in e.detail.get("detail", "") for e in events)


def test_no_ramp_confirms_the_configured_map_visibly(demo_env, capsys):
    assert main(["session", "--mock", "--trials", "1", "--no-ramp"]) == 0
    assert "ramp: skipped (--no-ramp); configured map" in capsys.readouterr().out


@pytest.mark.parametrize("seconds", ["nan", "inf", "-inf", "1e400", "NaN"])
def test_non_finite_fault_times_are_refused(seconds):
    with pytest.raises(ValueError, match="finite"):
        FaultSpec.parse(f"estop@1:{seconds}")


@pytest.mark.parametrize(
    "fault, message",
    [
        ("estop@1:nan", "finite"),
        ("estop@1:inf", "finite"),
        ("estop@9:1", "trial 9 never comes"),
        ("estop@1:4", "a trial lasts 4 s"),
        ("sensor-dropout@2:12.5", "a trial lasts 4 s"),
    ],
)
def test_faults_that_never_happen_are_usage_errors_before_the_session(
    fault, message, demo_env, capsys
):
    assert main(["session", "--mock", "--trials", "2", "--fault", fault]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (demo_env / "demo.db").exists()  # refused before any database is touched


def test_a_fault_that_did_not_happen_is_reported(demo_env, capsys):
    # a controller exception in the voluntary trial cannot happen: no controller runs there
    assert main(["session", "--mock", "--trials", "1", "--fault", "controller-exception@0:1"]) == 0
    err = capsys.readouterr().err
    assert "fault controller-exception@0:1 never happened" in err


def test_a_fired_fault_does_not_fire_again_in_a_redo():
    plan = FaultPlan([FaultSpec.parse("controller-exception@2:0.5")], 0.01)

    class Loop:
        fault_injector = None

    class Stepper:
        def input(self, t):
            return [0.0]

    wrapped = plan.prepare(2, None, Loop(), Stepper())
    with pytest.raises(RuntimeError):
        wrapped.input(60)
    assert plan.pending() == [] and plan.prepare(2, None, Loop(), Stepper()).__class__ is Stepper


def test_a_stored_map_confirmed_by_the_therapist_is_used(make_runner):
    runner = make_runner()
    runner.calibrate()
    with pytest.raises(ValueError, match="gain must be positive"):
        runner.confirm_map("therapist A", "last week's ramp", threshold_us=61.0, gain_us=0.0)
    assert runner.map_source is None
    runner.confirm_map("therapist A", "last week's ramp", threshold_us=61.0, gain_us=79.0)
    c = runner.map.channels[0]
    assert (c.threshold_us, c.gain_us, runner.map_source) == (61.0, 79.0, "confirmed")
    assert runner.supervisor.stimulation_map is runner.map
    assert runner.run_trial().status == "complete"


def test_an_unexpected_error_mid_session_never_leaves_the_session_running(
    demo_env, capsys, monkeypatch
):
    """Issue 12: `--fault estop@1:nan` used to crash mid-session and leave it 'running'. Any
    error that still escapes ends the stored session as aborted before it propagates."""
    from fesapp.session.runner import SessionRunner

    def broken(self):
        raise RuntimeError("simulated internal error")

    from fesapp.cli.crash import EXIT_INTERNAL, LOG_DIR_ENV

    monkeypatch.setattr(SessionRunner, "run_trial", broken)
    monkeypatch.setenv(LOG_DIR_ENV, str(demo_env))
    # main()'s catch-all: one line naming the crash log, not a traceback (fesapp.cli.crash)
    assert main(["session", "--mock", "--trials", "1", "--no-ramp"]) == EXIT_INTERNAL
    assert "internal error: RuntimeError: simulated internal error" in capsys.readouterr().err
    from fesapp.demo import open_demo_store

    store, actor, patient_id = open_demo_store(f"sqlite:///{demo_env}/demo.db")
    try:
        with store.unit_of_work(actor) as repo:
            (session,) = repo.list_sessions(patient_id)
            assert session.status == "aborted" and "stopped with an error" in session.end_reason
    finally:
        store.close()


_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10, 10**6).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e400", "NaN", "Infinity", "", " ", "1_0", "0x10"]),
)


@settings(max_examples=300, deadline=None)
@given(
    kind=st.one_of(st.sampled_from(KINDS), st.text(max_size=12)),
    trial=_NUMBERS,
    seconds=_NUMBERS,
)
def test_any_fault_text_is_a_valid_spec_or_one_value_error(kind, trial, seconds):
    text = f"{kind}@{trial}:{seconds}"
    try:
        spec = FaultSpec.parse(text)
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert spec.kind in KINDS + EXTRA_KINDS and spec.trial >= 0
    assert math.isfinite(spec.seconds) and spec.seconds >= 0
    why = spec.unreachable(4.0, 12)
    assert (why is None) == (spec.seconds < 4.0 and spec.trial <= 12)
