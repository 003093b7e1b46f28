"""Multi-joint sessions (issue 25) on the mock rig, simulated clock: the real RehaStim2 driver
and its emulator with a channel per joint, a CiA 406 encoder emulator and driver per joint, the
coupled virtual arm (fesapp.control.multijoint.arm), the multi-joint EMMILC between trials."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from drivers.base import AngleSample, JointAngles
from drivers.joints import JointSensors
from fesapp.session.joints import joint_specs, parse_joints
from fesapp.session.safety.supervisor import SafetyStop
from fesapp.session.setup import SessionConfig, SessionConfigError, build_session
from fesapp.session.state import State
from protocols import sciencemode2 as sm2


@pytest.fixture
def joints_runner(demo):
    store, actor, patient_id = demo
    runners = []

    def make(joints=("shoulder", "elbow", "wrist"), **config):
        runner = build_session(store, actor, patient_id, SessionConfig(joints=joints, **config))
        runners.append(runner)
        return runner

    yield make
    for r in runners:
        if r.state is not State.ENDED:
            r.end()
        r.close()


def _ready(runner):
    summary = runner.calibrate()
    assert summary.status == "complete" and runner.voluntary_done
    runner.confirm_map("the test", "the configured map of every channel")
    return summary


def _rms_deg(trials, j: int) -> float:
    """Joint j's RMS error against the intended movement over the trials' samples [deg]."""
    sq = [t.joints[j].error_intent ** 2 for t in trials]
    return math.degrees(math.sqrt(sum(sq) / (len(sq) * trials[0].samples)))


def test_each_channel_drives_its_own_joint_and_every_joint_is_recorded(joints_runner):
    runner = joints_runner(("elbow", "wrist"))
    voluntary = _ready(runner)
    assert [j.joint for j in voluntary.joints] == ["elbow", "wrist"]
    summary = runner.run_trial()
    assert summary.status == "complete"
    assert summary.result.angle.shape == (400, 2) and summary.result.pulse_us.shape == (400, 2)
    # channel 1 (triceps -> elbow) and channel 3 (wrist extensors -> wrist, the channels the
    # demo limits name for them) both stimulated,
    # each on the wire of the emulated RehaStim2 (ScienceMode2 v1.24 4.3: StartChannelListMode
    # carries one pulse width per channel of the list, sent for every update)
    updates = runner.rig.emulator.received(sm2.Command.START_CHANNEL_LIST_MODE)
    widths = np.array([[p.pulse_width_us for p in e.message.pulses] for e in updates])
    assert widths.shape[1] == 2 and (widths.max(axis=0) > 0).all()
    # each joint's angle moves towards its own target
    final = summary.result.angle[-1]
    assert final[0] == pytest.approx(1.0, abs=0.25) and final[1] == pytest.approx(0.6, abs=0.2)
    for j in summary.joints:
        assert j.k_shown is not None and j.selected_candidate is not None
    # joint 2's candidates come after joint 1's bank in the session's numbering
    assert summary.joints[1].selected_candidate >= len(runner.engine.engines[0].bank)


def test_every_joint_is_stored_and_exported(joints_runner, demo, tmp_path):
    """The store keeps one row per trial and joint (migration 0009) and the export reads them:
    each joint's RMS error in degrees and its k, under the joint's name."""
    import json

    from fesapp.report import export_session

    store, actor, _ = demo
    runner = joints_runner(("elbow", "wrist"))
    _ready(runner)
    summary = runner.run_trial()
    runner.end()
    with store.unit_of_work(actor) as repo:
        trials = repo.list_trials(runner.recorder.session_id)
        stored = [(j.joint, j.channel, j.k_shown) for j in trials[-1].joints]
    assert stored == [(j.joint, j.channel, j.k_shown) for j in summary.joints]
    paths = export_session(store, actor, runner.recorder.session_id, "json", tmp_path)
    data = json.loads(next(p for p in paths if str(p).endswith(".json")).read_text())
    last = data["trials"][-1]["joints"]
    assert [j["joint"] for j in last] == ["elbow", "wrist"]
    for exported, shown in zip(last, summary.joints, strict=True):
        assert exported["k_shown"] == pytest.approx(shown.k_shown)
        assert exported["rms_error_intent_deg"] == pytest.approx(
            math.degrees(shown.error_intent / math.sqrt(summary.samples))
        )


@pytest.mark.slow
def test_three_joints_learn_the_reach_and_each_joint_shows_its_own_k(joints_runner):
    """Issue 25's target on the mock rig, simulated clock: 20 trials, every joint's RMS error
    against the intended movement over trials 11-20 at most 2 degrees, each joint's k within
    0.1 of the mock patient's (reach3: 0.4, 0.3, 0.5)."""
    runner = joints_runner()
    _ramped(runner)
    trials = [runner.run_trial() for _ in range(20)]
    assert all(t.status == "complete" for t in trials)
    late = trials[10:]
    for j, k_true in enumerate((0.4, 0.3, 0.5)):
        assert _rms_deg(late, j) <= 2.0, (j, _rms_deg(late, j))
        for t in late:
            assert t.joints[j].k_shown == pytest.approx(k_true, abs=0.1), (t.index, j)


