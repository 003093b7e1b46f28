"""Several joint-angle sensors read as one: a multi-joint rig's angles, one sensor per joint.

Any mix of sensors behind `AngleSensor` (a CANopen encoder, an IMU joint sensor) is read sample
by sample as one `JointAngles`: nothing until every joint has an angle, then the newest angle of
each joint stamped with the oldest receive time among them (so the supervisor's staleness limit
applies to the joint heard from last). A part's fault (raised by its `latest`) is the rig's
sensor fault, raised as it is.
"""

from __future__ import annotations

from collections.abc import Sequence

from drivers.base import AngleSensor, JointAngles


class JointSensors(AngleSensor):
    def __init__(self, joints: Sequence[str], sensors: Sequence[AngleSensor]) -> None:
        if not sensors or len(joints) != len(sensors):
            raise ValueError(f"{len(sensors)} sensors for {len(joints)} joints: one per joint")
        if len(set(joints)) != len(joints):
            raise ValueError(f"joint names must be unique, got {list(joints)}")
        self.joints = tuple(joints)
        self.sensors = tuple(sensors)

    def start(self, period_s: float) -> None:
        for sensor in self.sensors:
            sensor.start(period_s)

    def latest(self) -> JointAngles | None:
        samples = [s.latest() for s in self.sensors]
        if any(s is None for s in samples):
            return None
        times = tuple(float(s.timestamp) for s in samples)  # type: ignore[union-attr]
        return JointAngles(
            tuple(float(s.angle_rad) for s in samples),  # type: ignore[union-attr]
            min(times),
            self.joints,
            times,
        )

    def close(self) -> None:
        errors = []
        for sensor in self.sensors:
            try:
                sensor.close()
            except Exception as exc:  # close the rest; report the first
                errors.append(exc)
        if errors:
            raise errors[0]
