"""One frame written to a serial port without pyserial's wait after the write.

pyserial's `write` with a write timeout (the stimulator links' 0.1 s) writes, then waits in
select() for the port to be writable again, even when every byte was taken. On Linux a select
of a tty with no input waiting first waits for the tty's flip-buffer work (n_tty_poll ->
tty_buffer_flush_work: bytes the device sent, on their way into the line discipline), which
runs in a kworker of normal priority. Under real-time load that worker waits for a CPU, and so
did the real-time loop in its stimulator update (measured in 3-joint real-clock trials beside
another real-time session: one update blocked 83 ms, 7 missed samples). The e-stop writes its
stop frame the same way.

`write_frame` writes the frame with one non-blocking os.write on the port's descriptor (pyserial
opens a POSIX port O_NONBLOCK); only when the kernel does not take it all (the output buffer is
full: the device is not reading) does pyserial's write, with its timeout, send the rest. A port
without a descriptor (a URL port: loop://, the in-process mocks) is written by pyserial.
"""

from __future__ import annotations

import os
from typing import Any


def write_frame(port: Any, data: bytes) -> None:
    """Write `data` to `port` (a pyserial port). Raises what pyserial's write raises (a lost
    port: OSError / SerialException; a port that takes nothing for its write timeout:
    SerialTimeoutException)."""
    fd = _descriptor(port)
    if fd is None:
        port.write(data)
        return
    try:
        n = os.write(fd, data)
    except (BlockingIOError, InterruptedError):
        n = 0
    if n < len(data):
        port.write(data[n:])


def _descriptor(port: Any) -> int | None:
    """The port's OS descriptor when pyserial opened it non-blocking (POSIX), else None."""
    if not getattr(port, "is_open", False):
        return None
    fd = getattr(port, "fd", None)  # serialposix.Serial; URL ports have none
    if not isinstance(fd, int) or fd < 0:
        return None
    try:
        return fd if os.get_blocking(fd) is False else None
    except OSError:
        return None
