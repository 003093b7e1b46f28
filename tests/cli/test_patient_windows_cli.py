"""`fesapp patient limits` and per-joint angle windows: each channel's window shown in degrees
(or that the patient's window applies), set with `--set 'channel[N].angle_window=MIN..MAX'`
in degrees and stored in radians as a new audited version, cleared with `none`; bad input is
one clear line and stores nothing; a session whose target leaves its channel's window is
refused naming the channel."""

from __future__ import annotations

import math

import pytest

from fesapp.cli import main
from fesapp.store import Actor, open_store
from fesapp.store.patients import limits_of
from tests.cli.clinic import ADMIN, CODE, THERAPIST, login, make_clinic
from tests.cli.test_patient_cli import one_error


@pytest.fixture
def clinic(tmp_path, monkeypatch) -> str:
    monkeypatch.setenv("FESAPP_LOG_DIR", str(tmp_path / "logs"))
    return make_clinic(tmp_path / "clinic.db")


def _limits(url: str):
    with open_store(url) as store, store.unit_of_work(Actor.system("t")) as repo:
        history = repo.limits_history(1)
        return len(history), limits_of(history[-1])


def _shown(capsys) -> dict[str, str]:
    lines = capsys.readouterr().out.splitlines()[1:]
    return dict(line.split(maxsplit=1) for line in lines)


def test_windows_are_shown_per_channel_in_degrees(clinic, capsys, monkeypatch):
    login(monkeypatch, THERAPIST)  # anyone who may open the patient reads them
    assert main(["patient", "limits", CODE, "--db", clinic]) == 0
    shown = _shown(capsys)
    assert shown["channel[1].angle_window"] == "-10..145° (-0.1745..2.531 rad)"
    assert shown["channel[1].joint"] == "elbow" and shown["channel[2].joint"] == "shoulder"
    assert shown["channel[3].angle_window"] == "-30..70° (-0.5236..1.222 rad)"
    assert shown["angle_min_rad"] == "-0.35 (-20.1°)"  # the patient's own window, as before
    assert "channel[1].angle_min_rad" not in shown


def test_an_admin_sets_and_clears_a_channel_window_as_new_audited_versions(
    clinic, capsys, monkeypatch
):
    login(monkeypatch, THERAPIST)
    argv = ["patient", "limits", CODE, "--db", clinic, "--set"]
    assert main([*argv, "channel[3].angle_window=-40..60"]) == 2
    assert "admin" in one_error(capsys)
    login(monkeypatch, ADMIN)
    assert main([*argv, "channel[3].angle_window= -40 .. 60 "]) == 0
    out = capsys.readouterr().out
    assert "limits v2 stored" in out and "channel[3].angle_window        -40..60°" in out
    versions, limits = _limits(clinic)
    assert versions == 2
    assert limits.channel(3).angle_min_rad == math.radians(-40)  # radians stored
    assert limits.angle_window(3) == (math.radians(-40), math.radians(60))
    assert main([*argv, "channel[3].angle_window=-40..60"]) == 0  # the same: no new version
    assert "limits unchanged (v2)" in capsys.readouterr().out
    assert main([*argv, "channel[2].angle_window=none"]) == 0
    shown = _shown(capsys)
    assert shown["channel[2].angle_window"] == "none (angle_min_rad..angle_max_rad apply)"
    versions, limits = _limits(clinic)
    assert versions == 3 and limits.angle_window(2) == (-0.35, 2.6)
    with open_store(clinic) as store, store.unit_of_work(Actor.system("t")) as repo:
        rows = [(a.field, a.new_value, a.actor) for a in repo.audit_entries("patient_limits")]
    assert ("channel[3].angle_max_rad", repr(math.radians(60)), ADMIN) in rows
    assert ("channel[2].angle_min_rad", None, ADMIN) in rows  # cleared