def _ramped(runner):
    """The voluntary trial, then each joint's ramp: the map and the arm's coupling."""
    assert runner.calibrate().status == "complete" and runner.voluntary_done
    for j in range(len(runner.joints)):
        assert runner.calibrate_ramp(joint=j).status == "complete"
    assert runner.map_source == "ramp"


def test_the_ramps_calibrate_the_arms_coupling_and_the_ks_are_the_patients(joints_runner, demo):
    """The mock world's coupling is not given to the controller (a rig has no such oracle):
    the relaxed joints' motion during each joint's ramp gives it (coupling_fit), the voluntary
    trial is learnt again decoupled, and each joint's k is the mock patient's (reach3: 0.4,
    0.3, 0.5). Without the ramps (the configured map) the joints are decentralised and every
    k is flagged uncertain: it holds the other joints' pull."""
    from fesapp.session.joints import joints_scenario

    runner = joints_runner()
    _ramped(runner)
    cal = runner.engine.calibration
    assert runner.coupling["calibrated"] and cal is not None
    truth = joints_scenario(("shoulder", "elbow", "wrist")).coupling.gravity
    off = ~np.eye(3, dtype=bool)
    model = runner.engine.coupling.gravity  # at each joint's current k
    assert np.allclose(model[off], truth[off], rtol=0.15, atol=0.01), model
    assert runner.last_update.trial == 1  # the voluntary trial, learnt again
    trials = [runner.run_trial() for _ in range(6)]
    for j, k_true in enumerate((0.4, 0.3, 0.5)):
        assert trials[-1].joints[j].k_shown == pytest.approx(k_true, abs=0.1), j
    store, actor, _ = demo
    with store.unit_of_work(actor) as repo:
        events = repo.list_events(runner.recorder.session_id)
    notes = [e.detail for e in events if e.kind == "note"]
    notes = [n for n in notes if n.get("detail") == "coupling calibration"]
    assert len(notes) == 1 and notes[0]["calibrated"] and len(notes[0]["theta_per_theta"]) == 3

    plain = joints_runner(("shoulder", "elbow", "wrist"))
    _ready(plain)
    assert plain.engine.coupling is None and plain.coupling is None
    summary = plain.run_trial()
    assert all(j.k_uncertain for j in summary.joints if j.k_shown is not None)


def test_the_estop_stops_every_channel(joints_runner):
    from fesapp.session.faults import FaultPlan, FaultSpec

    runner = joints_runner(("shoulder", "elbow"))
    _ready(runner)
    runner.fault_plan = FaultPlan([FaultSpec.parse("estop@1:1.5")], runner.settings.period_s)
    summary = runner.run_trial()
    assert summary.status == "aborted" and summary.abort_kind == "estop"
    assert summary.samples == pytest.approx(150, abs=2)
    assert runner.state is State.SAFE_STOP and not runner.rig.emulator.stimulating
    assert summary.joints and all(j.k_shown is None or j.k_shown >= 0 for j in summary.joints)
    runner.rearm()
    assert runner.run_trial().status == "complete"


def test_each_channel_is_ramped_on_its_own_joint_the_others_at_zero(joints_runner):
    """The per-channel stimulation ramp (patient relaxed): channel j rises, watched on joint
    j's angle; the device keeps every channel of its list in each update (ScienceMode2 v1.24
    4.3), the others at 0 us. The mock muscles' recruitment is 60 us / 80 us per unit at 30 mA
    on every channel; the coupling moves the other joints a little, so the fit is near it."""
    from fesapp.session.state import TransitionError

    runner = joints_runner(("elbow", "wrist"))
    runner.calibrate()
    with pytest.raises(TransitionError, match="one joint at a time"):
        runner.calibrate_ramp()
    assert runner.joints_to_ramp == [0, 1] and runner.stimulation_refusal() is not None
    since = runner.rig.clock.now()
    first = runner.calibrate_ramp(joint=0)
    widths = np.array(
        [
            [p.pulse_width_us for p in e.message.pulses]
            for e in runner.rig.emulator.received(sm2.Command.START_CHANNEL_LIST_MODE, since)
        ]
    )
    assert widths[:, 0].max() > 100 and widths[:, 1].max() == 0
    assert runner.joints_to_ramp == [1] and runner.map_source is None
    second = runner.calibrate_ramp(joint=1)
    assert runner.joints_to_ramp == [] and runner.map_source == "ramp"
    for ramp, channel in ((first, runner.map.channels[0]), (second, runner.map.channels[1])):
        assert ramp.status == "complete" and ramp.target_us is not None
        assert channel.threshold_us == pytest.approx(60, abs=3)
        assert channel.gain_us == pytest.approx(80, rel=0.15)
    assert runner.run_trial().status == "complete"


