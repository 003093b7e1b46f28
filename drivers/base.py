"""The small device interfaces the session runner programs against, and the clock they share.

A stimulator and an angle sensor each have one abstract class here; real drivers and mock devices
sit behind them, opened by URL, so the session does not care which one it has. Faults are typed
exceptions, one tree for every driver (drivers.errors); a driver that detects one in a background
thread also reports it through the `on_fault` callback and raises it on the caller's next call,
so no fault is lost in a thread.
"""

from __future__ import annotations

import abc
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from drivers.errors import DeviceFault


class Clock(Protocol):
    """Seconds on a monotonic time line. Real rigs use `MonotonicClock`; simulated sessions and
    tests use `ManualClock`, which drives drivers and emulators deterministically."""

    def now(self) -> float: ...


class MonotonicClock:
    def now(self) -> float:
        return time.monotonic()


class ManualClock:
    """A clock that only moves when told to: deterministic, as fast as the computation allows."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError(f"a clock cannot go backwards (dt = {dt})")
        with self._lock:
            self._t += dt
            return self._t


FaultCallback = Callable[[DeviceFault], None]


@dataclass(frozen=True)
class ChannelStimulation:
    """What one channel delivers: pulse width [us] and current [mA]. Mode 0 single pulse."""

    channel: int
    pulse_width_us: int
    current_mA: int
    mode: int = 0


@dataclass(frozen=True)
class AngleSample:
    """A joint angle [rad] with the time [s, on the driver's clock] it was received."""

    angle_rad: float
    timestamp: float


@dataclass(frozen=True)
class JointAngles:
    """The angles [rad] of several joints, one per sensor, in the session's joint order, with
    the receive time [s] of the oldest of them: a joint whose sensor went quiet makes the whole
    sample as old as its last angle, so one staleness limit guards every joint."""

    angles_rad: tuple[float, ...]
    timestamp: float
    joints: tuple[str, ...]
    # each joint's own receive time [s] (empty: not known), so a stop can name the stale joint
    timestamps: tuple[float, ...] = ()

    def stalest(self) -> str | None:
        """The joint whose angle is the oldest (None where the times are not known)."""
        if len(self.timestamps) != len(self.joints) or not self.joints:
            return None
        return self.joints[min(range(len(self.joints)), key=self.timestamps.__getitem__)]


class Stimulator(abc.ABC):
    """A multi-channel stimulator: configure, update, stop."""

    on_fault: FaultCallback | None = None

    @abc.abstractmethod
    def connect(self, timeout: float = 2.0) -> None:
        """Open the link and complete the device handshake."""

    @abc.abstractmethod
    def configure(self, channels: Sequence[int], frequency_hz: float) -> None:
        """Prepare stimulation on `channels` (1-based) at `frequency_hz`; nothing is delivered."""

    @abc.abstractmethod
    def update(self, stimulation: Sequence[ChannelStimulation]) -> None:
        """Deliver (start or change) stimulation on the configured channels."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop all stimulation now. Must be safe to call at any time, repeatedly."""

    def update_unless(
        self, stimulation: Sequence[ChannelStimulation], stopped: Callable[[], bool]
    ) -> bool:
        """`update`, unless `stopped()` is true when the frame would be written; False if
        refused. Drivers override it to call `stopped` under the lock that writes their frames
        (the stop frame included), so that an e-stop's stop frame is never followed by an
        update. This default is only as atomic as its caller's own locking."""
        if stopped():
            return False
        self.update(stimulation)
        return True

    def emergency_stop(self) -> object:
        """Put the stop command on the wire at once, without waiting for an answer (e-stop,
        fault paths). Devices without a faster path than `stop` use it."""
        return self.stop()

    def arm(self) -> None:  # noqa: B027 - optional hook
        """A trial starts: allow updates again after a stop (drivers that refuse updates after a
        stop, and devices that need their stimulation mode prepared again, do it here)."""

    def delivered(self) -> Sequence[ChannelStimulation] | None:
        """The stimulation in force now as the device confirmed it (an update takes effect at
        the device's next pulse), or None if the driver cannot tell (then: what was sent)."""
        return None

    def service(self, now: float | None = None) -> None:  # noqa: B027 - optional hook
        """Keep-alive step for drivers run without a background thread (simulated time)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop stimulation if possible, then release the link."""


class AngleSensor(abc.ABC):
    """A joint-angle sensor with a latest sample."""

    on_fault: FaultCallback | None = None

    @abc.abstractmethod
    def start(self, period_s: float) -> None:
        """Start cyclic measurement with the given period."""

    @abc.abstractmethod
    def latest(self) -> AngleSample | None:
        """The newest sample, or None before the first."""

    def is_stale(self, now: float, max_age: float) -> bool:
        sample = self.latest()
        return sample is None or now - sample.timestamp > max_age

    @abc.abstractmethod
    def close(self) -> None:
        """Stop measurement and release the bus."""
