"""A joint-angle sensor made of two segment IMUs: `ImuJointSensor`, an `AngleSensor` with the
CAN encoder's contract (drivers.base, drivers.can_encoder).

- Two `XsensImu` (the proximal and the distal segment of the joint) and a `JointAngle` (the
  joint axis in the proximal sensor's frame and the rest pose's angle) give the angle.
- `start(period_s)` opens the drivers that are not open (configuration, measurement); their
  orientation rate must be at least 1/period_s. `stop()` closes them (it can start again),
  `close()` for good.
- `zero_rest_pose(duration_s)`: the patient holds the protocol's rest pose; the relative
  rotation is averaged over the window (JointAngle.zero_average). Refused (`RestPoseError`) if
  either segment or the joint moved by more than `max_motion_deg` from its mean during the
  window, or too few samples came. Until it succeeds, and again after a device restart
  (`ImuReset`: its heading reference may have changed), `latest()` is None: no angle that is
  not trusted, and the sensor reads as stale.
- `latest()`: the angle of the newest pair of samples. Samples are paired by SampleTimeFine
  when both have it: each device's counter is mapped onto the driver clock by the smallest
  (receive time - SampleTimeFine) of its last PAIR_WINDOW samples (the least delayed one), so
  the two devices' independent counters, their power-up times and the link's jitter drop out;
  the newer stream's sample nearest in time to the older stream's newest one is taken. A
  counter that goes back (a restart, its 119 h wrap) starts a new run of samples. Without
  SampleTimeFine the receive times are paired the same way.
- The sample's timestamp is the *older* of the two receive times, so staleness (`is_stale`)
  is that of the older sensor.
- Faults: either driver's faults (ImuStale, ImuReset, ImuDeviceError, ImuLinkLost: all
  SensorFault) are recorded in `faults`, passed to `on_fault` once and raised once, oldest
  first, on the caller's next start/latest/is_stale/check/zero_rest_pose; a lost link on every
  call after, as the encoder does.
"""

from __future__ import annotations

import bisect
import collections
import contextlib
import logging
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drivers.base import AngleSample, AngleSensor, FaultCallback
from drivers.errors import ImuConfigError, ImuFault, ImuLinkLost, ImuReset
from drivers.xsens import quaternion as qm
from drivers.xsens.driver import ImuSample, XsensImu
from drivers.xsens.joint_angle import JointAngle, relative
from protocols.xbus import mtdata2 as m

log = logging.getLogger(__name__)
PAIR_WINDOW = 32  # samples per device the pairing looks at (and maps the counter with)
HISTORY_S = 4.0  # the history each driver keeps: the longest zeroing window
MAX_MOTION_DEG = 3.0  # rest-pose zeroing: largest deviation from the mean allowed
_POLL_S = 0.01


class RestPoseError(RuntimeError):
    """The rest pose could not be captured (the arm moved, or too few samples came)."""

    def __init__(self, message: str, motion_deg: float | None = None) -> None:
        super().__init__(message)
        self.motion_deg = motion_deg

    def __reduce__(self):  # the movement too, across a process boundary (pickled)
        return type(self), (str(self), self.motion_deg)


@dataclass(frozen=True)
class RestPose:
    """What a zeroing used: paired samples, the largest deviation seen [deg] (segment or
    joint), the window [s]."""

    samples: int
    motion_deg: float
    duration_s: float


def _mapped(samples: Sequence[ImuSample]) -> list[tuple[float, ImuSample]]:
    """(time on the driver clock, sample), oldest first, for the run of samples since the
    counter last went back: SampleTimeFine mapped by the least delayed sample, else the
    receive times (the newest sample without SampleTimeFine: all by receive time)."""
    if not samples:
        return []
    if samples[-1].sample_time_fine is None:
        return [(s.timestamp, s) for s in samples]
    run = [samples[-1]]
    for s in reversed(samples[:-1]):
        if s.sample_time_fine is None or s.sample_time_fine >= run[-1].sample_time_fine:  # type: ignore[operator]
            break
        run.append(s)
    run.reverse()
    ticks = [s.sample_time_fine / m.SAMPLE_TIME_FINE_HZ for s in run]  # type: ignore[operator]
    offset = min(s.timestamp - t for s, t in zip(run, ticks, strict=True))
    return [(t + offset, s) for s, t in zip(run, ticks, strict=True)]


def _nearest(series: list[tuple[float, ImuSample]], times: list[float], t: float
             ) -> tuple[float, ImuSample]:  # fmt: skip
    i = bisect.bisect_left(times, t)
    candidates = [series[j] for j in (i - 1, i) if 0 <= j < len(series)]
    return min(candidates, key=lambda ts: abs(ts[0] - t))


def _spread_deg(quats: Sequence[qm.Quat]) -> float:
    """The largest angle [deg] of a rotation from the (sign-aligned) mean of `quats`."""
    first = np.array(quats[0])
    acc = np.zeros(4)
    for q in quats:
        v = np.array(q)
        acc += v if float(np.dot(v, first)) >= 0 else -v
    mean = qm.normalize(tuple(acc))  # type: ignore[arg-type]
    return math.degrees(max(qm.angle_between(q, mean) for q in quats))


