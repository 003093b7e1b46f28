"""Joint angles from two segment orientations (drivers.xsens.joint_angle), and their accuracy
through the real driver against the virtual arm's truth (docs/imu.md, "Measured error").

    PYTHONPATH=. pytest -s tests/drivers/test_xsens_joint_angle.py -k accuracy

prints the RMS error of the elbow and the wrist over the reaching movement."""

from __future__ import annotations

import contextlib
import math
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.mock.segments import reaching
from drivers.mock.xsens import XsensEmulator
from drivers.xsens import quaternion as qm
from drivers.xsens.driver import XsensImu
from drivers.xsens.joint_angle import JointAngle, estimate_axis, relative, twist_angle
from tests.drivers.xsens_ptys import on_ptys

unit_vectors = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: sum(c * c for c in v) > 0.1)
angles = st.floats(-3.0, 3.0)


@given(axis=unit_vectors, angle=angles, swing_axis=unit_vectors)
def test_twist_recovers_the_angle_about_the_axis(axis, angle, swing_axis):
    a = qm.unit(axis)
    assert math.isclose(twist_angle(qm.from_axis_angle(a, angle), a), angle, abs_tol=1e-9)
    # a swing about an axis perpendicular to a does not change the twist
    s = qm.unit(swing_axis)
    along = sum(x * y for x, y in zip(s, a, strict=True))
    if abs(along) < 0.99:
        perp = qm.unit(tuple(si - along * ai for si, ai in zip(s, a, strict=True)))
        delta = qm.multiply(qm.from_axis_angle(perp, 0.4), qm.from_axis_angle(a, angle))
        assert math.isclose(twist_angle(delta, a), angle, abs_tol=1e-9)


@given(mp=unit_vectors, md=unit_vectors, heading=angles, theta=angles)
def test_zeroed_angle_is_independent_of_mounting_and_heading(mp, md, heading, theta):
    """Sensors mounted anyhow, a common heading error: the zeroed twist is the joint angle."""
    axis_seg = qm.unit((1.0, 0.1, 0.0))
    m_p, m_d = qm.from_rotation_vector(mp), qm.from_rotation_vector(md)
    world = qm.from_axis_angle((0, 0, 1), heading)
    seg_p = qm.multiply(world, qm.from_axis_angle((0, 1, 0), 0.3))

    def sensors(angle):
        seg_d = qm.multiply(seg_p, qm.from_axis_angle(axis_seg, angle))
        return qm.multiply(seg_p, m_p), qm.multiply(seg_d, m_d)

    joint = JointAngle(qm.rotate(qm.conjugate(m_p), axis_seg), rest_angle_rad=0.2)
    joint.zero(*sensors(0.2))
    assert math.isclose(joint.angle(*sensors(theta)), theta, abs_tol=1e-6) or math.isclose(
        abs(joint.angle(*sensors(theta)) - theta), 2 * math.pi, abs_tol=1e-6)  # fmt: skip


def test_not_zeroed_is_an_error():
    with pytest.raises(RuntimeError, match="rest pose"):
        JointAngle((1, 0, 0)).angle(qm.IDENTITY, qm.IDENTITY)


def test_axis_estimated_from_a_calibration_movement():
    axis = qm.unit((0.2, 1.0, -0.3))
    deltas = [qm.multiply(qm.from_rotation_vector((0.01 * (i % 3), 0, 0.005)),
                          qm.from_axis_angle(axis, 0.02 * i)) for i in range(1, 60)]  # fmt: skip
    est = estimate_axis(deltas, hint=(0, 1, 0))
    assert qm.angle_between((0, *est), (0, *axis)) < math.radians(2)


def test_zero_average_uses_every_sample():
    joint = JointAngle((1, 0, 0))
    q = qm.from_axis_angle((1, 0, 0), 0.5)
    assert joint.zero_average([(qm.IDENTITY, q), (qm.IDENTITY, tuple(-c for c in q))]) == 2
    assert qm.angle_between(joint.q_rest, relative(qm.IDENTITY, q)) < 1e-9


def close_all(drivers: dict[str, XsensImu]) -> None:
    for drv in drivers.values():
        drv.close()


MOUNTINGS = {
    "upper_arm": qm.from_rotation_vector((0.3, 1.2, -0.2)),
    "forearm": qm.from_rotation_vector((-1.0, 0.2, 0.6)),
    "hand": qm.from_rotation_vector((0.1, -0.4, 2.0)),
}
RMS_TARGET_DEG = 1.0


@pytest.mark.rt
def test_accuracy_against_the_virtual_arm():
    """Three MTi emulators (default noise 0.25 deg RMS, heading drift 0.01 deg/s) on ptys fed by
    the virtual arm's reaching movement, three drivers, the rest pose zeroed on the first still
    second: elbow and wrist angle RMS error against the arm's truth <= 1 deg. Not timed: the
    samples are paired by their SampleTimeFine, not by when they arrived."""
    arm = reaching()
    t0 = time.monotonic() + 1.0  # the movement starts after the devices are measuring
    emulators = {
        name: XsensEmulator(
            name,
            orientation=arm.sensor(name, MOUNTINGS[name], t0),
            seed=i,
            drift_deg_per_s=(0.01, -0.01, 0.01)[i],
        )
        for i, name in enumerate(("upper_arm", "forearm", "hand"))
    }
    drivers = {}
    with contextlib.ExitStack() as stack:
        ptys = stack.enter_context(on_ptys(emulators.values()))
        stack.callback(close_all, drivers)  # the drivers first, then the ptys stop
        for name, p in zip(emulators, ptys, strict=True):
            # Samples are paired by the device's SampleTimeFine, so a stall of this host does not
            # touch the accuracy measured here; staleness has its own tests (test_xsens.py).
            drivers[name] = XsensImu(p.path, name=name, history=5000, stale_s=0.5)
            drivers[name].open()
        time.sleep(max(0.0, t0 + arm.duration_s - time.monotonic()) + 0.2)
        series = {}
        for name, drv in drivers.items():
            emu = emulators[name]
            series[name] = {
                round(emu.time_of(s.sample_time_fine) * 1000): s.quaternion
                for s in drv.recent()  # a copy under the reader thread's lock
                if s.sample_time_fine is not None
            }
            drv.check()
            assert drv.stats.gaps == 0
    results = {}
    for joint, (prox, dist) in (("elbow", ("upper_arm", "forearm")),
                                ("wrist", ("forearm", "hand"))):  # fmt: skip
        common = sorted(set(series[prox]) & set(series[dist]))
        t_of = {k: k / 1000 - t0 for k in common}
        rest = [k for k in common if 0.0 <= t_of[k] < 0.8]
        moving = [k for k in common if 0.8 <= t_of[k] <= arm.duration_s]
        assert len(rest) > 50 and len(moving) > 500
        axis = qm.rotate(qm.conjugate(MOUNTINGS[prox]), arm.joint_axis(joint))
        model = JointAngle(axis, rest_angle_rad=arm.joint_angle(joint, 0.0))
        model.zero_average((series[prox][k], series[dist][k]) for k in rest)
        errors = [model.angle(series[prox][k], series[dist][k]) - arm.joint_angle(joint, t_of[k])
                  for k in moving]  # fmt: skip
        rms = math.degrees(math.sqrt(sum(e * e for e in errors) / len(errors)))
        peak = math.degrees(max(abs(e) for e in errors))
        results[joint] = rms
        print(f"\n{joint}: RMS {rms:.3f} deg, max {peak:.3f} deg over {len(errors)} samples")
    assert all(rms <= RMS_TARGET_DEG for rms in results.values()), results
