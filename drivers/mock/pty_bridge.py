"""Expose an emulator on a pseudo-terminal, so any program can open it as a serial device.

The bridge owns both ends of a pty (`PtyPort`): the slave end is put in raw mode (no echo, no
line editing, bytes pass unchanged) and kept open, so the master never sees EIO while no client
is connected; a client opens the slave path (e.g. /dev/pts/5) with pyserial or any terminal
program, and after it closes another client may open it again, as a real USB-serial port
(`drivers.mock.pty_port` says what that takes on a pty). What the device does when its host
goes quiet is the emulator's: the RehaStim2's watchdog stops stimulation, resets its modes and
sends Init again (ScienceMode2 2.3, 5.2), so the next client finds it as after power-on. A thread
moves bytes between the master end and the emulator every 5 ms. Output the client does not read
is dropped once the pty buffer is full (a real device's bytes are lost the same way), and pyserial
flushes stale input when it opens the port. POSIX only.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading

import serial

from drivers.mock.pty_port import PtyPort
from drivers.mock.rehastim2 import RehaStim2Emulator

POLL_S = 0.005


class PtyBridge:
    def __init__(self, emulator: RehaStim2Emulator) -> None:
        self.emulator = emulator
        self.port: PtyPort | None = None
        self._master: int | None = None
        self._path: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bytes_in = 0
        self.bytes_out = 0
        self.bytes_dropped = 0

    @property
    def path(self) -> str:
        if self._path is None:
            raise RuntimeError("the bridge is not started")
        return self._path

    def start(self) -> str:
        """Open the pty and start moving bytes; the path a client should open."""
        if self._thread is not None:
            raise RuntimeError("the bridge is already started")
        self.port = PtyPort()
        self._master, self._path = self.port.fd, self.port.path
        self._thread = threading.Thread(target=self._run, name="pty-bridge", daemon=True)
        self._thread.start()
        return self._path

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self.port is not None:
            self.port.close()
        self._master = None

    def __enter__(self) -> PtyBridge:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        master = self._master
        assert master is not None
        port = self.port
        assert port is not None
        while not self._stop.is_set():
            port.keep_reopenable()  # the next client's open must succeed
            readable, _, _ = select.select([master], [], [], POLL_S)
            if readable:
                try:
                    data = os.read(master, 4096)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:
                    return  # pty closed under us
                if data:
                    self.bytes_in += len(data)
                    with contextlib.suppress(serial.SerialException):  # device "unplugged"
                        self.emulator.host_write(data)
            try:
                out = self.emulator.host_read(4096, timeout=0)
            except serial.SerialException:
                out = b""
            while out:
                try:
                    n = os.write(master, out)
                except BlockingIOError:
                    self.bytes_dropped += len(out)
                    break
                except OSError:
                    return
                self.bytes_out += n
                out = out[n:]
