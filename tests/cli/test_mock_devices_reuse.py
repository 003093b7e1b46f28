"""One `fesapp mock-devices --pty` process serves client after client on both ptys, as a real
RehaStim2 on a USB-serial port and a USB-CAN adapter do (real-time, POSIX only)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
import serial

from drivers.base import ChannelStimulation
from protocols import sciencemode2 as sm2

pytestmark = [
    pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX"),
    pytest.mark.rt,  # real clock: ptys and a mock-devices process
]

RS2_LINE = {"baudrate": 460800, "parity": serial.PARITY_EVEN}  # 8E1: what the pty cannot hold


def test_pty_port_takes_a_parity_request_from_client_after_client() -> None:
    """The root cause: a pty drops PARENB, and an 8E1 request that changes nothing else fails
    (EINVAL) on the line a previous client left at 460800. The port keeps IGNBRK set between
    configures (the bridge thread calls keep_reopenable every poll), so every open succeeds."""
    from drivers.mock.pty_port import PtyPort

    port = PtyPort()
    try:
        for n in range(1, 4):
            client = serial.Serial(port.path, timeout=0.1, **RS2_LINE)  # raises on failure
            port.keep_reopenable()
            client.timeout = 0.2  # a reconfigure later in a session is accepted too
            port.keep_reopenable()
            assert port.marks == 1 + 2 * n  # its own at start, then after each configure
            client.close()
            port.keep_reopenable()
            assert port.marks == 1 + 2 * n  # nothing to do while no client configures
    finally:
        port.close()


def test_next_client_finds_the_device_as_after_power_on() -> None:
    """ScienceMode2 2.3 / 5.2: no valid packet within WatchdogTimeout (1200 ms) -> stimulation
    stopped, all modes reset, the RehaStim2 sends Init (every InitRepetitionTime, 500 ms).
    A client that leaves while stimulating: the next one gets an Init and a stopped device."""
    from drivers.mock.pty_bridge import PtyBridge
    from drivers.mock.rehastim2 import RehaStim2Emulator

    emulator = RehaStim2Emulator("pty-reuse-test")
    try:
        with PtyBridge(emulator) as bridge:
            first = serial.Serial(bridge.path, timeout=0.05, **RS2_LINE)
            init = _read_frames(first, sm2.Command.INIT)[0]
            first.write(sm2.encode_message(init.packet_number, sm2.InitAck(0)))  # 4.1 echo
            first.write(sm2.encode_message(1, sm2.InitChannelListMode((1,), 80)))
            _read_frames(first, sm2.Command.INIT_CHANNEL_LIST_MODE_ACK)
            pulse = sm2.ChannelPulse(200, 20)
            first.write(sm2.encode_message(2, sm2.StartChannelListMode((pulse,))))
            _read_frames(first, sm2.Command.START_CHANNEL_LIST_MODE_ACK)
            assert emulator.stimulating
            first.close()  # the host went away mid-stimulation, no stop sent

            second = serial.Serial(bridge.path, timeout=0.05, **RS2_LINE)
            frames = _read_frames(second, sm2.Command.INIT, within_s=5.0)
            assert sm2.decode_message(frames[-1]) == sm2.Init(1)
            assert not emulator.stimulating and emulator.watchdog_expiries == 1
            assert emulator.mode == sm2.StimulationMode.START
            second.close()
    finally:
        emulator.shutdown()


def test_one_mock_devices_process_serves_three_sessions_in_turn() -> None:
    """The real drivers open, use and close both ptys three times against ONE process."""
    from drivers.can_encoder import CanEncoder
    from drivers.rehastim2 import RehaStim2

    proc = subprocess.Popen(
        [sys.executable, "-m", "fesapp", "mock-devices", "--pty", "--seconds", "120"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p)),
    )
    try:
        stim = proc.stdout.readline().split(": ", 1)[1].strip()  # type: ignore[union-attr]
        enc = proc.stdout.readline().split(": ", 1)[1].split(" ")[0]  # type: ignore[union-attr]
        for _ in range(3):
            drv = RehaStim2(stim)
            drv.connect(timeout=3.0)  # a device still acknowledged sends Init after 1.2 s
            drv.configure([1, 2], 20)
            drv.update([ChannelStimulation(1, 100, 10), ChannelStimulation(2, 200, 20)])
            drv.stop()
            drv.close()
            assert drv.faults == []
            sensor = CanEncoder(1, interface="slcan", channel=enc, threaded=True)
            try:
                sensor.start(0.01)
                _wait(lambda s=sensor: s.latest() is not None)
                assert sensor.faults == []
            finally:
                sensor.close()
        proc.send_signal(2)  # SIGINT, the documented Ctrl-C
        _, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    # Each client: InitAck, InitChannelListMode, StartChannelListMode, StopChannelListMode
    # (stop and close). The device is still acknowledged when the next client comes, so its
    # Init follows the 1200 ms watchdog (ScienceMode2 2.3, 5.2): one expiry per reconnect.
    assert "received 15 frames" in err and "watchdog expiries 2" in err, err


def _wait(cond, within_s: float = 5.0) -> None:
    deadline = time.monotonic() + within_s
    while not cond():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.01)


def _read_frames(port: serial.Serial, command: int, within_s: float = 2.0) -> list[sm2.Frame]:
    """Frames read until one with `command` arrives (that one last)."""
    decoder, frames = sm2.StreamDecoder(), []
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        frames += decoder.feed(port.read(port.in_waiting or 1))
        if any(f.command == command for f in frames):
            return frames
    raise AssertionError(f"no frame {command} within {within_s} s: {frames}")
