"""drivers.serial_write: a frame written without pyserial's select after the write (a select of
a tty with no input waits for the kernel's tty worker, 83 ms measured under real-time load)."""

from __future__ import annotations

import contextlib
import os
import time

import pytest
import serial

from drivers.serial_write import write_frame

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="POSIX pty")


@pytest.fixture
def pty_port():
    master, slave = os.openpty()
    port = serial.Serial(os.ttyname(slave), 460800, timeout=0.005, write_timeout=0.05)
    os.close(slave)
    yield master, port
    port.close()
    with contextlib.suppress(OSError):  # closed by the test
        os.close(master)


def _count_writes(port):
    calls = []
    real = port.write
    port.write = lambda data: calls.append(bytes(data)) or real(data)
    return calls


def test_a_frame_goes_out_in_one_write_without_pyserial(pty_port):
    master, port = pty_port
    calls = _count_writes(port)
    frame = bytes(range(1, 60))
    write_frame(port, frame)
    got = b""
    while len(got) < len(frame):
        got += os.read(master, 4096)
    assert got == frame and calls == []


def test_a_port_without_a_descriptor_is_written_by_pyserial():
    port = serial.serial_for_url("loop://", timeout=0.01)
    calls = _count_writes(port)
    write_frame(port, b"\xf0abc\x0f")
    assert calls == [b"\xf0abc\x0f"] and port.read(5) == b"\xf0abc\x0f"


def _fill(fd: int) -> int:
    """Write until the kernel takes no byte more; the bytes written."""
    n = 0
    for chunk in (4096, 256, 16, 1):
        while True:
            try:
                n += os.write(fd, b"x" * chunk)
            except BlockingIOError:
                break
    return n


def test_a_device_that_does_not_read_is_pyserial_s_write_timeout(pty_port):
    _, port = pty_port
    # fill the kernel's buffers (the device reads nothing) until they stay full: the tty
    # worker moves bytes on from the writer's buffer to the reader's when it gets the CPU,
    # late on a loaded machine (CI: the frame then went out), freeing room after a first fill
    quiet = tries = 0
    while quiet < 3:
        tries += 1
        assert tries < 200, "the pty kept taking bytes: something reads it"
        time.sleep(0.05)
        quiet = quiet + 1 if _fill(port.fd) == 0 else 0
    calls = _count_writes(port)
    with pytest.raises(serial.SerialTimeoutException):
        write_frame(port, b"frame")
    assert calls  # the rest went to pyserial, which waited its write timeout


def test_a_hung_up_port_raises_a_port_error(pty_port):
    master, port = pty_port
    os.close(master)  # the USB cable pulled: the tty hangs up
    with pytest.raises((OSError, serial.SerialException)):
        write_frame(port, b"frame")
