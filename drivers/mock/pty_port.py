"""The device end of a pseudo-terminal that host programs open, close and open again.

A real USB-serial port can be opened by one program after another. A pty, as it stands, cannot
for a device with parity (the RehaStim2's 8E1): the Linux pty driver silently clears PARENB in
the slave's termios, and tcsetattr then fails with EINVAL when the request changed nothing else
on the line. Measured here (glibc 2.36, kernel 6.18): PARENB alone fails, PARENB with any other
change succeeds; strace shows TCSETS returning 0 and the TCGETS after it without PARENB. A first
host's request changes the speed from the pty's default and succeeds; a second host finds the
line at its speed already and fails (pyserial: "(22, 'Invalid argument')" on open). That is why
a second `fesapp session` against one running `fesapp mock-devices --pty` failed.

So the port keeps one setting of the line apart from what any raw-mode host asks for: IGNBRK
(ignore a received break). Every raw-mode host clears it (pyserial's configure, cfmakeraw), so
its request always changes something and is accepted; a pty never receives a break, so the bit
changes nothing for the host that is connected. The port sets it again after each host's
configure (`keep_reopenable`, called every poll of the bridge thread), which also lets a host
change its settings later in a session. Termios ioctls on a Linux pty master act on the slave,
so this goes through the master. The slave stays open here, so the master never sees EIO while
no host is connected. POSIX only.
"""

from __future__ import annotations

import contextlib
import os
import termios
import tty


class PtyPort:
    """The master end (`fd`) of a new raw pty and the slave's `path` a host opens."""

    def __init__(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.fd: int | None = master
        self._slave: int | None = slave
        self.path = os.ttyname(slave)
        self.marks = 0  # times a host's settings were found unmarked (about once per host)
        self.keep_reopenable()

    def keep_reopenable(self) -> None:
        """Set IGNBRK on the line if a host's configure cleared it (see the module text)."""
        fd = self.fd
        if fd is None:
            return
        with contextlib.suppress(termios.error, OSError):
            attrs = termios.tcgetattr(fd)
            if not attrs[0] & termios.IGNBRK:
                attrs[0] |= termios.IGNBRK
                termios.tcsetattr(fd, termios.TCSANOW, attrs)
                self.marks += 1

    def close(self) -> None:
        """The device goes away: a connected host's port hangs up."""
        fds = (self.fd, self._slave)
        self.fd = self._slave = None
        for fd in fds:
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
