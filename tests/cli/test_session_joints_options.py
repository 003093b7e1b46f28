"""`fesapp session --mock --joints ...` takes the headless session's options as the single-joint
command does, or refuses them by name: --fault (every kind, through the multi-joint mock rig),
--on-fault, --dwell N, --sensor-stale-ms; --rig, --stimulator and the CAN options are refused
(the mock rig only). Before, they were silently ignored. The abort sentences name the joint
whose angle left the window, and a sensor's sentence is of "a joint-angle sensor"."""

from __future__ import annotations

import re

import pytest

from fesapp.cli import build_parser
from fesapp.errors import UsageError
from fesapp.wording import abort_sentence

ARGV = ["session", "--mock", "--joints", "shoulder,elbow", "--trials", "2", "--no-ramp"]


def _run(monkeypatch, tmp_path, capsys, *extra: str) -> tuple[int, list[str], str]:
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path / 'demo.db'}")
    monkeypatch.setenv("FESAPP_LOG_DIR", str(tmp_path / "logs"))
    args = build_parser().parse_args([*ARGV, *extra])
    code = args.func(args)
    captured = capsys.readouterr()
    return code, captured.out.splitlines(), captured.err


@pytest.mark.parametrize(
    "fault, kind, sentence",
    [
        ("estop@2:1.5", "estop", "Stopped with the e-stop."),
        # every sensor silenced at once: the stop names the joint heard from last
        ("sensor-dropout@2:1.0", "sensor-timeout", r"The (shoulder|elbow)-angle sensor stopped"),
        # the injected offset moves every joint: the first out of its own window is named
        ("angle-out-of-range@2:1.0", "angle-out-of-range", r"The (shoulder|elbow) left the"),
        ("controller-exception@2:1.0", "controller-exception", "The controller failed"),
    ],
)
def test_an_injected_fault_aborts_its_trial_which_is_redone_after_the_logged_rearm(
    monkeypatch, tmp_path, capsys, fault, kind, sentence
):
    code, out, _ = _run(monkeypatch, tmp_path, capsys, "--fault", fault)
    aborted = [line for line in out if line.startswith("trial  2: ABORTED")]
    assert aborted and f"ABORTED   {kind} after" in aborted[0], out
    assert re.search(sentence, aborted[0]), aborted[0]
    named = re.search(r"The (shoulder|elbow) left", aborted[0])
    assert named is None or f"({named[1]} angle" in aborted[0]  # the joint its detail names
    assert any(line.startswith("safe stop: automatic re-arm") for line in out)
    done = [line for line in out if ": complete" in line and "voluntary" not in line]
    assert len(done) == 2  # --trials counts completed stimulated trials
    assert code == 3  # a trial was aborted


def test_a_stall_leaves_a_complete_trial_not_learnt_from(monkeypatch, tmp_path, capsys):
    code, out, _ = _run(monkeypatch, tmp_path, capsys, "--fault", "loop-stall@2:1.0")
    line = next(line for line in out if line.startswith("trial  2:"))
    assert "complete" in line and "not learnt from" in line and "ms stall" in line
    assert "RMS error" not in line  # no error nor k of its own
    assert code == 0


def test_on_fault_end_ends_the_session_at_the_first_abort(monkeypatch, tmp_path, capsys):
    code, out, _ = _run(monkeypatch, tmp_path, capsys, "--fault", "estop@1:1.0",
                        "--on-fault", "end")  # fmt: skip
    assert any("ending the session (--on-fault end)" in line for line in out)
    assert not any(line.startswith("trial  2:") for line in out)
    assert "session aborted" in out[-1] and code == 3


@pytest.mark.parametrize(
    "extra, message",
    [
        (("--dwell", "auto"), "--dwell auto is for single-joint sessions"),
        (("--dwell", "0"), "--dwell must be 1 to"),
        (("--fault", "estop@40:1"), "trial 40 never comes"),
        (("--fault", "estop@2:9"), "9 s into it never comes"),
        (("--fault", "bogus@2:1"), "unknown fault kind 'bogus'"),
        (("--sensor-stale-ms", "500"), "--sensor-stale-ms:"),
        (("--can-interface", "socketcan"), "--can-interface is for single-joint sessions"),
    ],
)
def test_an_option_it_cannot_honour_is_refused_by_name(monkeypatch, tmp_path, capsys, extra,
                                                       message):  # fmt: skip
    with pytest.raises(UsageError, match=message):
        _run(monkeypatch, tmp_path, capsys, *extra)


def test_the_abort_sentences_of_a_single_joint_session_are_unchanged():
    assert abort_sentence("angle-out-of-range", "angle 3.000 rad outside [0, 2] rad") == (
        "The elbow left the patient's allowed joint-angle window, so stimulation was stopped."
    )
    assert abort_sentence("sensor-timeout").startswith("The elbow-angle sensor")
    assert abort_sentence("angle-out-of-range", "wrist angle 3.000 rad outside").startswith(
        "The wrist left"
    )
    assert abort_sentence("angle-out-of-range", None, joints=True).startswith("A joint left")


def test_a_rearm_that_fails_ends_the_session_with_its_reason_not_an_internal_error(
    monkeypatch, tmp_path, capsys
):
    import fesapp.session.setup as setup
    from drivers.errors import DeviceFault

    build = setup.build_session

    def build_failing_rearm(*a, **kw):
        runner = build(*a, **kw)

        def rearm(*ra, **rkw):
            raise DeviceFault("stimulator did not answer in time")

        runner.rearm = rearm
        return runner

    monkeypatch.setattr(setup, "build_session", build_failing_rearm)
    code, out, _ = _run(monkeypatch, tmp_path, capsys, "--fault", "estop@0:1.0")
    assert any(line.startswith("re-arm failed (stimulator did not answer in time)")
               for line in out), out  # fmt: skip
    assert "session aborted" in out[-1] and code == 3
