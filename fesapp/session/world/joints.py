"""The multi-joint mock world on the real clock (issue 25): what `fesapp mock-devices --pty
--joints shoulder:imu,elbow,wrist` serves.

One stimulator emulator (channel `channels[j]` drives joint j: by default joint j on channel
j + 1, as a session puts the joints its patient's limits name no channel for), the coupled
virtual arm of the reach3 scenario reduced to the joints given
(`fesapp.session.joints.joints_scenario`; the patient relaxed: no voluntary effort, moved only
by what the emulated stimulator delivers, each muscle after its own delay), ticked every 10 ms,
and per joint its sensor on a pty: an "encoder" joint a CiA 406 encoder emulator (node j + 1)
behind an emulated SLCAN adapter of its own, an "imu" joint the two Xsens MTi emulators of the
segments it links (one per segment, shared by the joints that meet there;
`drivers.mock.segments.JOINTS`), fed by a `SegmentPose` that every joint's angle sets each tick
(an encoder joint moves its segments too). The MTi are mounted as their segments (identity
mounting): a joint's axis in its proximal sensor's frame and its rest angle are
`SegmentPose().joint_model(joint)` (the coupled arm's angle: 0 at rest, positive towards the
reach).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Sequence
from typing import Any

IMU_RECORD_LIMIT = 10_000  # frames each MTi emulator keeps (the command runs for hours)


class ImuPtys:
    """The emulated Xsens MTi of the IMU joints on the real clock, each on a pty of its own
    (started): one per segment the IMU joints link (`drivers.mock.segments.JOINTS`, shared by
    the joints that meet there), each reporting its segment's orientation in `pose` (a
    `SegmentPose` the arm's joint angles set each tick) with the emulator's default noise and
    heading drift, its sensor at `mountings[segment]` (sensor in segment; identity without).
    What `fesapp mock-devices --pty --joints` serves, and the session's mock world
    (fesapp.session.world.process). `close()` stops them."""

    def __init__(
        self,
        joints: Sequence[str],
        sensors: Sequence[str],
        *,
        clock: Any = None,
        mountings: dict[str, Any] | None = None,
        first_seed: int = 0,
    ) -> None:
        from drivers.mock.segments import JOINTS, SEGMENTS, SegmentPose
        from drivers.mock.xsens import XsensEmulator, XsensPty
        from drivers.xsens import quaternion as qm

        self.pose = SegmentPose()
        self.ptys: dict[str, Any] = {}  # segment -> XsensPty
        wanted = {seg for j, kind in zip(joints, sensors, strict=True) if kind == "imu"
                  for seg in JOINTS[j]}  # fmt: skip
        try:
            for i, seg in enumerate(s for s in SEGMENTS if s in wanted):
                emu = XsensEmulator(
                    f"imu-{seg}",
                    clock,
                    orientation=self.pose.sensor(seg, (mountings or {}).get(seg, qm.IDENTITY)),
                    seed=first_seed + i,
                    device_id=0x037001A2 + i,
                    record_limit=IMU_RECORD_LIMIT,
                )
                self.ptys[seg] = XsensPty(emu)
                self.ptys[seg].start()
        except BaseException:
            self.close()
            raise

    @property
    def paths(self) -> dict[str, str]:
        """segment -> the pty a driver opens (115200 8N1)."""
        return {seg: pty.path for seg, pty in self.ptys.items()}

    @property
    def emulators(self) -> dict[str, Any]:
        return {seg: pty.emulator for seg, pty in self.ptys.items()}

    def silence(self, seconds: float) -> None:
        """Every MTi sends nothing for `seconds` (a `sensor-dropout`)."""
        for pty in self.ptys.values():
            pty.emulator.silence(seconds)

    def close(self) -> None:
        for pty in self.ptys.values():
            with contextlib.suppress(Exception):
                pty.stop()


class JointsWorld:
    """The devices, their ptys and the ticking arm; `close()` stops everything."""

    def __init__(
        self,
        emulator: Any,
        joints: Sequence[str],
        sensors: Sequence[str],
        period_s: float = 0.01,
        channels: Sequence[int] | None = None,
    ) -> None:
        from drivers.base import MonotonicClock
        from drivers.mock.arm import AngleFanout, RecruitmentCurve, VirtualArm
        from drivers.mock.encoder import EncoderEmulator, unique_channel
        from drivers.mock.pty_bridge import PtyBridge
        from drivers.mock.slcan import SlcanAdapter
        from fesapp.session.joints import check_sensors, joints_scenario
        from fesapp.session.rigs.local import MockArmSettings, _ArmPlant

        self.joints = tuple(joints)
        self.sensors = check_sensors(self.joints, sensors)
        self.channels = tuple(channels or range(1, len(self.joints) + 1))
        if len(self.channels) != len(self.joints) or len(set(self.channels)) != len(self.channels):
            raise ValueError(
                f"one distinct channel per joint, got {list(self.channels)} for {list(self.joints)}"
            )
        self.clock = MonotonicClock()
        self.emulator = emulator
        self.period_s = period_s
        self.encoders: dict[str, Any] = {}  # joint -> EncoderEmulator
        self.adapters: dict[str, Any] = {}  # joint -> SlcanAdapter
        self.nodes = {j: node for node, j in enumerate(self.joints, start=1)}
        self.imus: dict[str, Any] = {}  # segment -> XsensPty
        self._imus: ImuPtys | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._ticker: threading.Thread | None = None
        self.bridge = PtyBridge(emulator)
        try:
            self.stimulator_path = self.bridge.start()
            for j, kind in zip(self.joints, self.sensors, strict=True):
                if kind != "encoder":
                    continue
                bus = unique_channel()
                self.encoders[j] = EncoderEmulator(bus, self.nodes[j], clock=self.clock)
                self.adapters[j] = SlcanAdapter(bus)
                self.adapters[j].start()
            self._imus = ImuPtys(self.joints, self.sensors, clock=self.clock)
            self.imus, self.pose = self._imus.ptys, self._imus.pose
            arm = joints_scenario(self.joints).arm()
            arm.begin_rest(1)  # relaxed: only the stimulation moves the arm
            self.plant = _ArmPlant(arm)
            s = MockArmSettings(channels=self.channels, delay_ms=0.0,
                                period_s=period_s)  # fmt: skip
            curve = RecruitmentCurve(s.threshold_nC, s.gain_per_nC, s.saturation_nC)

            def stimulation():
                out = emulator.output()
                return {ch: out[ch] for ch in s.channels}

            targets = [
                AngleFanout(*([self.encoders[j]] if j in self.encoders else []),
                            self.pose.target(j))
                for j in self.joints
            ]  # fmt: skip
            self.arm = VirtualArm(self.plant, stimulation, targets, channels=s.channels,
                                  curves=[curve] * len(s.channels), delay_ms=0.0,
                                  period_s=period_s)  # fmt: skip
        except BaseException:
            self.close()
            raise

    def encoder_path(self, joint: str) -> str:
        return self.adapters[joint].path

    def start(self) -> None:
        """The arm ticks every period from now on (a late tick is not caught up in a burst)."""
        if self._ticker is not None:
            return

        def run() -> None:
            nxt = self.clock.now()
            while not self._stop.is_set():
                nxt += self.period_s
                delay = nxt - self.clock.now()
                if delay > 0:
                    self._stop.wait(delay)
                if self.clock.now() - nxt > self.period_s:
                    nxt = self.clock.now()
                with self._lock:
                    self.arm.tick()

        self._ticker = threading.Thread(target=run, name="mock-joints-arm", daemon=True)
        self._ticker.start()

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=1.0)
        if self._imus is not None:
            self._imus.close()
        for adapter in self.adapters.values():
            with contextlib.suppress(Exception):
                adapter.stop()
        for encoder in self.encoders.values():
            with contextlib.suppress(Exception):
                encoder.close()
        with contextlib.suppress(Exception):
            self.bridge.stop()
        with contextlib.suppress(Exception):
            self.emulator.shutdown()