def test_a_patient_without_limits_for_a_channel_is_refused_before_anything_opens(demo):
    from fesapp.store import ChannelLimit, SafetyLimits
    from fesapp.store.patients import limits_of

    store, actor, patient_id = demo
    with store.unit_of_work(actor) as repo:
        current = repo.current_limits(patient_id)
        one = limits_of(current)
        repo.set_limits(
            patient_id,
            SafetyLimits(
                channels=(ChannelLimit(1, max_current_ma=40, max_pulse_width_us=400),),
                max_frequency_hz=one.max_frequency_hz,
                max_pulse_width_step_us=one.max_pulse_width_step_us,
                angle_min_rad=one.angle_min_rad,
                angle_max_rad=one.angle_max_rad,
                max_trial_s=one.max_trial_s,
                max_session_s=one.max_session_s,
            ),
        )
    with pytest.raises(
        SessionConfigError, match="do not allow channel 2 \\(the elbow's triceps\\)"
    ):
        build_session(store, actor, patient_id, SessionConfig(joints=("shoulder", "elbow")))


def test_joint_names_are_checked_with_a_specific_error():
    assert parse_joints("shoulder, elbow,wrist") == ("shoulder", "elbow", "wrist")
    with pytest.raises(ValueError, match="unknown joint 'knee'"):
        parse_joints("shoulder,knee")
    with pytest.raises(ValueError, match="given twice"):
        parse_joints("elbow,elbow")
    with pytest.raises(ValueError, match="2 or 3 joints, got 1"):
        parse_joints("wrist")
    specs = joint_specs(("wrist", "shoulder"))
    assert [(s.joint, s.channel, s.muscle) for s in specs] == [
        ("wrist", 1, "wrist extensors"),
        ("shoulder", 2, "anterior deltoid"),
    ]


class _Fixed:
    def __init__(self, sample):
        self.sample = sample

    def start(self, period_s):
        pass

    def latest(self):
        return self.sample

    def close(self):
        pass


def test_joint_sensors_are_as_old_as_their_stalest_joint():
    sensors = JointSensors(("elbow", "wrist"), [_Fixed(AngleSample(0.5, 10.0)), _Fixed(None)])
    assert sensors.latest() is None  # no angle of the wrist yet: nothing to act on
    sensors.sensors[1].sample = AngleSample(0.2, 9.96)
    sample = sensors.latest()
    assert sample == JointAngles((0.5, 0.2), 9.96, ("elbow", "wrist"), (10.0, 9.96))
    assert sample.stalest() == "wrist"
    with pytest.raises(ValueError, match="one per joint"):
        JointSensors(("elbow",), [])


def test_the_supervisor_holds_every_joint_to_the_window_and_names_it(joints_runner):
    runner = joints_runner(("elbow", "wrist"))
    sup = runner.supervisor
    sup.begin_trial(0.0)
    ok = sup.check_sensor(1.0, JointAngles((0.5, 0.2), 1.0, ("elbow", "wrist")))
    assert np.allclose(ok, [0.5, 0.2])
    with pytest.raises(SafetyStop, match=r"wrist angle 3\.000 rad outside"):
        sup.check_sensor(1.0, JointAngles((0.5, 3.0), 1.0, ("elbow", "wrist")))
    with pytest.raises(SafetyStop, match="ms old"):
        sup.check_sensor(1.0, JointAngles((0.5, 0.2), 0.9, ("elbow", "wrist")))
    # the stop names the joint heard from last (its own receive time)
    with pytest.raises(SafetyStop, match=r"ms old \(limit 50 ms\); the elbow's sensor"):
        sup.check_sensor(1.0, JointAngles((0.5, 0.2), 0.9, ("elbow", "wrist"), (0.9, 0.99)))


def test_the_command_runs_a_multi_joint_session(tmp_path):
    env = {"FESAPP_DEMO_DB": f"sqlite:///{tmp_path / 'demo.db'}", "FESAPP_LOG_DIR": str(tmp_path)}
    run = subprocess.run(
        [sys.executable, "-m", "fesapp", "session", "--mock", "--joints", "elbow,wrist",
         "--trials", "2"],
        capture_output=True, text=True, timeout=600, env={**__import__("os").environ, **env},
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    lines = run.stdout.splitlines()
    assert "2 joints: elbow (triceps, channel 1), wrist (wrist extensors, channel 3)" in lines[0]
    trials = [line for line in lines if line.startswith("trial ")]
    assert len(trials) == 3 and "(voluntary)" in trials[0]
    ramps = [line for line in lines if line.startswith("ramp ")]
    assert [r.split(":")[0] for r in ramps] == ["ramp elbow (channel 1)", "ramp wrist (channel 3)"]
    assert all("map threshold" in r for r in ramps), ramps
    assert all(" · wrist " in t and "elbow " in t and "° k 0." in t for t in trials[1:]), trials
    bad = subprocess.run(
        [sys.executable, "-m", "fesapp", "session", "--mock", "--joints", "elbow,knee"],
        capture_output=True, text=True, timeout=120, env={**__import__("os").environ, **env},
    )  # fmt: skip
    assert bad.returncode != 0 and "unknown joint 'knee'" in bad.stderr