@pytest.mark.parametrize(
    ("setting", "says"),
    [
        ("channel[3].angle_window=60..-40", "channel 3 joint-angle window minimum 60° must be "
                                            "below its maximum -40°"),
        ("channel[3].angle_window=30..30", "minimum 30° must be below its maximum 30°"),
        ("channel[3].angle_window=-40..200", "maximum 200° is beyond half a turn (+-180°)"),
        ("channel[3].angle_window=-200..60", "minimum -200° is beyond half a turn"),
        ("channel[3].angle_window=abc", "'abc' is not MIN..MAX in degrees (e.g. -30..70)"),
        ("channel[3].angle_window=-40", "'-40' is not MIN..MAX in degrees"),
        ("channel[3].angle_window=x..60", "the minimum 'x' is not a number"),
        ("channel[3].angle_window=-40..inf", "the maximum 'inf' is not a finite number"),
        ("channel[3].angle_min_rad=-0.5", "a channel's window: 'channel[N].angle_window=MIN..MAX'"),
        ("channel[5].angle_window=0..90", "channel 5 has no limits yet: --set "
                                          "channel[5].max_current_ma and"),
    ],
)  # fmt: skip
def test_a_bad_window_is_one_clear_line_and_stores_nothing(
    clinic, capsys, monkeypatch, setting, says
):
    login(monkeypatch, ADMIN)
    assert main(["patient", "limits", CODE, "--db", clinic, "--set", setting]) == 2
    assert says in one_error(capsys)
    assert _limits(clinic)[0] == 1


def test_a_session_whose_target_leaves_its_channels_window_is_refused(clinic, capsys, monkeypatch):
    login(monkeypatch, ADMIN)
    argv = ["patient", "limits", CODE, "--db", clinic, "--set", "channel[1].angle_window=-10..100"]
    assert main(argv) == 0
    capsys.readouterr()
    login(monkeypatch, THERAPIST)  # the paper's 114.6 deg target, inside the patient's 149
    assert main(["session", "--mock", "--db", clinic, "--patient", CODE, "--trials", "1"]) == 2
    err = one_error(capsys)
    assert "target angle 114.6 deg is outside the patient's joint-angle window -10.0 to " in err
    assert "100.0 deg (channel 1)" in err


def test_an_admin_names_and_clears_a_channels_joint_as_audited_versions(
    clinic, capsys, monkeypatch
):
    import json

    login(monkeypatch, ADMIN)
    argv = ["patient", "limits", CODE, "--db", clinic, "--set"]
    assert main([*argv, "channel[3].joint=none"]) == 0
    shown = _shown(capsys)
    assert shown["channel[3].joint"] == "none (the joint at the channel's place in --joints)"
    assert shown["channel[3].angle_window"].startswith("-30..70°")  # the window stays
    versions, limits = _limits(clinic)
    assert versions == 2 and limits.channel(3).joint is None
    # the wrist moves to channel 4, a new channel; channel 3's window then names nobody
    assert (
        main(
            [
                *argv,
                "channel[4].max_current_ma=30",
                "--set",
                "channel[4].max_pulse_width_us=300",
                "--set",
                " channel[4].joint = Wrist ",
            ]
        )
        == 0
    )
    assert _shown(capsys)["channel[4].joint"] == "wrist"
    versions, limits = _limits(clinic)
    assert versions == 3 and limits.channel_of("wrist") == 4
    with open_store(clinic) as store, store.unit_of_work(Actor.system("t")) as repo:
        rows = [(a.field, a.old_value, a.new_value) for a in repo.audit_entries("patient_limits")]
    assert ("channel[3].joint", json.dumps("wrist"), None) in rows
    assert ("channel[4].joint", None, json.dumps("wrist")) in rows


@pytest.mark.parametrize(
    ("setting", "says"),
    [
        ("channel[3].joint=knee", "--set channel[3].joint: 'knee' is not a joint: give shoulder, "
                                  "elbow, wrist, or none"),
        ("channel[3].joint=elbow", "channel 3 names the elbow, as channel 1 does"),
        ("channel[9].joint=wrist", "'channel[9].joint' is not a limits field"),
    ],
)  # fmt: skip
def test_a_bad_joint_is_one_clear_line_and_stores_nothing(
    clinic, capsys, monkeypatch, setting, says
):
    login(monkeypatch, ADMIN)
    assert main(["patient", "limits", CODE, "--db", clinic, "--set", setting]) == 2
    assert says in one_error(capsys)
    assert _limits(clinic)[0] == 1
