"""`fesapp session --stimulator PORT`: a real RehaStim2 driver on a serial port, virtual arm."""

import os
import pty
import tty

import pytest

from drivers.mock.pty_bridge import PtyBridge
from drivers.mock.rehastim2 import RehaStim2Emulator
from fesapp.cli import main
from protocols import sciencemode2 as sm2


@pytest.mark.rt
def test_bench_session_on_a_pseudo_terminal(tmp_path, capsys, monkeypatch):
    """The emulated RehaStim2 behind a pty, as `fesapp mock-devices --pty` gives it: the driver
    talks to it over a real tty; the arm moves with what the device acknowledged."""
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    emulator = RehaStim2Emulator("bench-pty")  # real clock, vendor latency
    try:
        with PtyBridge(emulator) as bridge:
            rc = main(["session", "--stimulator", bridge.path, "--trials", "1", "--no-ramp"])
    finally:
        emulator.shutdown()
    out = capsys.readouterr().out
    assert f"RehaStim2 at {bridge.path} with a virtual arm" in out
    assert "trial  1:" in out and rc in (0, 3)  # 3 only if this loaded machine starved a trial
    assert emulator.received(sm2.Command.INIT_CHANNEL_LIST_MODE)
    assert emulator.answers(sm2.Result.WRONG_MODE) == [] and emulator.watchdog_expiries == 0
    if "trial  1: complete" in out:
        assert emulator.delivered_pulses, "a complete stimulated trial delivered pulses"


def test_a_port_that_cannot_be_opened_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    assert main(["session", "--stimulator", "/dev/no-such-tty", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/dev/no-such-tty" in err and "Traceback" not in err


@pytest.mark.rt
def test_a_port_where_nothing_answers_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    master, slave = pty.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    try:
        assert main(["session", "--stimulator", path, "--trials", "1"]) == 2
    finally:
        os.close(master)
        os.close(slave)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"no stimulator answered on {path}" in err


def test_faults_that_need_the_emulator_are_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    rc = main(["session", "--stimulator", "/dev/ttyUSB0", "--fault", "stim-error@1:1"])
    assert rc == 2 and "needs the emulated stimulator" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # argparse: one rig or the other
        main(["session", "--mock", "--stimulator", "/dev/ttyUSB0"])
    assert info.value.code == 2


@pytest.mark.rt
def test_bench_session_with_a_p24_on_a_pseudo_terminal(tmp_path, capsys, monkeypatch):
    """`--stimulator PORT --device p24` (issue 16): the P24 driver over a real tty to the
    emulated P24, as `fesapp mock-devices --pty --device p24` gives it; the virtual arm moves
    with the Ml_Updates the device acknowledged."""
    from drivers.mock.p24 import P24Emulator

    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    emulator = P24Emulator("bench-p24")  # real clock, execution times and answer latency
    with PtyBridge(emulator) as bridge:
        rc = main(
            ["session", "--stimulator", bridge.path, "--device", "p24", "--trials", "1",
             "--no-ramp"]
        )  # fmt: skip
    out = capsys.readouterr().out
    assert f"RehaStim P24 / RehaMove3 at {bridge.path} with a virtual arm" in out
    assert "trial  1:" in out and rc in (0, 3)  # 3 only if this loaded machine starved a trial
    if "trial  1: complete" in out:
        assert emulator.pulses, "a complete stimulated trial delivered pulses"
        assert "max pulse 0 us" not in out.split("trial  1:")[1].splitlines()[0], out
