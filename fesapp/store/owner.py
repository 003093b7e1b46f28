"""Which process runs a session, and whether that process is still alive.

A session records host name, pid and the process's start mark. On the same host a session is
stale when its pid is gone, or when the pid now belongs to another process (pid reuse: the
start mark differs). A session of another host is never judged from here: it may be alive.
The start mark is Linux's boot id plus the process start time in clock ticks
(/proc/PID/stat field 22); elsewhere it is None and only the pid is checked.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Owner:
    host: str
    pid: int
    start: str | None


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


def process_start(pid: int) -> str | None:
    """The start mark of process `pid`, or None if unknown (no /proc, or no such process)."""
    boot = _boot_id()
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[-1].split()  # the command name may contain spaces and ')'
    if boot is None or len(fields) < 20:
        return None
    return f"{boot}:{fields[19]}"  # field 22 overall = index 19 after pid and (comm)


def this_process() -> Owner:
    return Owner(socket.gethostname()[:255], os.getpid(), process_start(os.getpid()))


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    except (OverflowError, ValueError, OSError):
        return False
    return True


def is_dead(host: str | None, pid: int | None, start: str | None) -> bool | None:
    """True if the owner is certainly gone, False if it may run, None if it cannot be judged
    here (another host). No owner recorded (a session of fesapp before revision 0003) counts
    as gone: such a session cannot belong to a process that records its sessions."""
    if host is None or pid is None:
        return True
    if host != socket.gethostname()[:255]:
        return None
    if pid <= 0 or not pid_alive(pid):
        return True
    if start is not None:
        now = process_start(pid)
        if now is not None and now != start:
            return True  # the pid was reused by another process
    return False
