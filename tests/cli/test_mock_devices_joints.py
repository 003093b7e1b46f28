"""`fesapp mock-devices --pty --joints shoulder:imu,elbow,wrist:imu`: the multi-joint world on
the real clock (issue 25): the RehaStim2 with a channel per joint, each joint's sensor on a pty,
a coupled virtual arm moved by what the emulated stimulator delivers (POSIX only; `rt`)."""

from __future__ import annotations

import itertools
import math
import re
import subprocess
import sys
import time

import pytest

from tests.cli.test_mock_devices import _RUN

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--joints", "shoulder:gps,elbow"], "unknown sensor 'gps' for the shoulder"),
        (["--joints", "elbow,knee"], "unknown joint 'knee'"),
        (["--joints", "elbow:imu,wrist", "--imu", "forearm"], "leave out --imu"),
        (["--joints", "elbow,wrist", "--muscle-delay-ms", "50"], "its own delay"),
        (["--joints", "elbow,wrist", "--channels", "1"], "one distinct channel per joint"),
        (["--joints", "elbow,wrist", "--channels", "3,3"], "one distinct channel per joint"),
        (["--joints", "elbow,wrist", "--channels", "1,9"], "the stimulator has channels 1-8"),
        (["--joints", "elbow,wrist", "--channels", "1,x"], "channel numbers 1-8"),
        (["--channels", "1,3"], "add --joints"),
    ],
)
def test_joint_options_are_checked(argv, message, monkeypatch, capsys) -> None:
    import fesapp.cli

    monkeypatch.setattr(fesapp.cli, "SUBCOMMANDS", ("mock_devices",))
    assert fesapp.cli.main(["mock-devices", "--pty", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err, err


def test_the_joints_world_drives_each_joint_from_its_channel() -> None:
    """`--channels 1,3` (the demo's elbow and wrist): the virtual arm reads the wrist's muscle
    from channel 3, as the session that chose those channels stimulates it."""
    from drivers.mock.rehastim2 import RehaStim2Emulator
    from fesapp.session.world.joints import JointsWorld

    world = JointsWorld(RehaStim2Emulator("pty"), ("elbow", "wrist"), (), channels=(1, 3))
    try:
        assert world.arm.channels == (1, 3) and world.channels == (1, 3)
    finally:
        world.close()
    with pytest.raises(ValueError, match="one distinct channel per joint"):
        JointsWorld(RehaStim2Emulator("pty"), ("elbow", "wrist"), (), channels=(2, 2))


def _angles(sensor, seconds: float, times: list[float] | None = None) -> list[float]:
    """The joint angle [deg] of every new pair of samples for `seconds` (their receive times
    appended to `times`)."""
    out, last = [], None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        sample = sensor.latest()
        if sample is not None and sample is not last:
            out.append(math.degrees(sample.angle_rad))
            if times is not None:
                times.append(sample.timestamp)
            last = sample
        time.sleep(0.005)
    return out


@pytest.mark.rt
def test_the_joints_world_serves_the_stimulator_and_each_joints_sensor() -> None:
    """The stimulator's line, the elbow's encoder, one MTi per segment the IMU joints need
    (trunk, upper arm for the shoulder; forearm, hand for the wrist). The real XsensImu driver
    on the trunk and upper-arm ptys reads the shoulder through ImuJointSensor: still at rest
    (about 0 deg after the rest-pose zeroing), then, with channel 1 (the anterior deltoid)
    stimulated through the real RehaStim2 driver, a smooth flexion of tens of degrees, and
    back down when the stimulation stops."""
    from drivers.base import ChannelStimulation
    from drivers.mock.segments import SegmentPose
    from drivers.rehastim2 import RehaStim2
    from drivers.xsens.angle_sensor import ImuJointSensor
    from drivers.xsens.driver import XsensImu
    from drivers.xsens.joint_angle import JointAngle

    argv = ["mock-devices", "--pty", "--joints", "shoulder:imu,elbow,wrist:imu", "--seconds", "12"]
    proc = subprocess.Popen([sys.executable, "-c", _RUN, *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    sensor = stim = None
    try:
        lines = [proc.stdout.readline() for _ in range(6)]  # type: ignore[union-attr]
        assert re.fullmatch(r"rehastim2: /dev/\S+\n", lines[0]), lines
        assert re.fullmatch(r"encoder elbow: /dev/\S+ \(slcan, node 2\)\n", lines[1]), lines
        paths = {}
        for line, segment in zip(lines[2:], ("trunk", "upper_arm", "forearm", "hand"),
                                 strict=True):  # fmt: skip
            match = re.fullmatch(rf"imu {segment}: (/dev/\S+)\n", line)
            assert match, lines
            paths[segment] = match.group(1)
        imus = [XsensImu(paths[s], name=s, stale_s=0.3) for s in ("trunk", "upper_arm")]
        axis, rest = SegmentPose().joint_model("shoulder")  # the sensors mounted as segments
        sensor = ImuJointSensor(*imus, JointAngle(axis, rest), name="shoulder")
        sensor.start(0.01)
        sensor.zero_rest_pose(0.5)
        still = _angles(sensor, 1.0)
        stim = RehaStim2(lines[0].split(": ", 1)[1].strip())
        stim.connect()
        stim.configure([1, 2, 3], 25)
        moving: list[float] = []
        times: list[float] = []
        for _ in range(15):  # 1.5 s of 140 us at 30 mA on channel 1: about one unit of input
            stim.update([ChannelStimulation(1, 140, 30), ChannelStimulation(2, 0, 30),
                         ChannelStimulation(3, 0, 30)])  # fmt: skip
            moving += _angles(sensor, 0.1, times)
        stim.stop()
        after = _angles(sensor, 1.5)
        assert sensor.faults == [] and stim.faults == []
        for driver in (sensor, stim):
            driver.close()
        sensor = stim = None
        _, err = proc.communicate(timeout=20)
    finally:
        for driver in (sensor, stim):
            if driver is not None:
                driver.close()
        proc.kill()
    assert proc.returncode == 0, err
    print(f"\nshoulder [deg]: at rest {min(still):.2f} to {max(still):.2f} ({len(still)} pairs); "
          f"stimulated up to {max(moving):.1f} ({len(moving)} pairs); 1.5 s after the stop "
          f"{after[-1]:.1f}")  # fmt: skip
    assert len(still) > 10 and max(abs(a) for a in still) < 1.5, still
    assert max(moving) > 20, moving
    # a smooth movement, not jumps: no faster than an arm moves (the reader may miss pairs
    # on a loaded host, so judged by speed between the pairs it got)
    speeds = [abs(b - a) / (tb - ta) for (ta, a), (tb, b)
              in itertools.pairwise(zip(times, moving, strict=True)) if tb > ta]  # fmt: skip
    assert sorted(speeds)[int(0.9 * len(speeds))] < 400, sorted(speeds)[-5:]  # a late pair: CI
    assert after[-1] < max(moving) - 10, (max(moving), after[-1])
    assert "imu 115200 8N1" in err and "channels 1 shoulder, 2 elbow, 3 wrist" in err, err
    assert re.search(r"imu trunk: sent \d+ samples, resets 0", err), err
