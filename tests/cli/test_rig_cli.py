"""`fesapp rig add | list | show | remove | check` and `fesapp session --rig` (issue 26), the
check and the session on `fesapp mock-devices --pty` as on a clinic's rig."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from fesapp.cli import main

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX")


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Private config dirs and databases, also for the child processes."""
    values = {
        "XDG_CONFIG_HOME": str(tmp_path / "user"),
        "XDG_CONFIG_DIRS": str(tmp_path / "etc"),
        "FESAPP_DB": f"sqlite:///{tmp_path}/fesapp.db",
        "FESAPP_DEMO_DB": f"sqlite:///{tmp_path}/demo.db",
        "FESAPP_LOG_DIR": str(tmp_path / "log"),
    }
    for key, value in values.items():
        monkeypatch.setenv(key, value)
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))


def test_add_list_show_remove(env, capsys) -> None:
    assert main(["rig", "list"]) == 0
    assert "no saved rigs" in capsys.readouterr().out
    argv = ["rig", "add", "ward", "--stimulator", "/dev/ttyUSB0", "--device", "p24"]
    assert main([*argv, "--can-interface", "socketcan", "--can-channel", "can0"]) == 0
    assert "rig ward saved in" in capsys.readouterr().out
    assert main(["rig", "add", "desk", "--stimulator", "/dev/ttyUSB1"]) == 0
    capsys.readouterr()
    assert main(["rig", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("desk: RehaStim2 at /dev/ttyUSB1, virtual arm")
    assert out[1].startswith("ward: RehaStim P24 / RehaMove3 at /dev/ttyUSB0, encoder node 1")
    assert main(["rig", "show", "ward"]) == 0
    assert "  can_channel = can0" in capsys.readouterr().out
    assert main(["rig", "add", "desk", "--stimulator", "/dev/ttyS0", "--system"]) == 0
    capsys.readouterr()
    assert main(["rig", "list"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "/dev/ttyUSB1" in first and "(replaces the system-wide one)" in first  # said
    assert main(["rig", "remove", "ward"]) == 0
    assert main(["rig", "show", "ward"]) == 2
    assert "no saved rig 'ward'; saved rigs: desk" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--stimulator", "/dev/x", "--can-interface", "slcan"], "go together"),
        (["--stimulator", "/dev/x", "--sensor-stale-ms", "500"], "--sensor-stale-ms: "),
        (["--stimulator", "mock-p24://x"], "--stimulator: rig 'r', key 'stimulator'"),
        (["--stimulator", "/dev/x", "--node-id", "200"], "--node-id: "),
    ],
)
def test_add_refuses_bad_values_in_one_line(env, capsys, argv, words) -> None:
    assert main(["rig", "add", "r", *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


def test_a_bad_rig_file_stops_list_and_session_with_its_line(env, capsys, tmp_path) -> None:
    path = tmp_path / "user" / "fesapp" / "rigs.toml"
    path.parent.mkdir(parents=True)
    path.write_text('[rigs.a]\nstimulator = "/dev/x"\nbitrate = 250000\n')
    assert main(["rig", "list"]) == 2
    assert f"{path}:3: unknown key 'bitrate'" in capsys.readouterr().err
    assert main(["session", "--rig", "a"]) == 2
    assert f"{path}:3: unknown key 'bitrate'" in capsys.readouterr().err


def test_session_rig_options_are_not_given_twice(env, capsys) -> None:
    assert main(["rig", "add", "bench", "--stimulator", "/dev/ttyUSB0"]) == 0
    assert main(["session", "--rig", "bench", "--device", "p24"]) == 2
    assert "--device comes from the saved rig bench" in capsys.readouterr().err
    assert main(["session", "--rig", "nope"]) == 2
    assert "no saved rig 'nope'" in capsys.readouterr().err


def _fesapp(*args: str, env: dict, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fesapp", *args],
        capture_output=True, text=True, env=env, timeout=timeout,
    )  # fmt: skip


@pytest.mark.rt
@pytest.mark.slow
def test_rig_check_and_session_on_mock_devices_then_the_port_removed(env, tmp_path) -> None:
    """The issue's 'done when': a rig of `mock-devices --pty`'s ports passes `rig check`, a
    session with --rig records rig and device identities in its export, and with the devices
    gone the check fails naming the fix."""
    assert _fesapp("db", "upgrade", env=env).returncode == 0
    devices = subprocess.Popen(
        [sys.executable, "-m", "fesapp", "mock-devices", "--pty", "--seconds", "150"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        pty = devices.stdout.readline().split(": ")[1].strip()  # type: ignore[union-attr]
        # a link, as /dev/serial/by-id/ gives a USB adapter: removing it removes "the port"
        # for sure (a freed pty's number may be reused at once by another program)
        stim = str(tmp_path / "ttyFES0")
        os.symlink(pty, stim)
        enc = devices.stdout.readline().split(": ")[1].split(" ")[0]  # type: ignore[union-attr]
        add = ["rig", "add", "bench", "--stimulator", stim, "--can-interface", "slcan"]
        assert _fesapp(*add, "--can-channel", enc, env=env).returncode == 0
        check = _fesapp("rig", "check", "bench", env=env)
        session = _fesapp("session", "--rig", "bench", "--trials", "1", "--no-ramp", env=env)
    finally:
        devices.send_signal(signal.SIGINT)
        try:
            devices.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            devices.kill()
            devices.communicate()
    lines = check.stdout.splitlines()
    assert check.returncode == 0, check.stdout + check.stderr
    assert all(line.startswith(("rig bench:", "ok ", "ready")) for line in lines), check.stdout
    assert f"ok      stimulator {stim}: RehaStim2, ScienceMode2 protocol version 1" in lines
    assert any(line.startswith("ok      encoder node 1: OPERATIONAL, heartbeat") for line in lines)
    assert "real-time priority: SCHED_FIFO" in check.stdout and "database:" in check.stdout

    # 3: a trial aborted (this shared machine's load can starve one); the record is the point
    assert session.returncode in (0, 3), session.stdout + session.stderr
    assert "(saved rig bench)" in session.stdout
    # the device line on the real-time path (the drivers run in the real-time process)
    assert "stimulator: RehaStim2, ScienceMode2 protocol version 1" in session.stdout
    assert (  # the identity object 0x1018 as the emulator's EDS has it
        "encoder: CiA 406 encoder node 1, vendor 0x00000000, product 0x00000406, revision "
        "0x00010000, serial 1, 4096 counts per revolution" in session.stdout
    )
    sid = session.stdout.split()[1].rstrip(":")
    out = tmp_path / "export"
    export = ("export", "--mock", sid, "--out", str(out), "--format")
    assert _fesapp(*export, "json", env=env).returncode == 0
    rig = json.loads((out / f"session-{sid}.json").read_text())["session"]["config"]["rig"]
    assert rig["saved_rig"]["name"] == "bench"
    assert rig["saved_rig"]["settings"]["can_channel"] == enc
    assert rig["devices"]["stimulator"] == {
        "kind": "RehaStim2", "protocol": "ScienceMode2", "protocol_version": 1,
    }  # fmt: skip
    assert rig["devices"]["encoder"]["node_id"] == 1
    assert rig["devices"]["encoder"]["product_code"] == 0x406
    assert _fesapp(*export, "html", env=env).returncode == 0
    html = (out / f"session-{sid}.html").read_text()
    assert "stimulator identity" in html and "saved rig bench" in html

    os.unlink(stim)  # the adapter unplugged
    gone = _fesapp("rig", "check", "bench", env=env)
    assert gone.returncode == 1
    assert f"problem port {stim}: {stim} does not exist; fix: plug in" in gone.stdout
    assert f"problem stimulator {stim}: not asked" in gone.stdout
    assert "problem(s)" in gone.stdout.splitlines()[-1]