class ImuJointSensor(AngleSensor):
    """A joint angle from two segment IMUs. See the module text for the contract."""

    def __init__(
        self,
        proximal: XsensImu,
        distal: XsensImu,
        joint: JointAngle,
        *,
        name: str = "joint",
        on_fault: FaultCallback | None = None,
        max_motion_deg: float = MAX_MOTION_DEG,
    ) -> None:
        if proximal is distal:
            raise ValueError("the proximal and the distal segment need two sensors")
        if not max_motion_deg > 0:
            raise ValueError(f"motion limit must be positive, got {max_motion_deg}")
        self.proximal, self.distal, self.joint = proximal, distal, joint
        self.name = name
        self.on_fault = on_fault
        self.max_motion_deg = max_motion_deg
        self.clock = proximal.clock
        self.faults: list[ImuFault] = []  # every fault of either sensor, for the session record
        self.rest_pose: RestPose | None = None
        self.period_s: float | None = None
        self._lock = threading.Lock()
        self._pending: collections.deque[ImuFault] = collections.deque()
        self._seen: set[int] = set()
        self._link_error: ImuLinkLost | None = None
        self._needs_zero: str | None = "not zeroed yet"
        self._cache: tuple[ImuSample, ImuSample, AngleSample] | None = None
        self._running = False
        self._closed = False
        for imu in (proximal, distal):
            imu.ensure_history(max(PAIR_WINDOW, math.ceil(imu.rate_hz * HISTORY_S)))
            imu.on_fault = self._forwarder(imu.on_fault)

    # ---- AngleSensor ---------------------------------------------------------------------
    def start(self, period_s: float) -> None:
        """Open (configure, start measuring) the drivers that are not open."""
        if self._closed:
            raise RuntimeError(f"{self.name}: the joint sensor is closed")
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period must be positive, got {period_s}")
        for imu in (self.proximal, self.distal):
            if imu.rate_hz * period_s < 1 - 1e-9:
                raise ValueError(f"{imu.name}: orientation at {imu.rate_hz} Hz is slower than "
                                 f"the period {period_s} s asks for")  # fmt: skip
        self.check()
        self.period_s = period_s
        for imu in (self.proximal, self.distal):
            if imu.state == "closed":
                imu.open()
            rate = imu.rate_hz_in_force or imu.rate_hz
            if rate * period_s < 1 - 1e-9:
                self.stop()
                raise ImuConfigError(f"{imu.name}: the device gives orientation at {rate} Hz, "
                                     f"slower than the period {period_s} s")  # fmt: skip
        self._running = True

    def latest(self) -> AngleSample | None:
        """The joint angle of the newest pair of samples (None before the first pair, before
        the rest pose is zeroed and after a device restart); raises a pending fault first."""
        self.check()
        with self._lock:
            if self._needs_zero is not None:
                return None
        pair = self._newest_pair()
        if pair is None:
            return None
        sp, sd = pair
        cache = self._cache
        if cache is not None and cache[0] is sp and cache[1] is sd:
            return cache[2]
        sample = AngleSample(self.joint.angle(sp.quaternion, sd.quaternion),
                             min(sp.timestamp, sd.timestamp))  # fmt: skip
        self._cache = (sp, sd, sample)
        return sample

    def stop(self) -> None:
        """Stop measuring: both drivers closed (back to Config State, ports released)."""
        self._running = False
        for imu in (self.proximal, self.distal):
            with contextlib.suppress(Exception):
                imu.close()

    def close(self) -> None:
        if self._closed:
            return
        self.stop()
        self._closed = True

    def check(self) -> None:
        """Raise the oldest pending fault of either sensor, if any (a lost link on every
        call)."""
        for imu in (self.proximal, self.distal):
            try:
                imu.check()
            except ImuFault as fault:  # passed to on_fault by the driver too: taken once
                self._take(fault)
        with self._lock:
            if self._pending:
                raise self._pending.popleft()
            link = self._link_error
        if link is not None:
            raise link.with_traceback(None)

    @property
    def zeroed(self) -> bool:
        return self._needs_zero is None

    def __enter__(self) -> ImuJointSensor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- rest pose -----------------------------------------------------------------------
    def zero_rest_pose(self, duration_s: float = 1.0) -> RestPose:
        """Capture the rest pose over the next `duration_s` (the patient still in the
        protocol's rest pose; real clock). RestPoseError if the arm moved or too few samples
        came; a fault of either sensor is raised as it comes."""
        if not self._running:
            raise RuntimeError(f"{self.name}: start the sensor before zeroing the rest pose")
        if not 0 < duration_s <= HISTORY_S:
            raise ValueError(f"zeroing window must be 0-{HISTORY_S:g} s, got {duration_s}")
        self.check()
        start = self.clock.now()
        while self.clock.now() < start + duration_s:
            time.sleep(_POLL_S)
            self.check()
        return self.zero_window(start, self.clock.now())

    def zero_window(self, start: float, end: float) -> RestPose:
        """Zero the rest pose on the samples received after `start`, up to `end` (driver
        clock; what was read at `start` came before the window),
        the patient held still in the rest pose meanwhile: what `zero_rest_pose` does after
        its wait. On a simulated clock the caller advances the world through the window
        itself (reading the sensor as it goes), then zeroes on it. Same refusals."""
        if not self._running:
            raise RuntimeError(f"{self.name}: start the sensor before zeroing the rest pose")
        duration_s = end - start
        if not 0 < duration_s <= HISTORY_S + 1e-9:
            raise ValueError(f"zeroing window must be 0-{HISTORY_S:g} s, got {duration_s}")
        self.check()
        # By each sample's own time (SampleTimeFine mapped onto the driver clock), not its
        # receive time: a polled driver stamps what waited in the port when it is read, and
        # after a trial a pty still holds the end of the reach behind what was read at `start`
        # (seen on the real clock: a zeroing after a trial refused, the elbow "moved" 26 deg).
        window = [[s for t, s in _mapped(imu.recent()) if start < t <= end]
                  for imu in (self.proximal, self.distal)]  # fmt: skip
        pairs = self._pairs(*window)
        rate = min(imu.rate_hz_in_force or imu.rate_hz for imu in (self.proximal, self.distal))
        wanted = max(3, math.floor(0.5 * duration_s * rate))
        if len(pairs) < wanted:
            raise RestPoseError(f"{self.name}: rest-pose zeroing got {len(pairs)} paired samples "
                                f"in {duration_s:.3g} s, at least {wanted} needed "
                                f"({self.proximal.name}: {len(window[0])}, {self.distal.name}: "
                                f"{len(window[1])})")  # fmt: skip
        spreads = {
            self.proximal.name: _spread_deg([p.quaternion for p, _ in pairs]),
            self.distal.name: _spread_deg([d.quaternion for _, d in pairs]),
            self.name: _spread_deg([relative(p.quaternion, d.quaternion) for p, d in pairs]),
        }
        motion = max(spreads.values())
        if motion > self.max_motion_deg:
            moved = ", ".join(f"{k} {v:.1f} deg" for k, v in spreads.items())
            raise RestPoseError(f"{self.name}: the arm moved during the rest-pose zeroing "
                                f"({moved} from the mean over {duration_s:.3g} s; limit "
                                f"{self.max_motion_deg:g} deg): hold the rest pose still and "
                                "zero again", motion_deg=motion)  # fmt: skip
        n = self.joint.zero_average((p.quaternion, d.quaternion) for p, d in pairs)
        self.rest_pose = RestPose(n, motion, duration_s)
        with self._lock:
            self._needs_zero = None
            self._cache = None
        return self.rest_pose

    # ---- pairing -------------------------------------------------------------------------
    def _newest_pair(self) -> tuple[ImuSample, ImuSample] | None:
        mp = _mapped(self.proximal.recent(PAIR_WINDOW))
        md = _mapped(self.distal.recent(PAIR_WINDOW))
        if not mp or not md:
            return None
        (tp, sp), (td, sd) = mp[-1], md[-1]
        if tp <= td:  # the distal sample nearest the proximal's newest
            sd = _nearest(md, [t for t, _ in md], tp)[1]
        else:
            sp = _nearest(mp, [t for t, _ in mp], td)[1]
        return sp, sd

    def _pairs(self, prox: Sequence[ImuSample], dist: Sequence[ImuSample]
               ) -> list[tuple[ImuSample, ImuSample]]:  # fmt: skip
        """Each proximal sample with the distal one nearest in time, within half the slower
        period."""
        mp, md = _mapped(prox), _mapped(dist)
        if not mp or not md:
            return []
        rate = min(imu.rate_hz_in_force or imu.rate_hz for imu in (self.proximal, self.distal))
        tolerance = 0.5 / rate
        times = [t for t, _ in md]
        out = []
        for tp, sp in mp:
            td, sd = _nearest(md, times, tp)
            if abs(td - tp) <= tolerance:
                out.append((sp, sd))
        return out

    # ---- faults --------------------------------------------------------------------------
    def _forwarder(self, chained: FaultCallback | None) -> FaultCallback:
        def forward(fault):  # the driver's reader thread
            self._take(fault)
            if chained is not None:
                try:
                    chained(fault)
                except Exception:
                    log.exception("on_fault callback failed for %r", fault)

        return forward

    def _take(self, fault: ImuFault) -> None:
        """Record a fault once (it may come by the callback and by the driver's check)."""
        with self._lock:
            if id(fault) in self._seen:
                return
            self._seen.add(id(fault))
            self.faults.append(fault)
            self._pending.append(fault)
            if isinstance(fault, ImuLinkLost) and self._link_error is None:
                self._link_error = fault
            if isinstance(fault, ImuReset):
                self._needs_zero = str(fault)
                self._cache = None
        callback = self.on_fault
        if callback is not None:
            try:
                callback(fault)
            except Exception:
                log.exception("on_fault callback failed for %r", fault)
