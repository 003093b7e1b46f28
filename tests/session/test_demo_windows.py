"""The demo patient's per-joint angle windows, each channel naming its joint (1 the elbow's
triceps, 2 the shoulder's deltoid, 3 the wrist extensors): they hold reach3's movements with
margin whatever order the joints are typed in, an existing demo database gets them as a new
limits version (a window a demo admin set is kept; the old demo's windows, written for joint j
on channel j, are replaced), and the demo reach of three joints runs without an abort."""

from __future__ import annotations

import math

from fesapp.store.limits import ChannelLimit

R = math.radians
JOINTS = ("shoulder", "elbow", "wrist")


def test_the_demo_patient_holds_each_joint_of_the_reach_to_its_own_window(demo):
    from fesapp.demo import DEMO_WINDOWS_DEG
    from fesapp.session.joints import joint_specs, window_problems
    from fesapp.store.patients import limits_of

    store, actor, patient_id = demo
    with store.unit_of_work(actor) as repo:
        lim = limits_of(repo.current_limits(patient_id))
    assert [c.joint for c in lim.channels] == ["elbow", "shoulder", "wrist"]
    for names in (JOINTS, ("elbow", "wrist"), ("wrist", "shoulder")):
        specs = joint_specs(names, limits=lim)
        assert window_problems(specs, lim) == []
        for spec in specs:  # each reach well inside its joint's window, on its channel
            assert lim.channel(spec.channel).joint == spec.joint
            lo, hi = DEMO_WINDOWS_DEG[spec.channel]
            assert lim.angle_window(spec.channel) == (R(lo), R(hi))
            assert R(lo) <= R(-10) and spec.target_rad < R(hi) - R(30), spec  # rest at 0
    assert [s.channel for s in joint_specs(JOINTS, limits=lim)] == [2, 1, 3]
    assert [s.channel for s in joint_specs(("elbow", "wrist"), limits=lim)] == [1, 3]
    assert DEMO_WINDOWS_DEG[1] == (-10.0, 145.0)  # the elbow's, also the single joint's


def test_an_existing_demo_database_gets_the_windows_as_a_new_version(tmp_path):
    from dataclasses import replace

    from fesapp.demo import DEMO_LIMITS, open_demo_store
    from fesapp.store.patients import limits_of

    url = f"sqlite:///{tmp_path / 'demo.db'}"
    store, actor, pid = open_demo_store(url)
    with store.unit_of_work(actor) as repo:
        assert limits_of(repo.current_limits(pid)) == DEMO_LIMITS  # a new one: v1 has them
        # as a demo database before the windows: channel 1 only (before the multi-joint demo
        # too), no window; then one a demo admin gave channel 2 with a window of its own
        plain = replace(DEMO_LIMITS, channels=(ChannelLimit(1, 30, 300),))
        repo.set_limits(pid, plain)
    store.close()
    store, actor, pid = open_demo_store(url)
    with store.unit_of_work(actor) as repo:
        history = repo.limits_history(pid)
        assert len(history) == 3  # the demo's channels and windows added as version 3
        now = limits_of(history[-1])
    store.close()
    # channel 1 keeps its values and gets the demo's window; channels 2 and 3 come whole
    assert now.channel(1) == replace(
        DEMO_LIMITS.channel(1), max_current_ma=30, max_pulse_width_us=300
    )
    assert now.channels[1:] == DEMO_LIMITS.channels[1:]
    own = replace(DEMO_LIMITS.channel(2), angle_min_rad=R(0), angle_max_rad=R(90))
    store, actor, pid = open_demo_store(url)
    with store.unit_of_work(actor) as repo:
        repo.set_limits(pid, replace(now, channels=(now.channel(1), own, now.channel(3))))
    store.close()
    store, actor, pid = open_demo_store(url)  # nothing missing: no new version
    with store.unit_of_work(actor) as repo:
        assert len(repo.limits_history(pid)) == 4
        assert limits_of(repo.current_limits(pid)).channel(2) == own  # a window kept as set
        cleared = replace(now.channel(3), angle_min_rad=None, angle_max_rad=None)
        repo.set_limits(pid, replace(now, channels=(now.channel(1), own, cleared)))
    store.close()
    store, actor, pid = open_demo_store(url)  # a window a demo admin cleared stays cleared
    with store.unit_of_work(actor) as repo:
        assert len(repo.limits_history(pid)) == 5
        assert limits_of(repo.current_limits(pid)).channel(3) == cleared
    store.close()


def test_the_demo_reach_of_three_joints_runs_without_an_abort(tmp_path):
    import os
    import subprocess
    import sys

    env = {**os.environ, "FESAPP_DEMO_DB": f"sqlite:///{tmp_path / 'demo.db'}",
           "FESAPP_LOG_DIR": str(tmp_path)}  # fmt: skip
    run = subprocess.run(
        [sys.executable, "-m", "fesapp", "session", "--mock", "--joints", "shoulder,elbow,wrist",
         "--trials", "3"],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "ABORTED" not in run.stdout
    assert "summary: 4 trials (0 aborted), session completed" in run.stdout, run.stdout


def test_a_demo_database_from_before_channel_joints_gets_them_as_a_new_version(tmp_path):
    """The 0010 demo: windows on channels 1-3 written for joint j on channel j, no joint named.
    Each channel gets its joint and, where it still has the old demo's window, the new one; a
    window a demo admin set stays, unnamed (a multi-joint session then asks whose it is)."""
    from dataclasses import replace

    from fesapp.demo import DEMO_LIMITS, open_demo_store
    from fesapp.store.patients import limits_of

    old = {1: (-10, 150), 2: (-10, 145), 3: (-30, 70)}
    url = f"sqlite:///{tmp_path / 'demo.db'}"
    store, actor, pid = open_demo_store(url)
    with store.unit_of_work(actor) as repo:
        before = tuple(
            replace(c, joint=None, angle_min_rad=R(old[c.channel][0]),
                    angle_max_rad=R(old[c.channel][1]))
            for c in DEMO_LIMITS.channels
        )  # fmt: skip
        repo.set_limits(pid, replace(DEMO_LIMITS, channels=before))
    store.close()
    store, actor, pid = open_demo_store(url)
    with store.unit_of_work(actor) as repo:
        history = repo.limits_history(pid)
        assert len(history) == 3
        assert limits_of(history[-1]) == DEMO_LIMITS  # names and the new windows
        own = replace(before[1], angle_min_rad=R(0), angle_max_rad=R(90))
        repo.set_limits(pid, replace(DEMO_LIMITS, channels=(before[0], own, before[2])))
    store.close()
    store, actor, pid = open_demo_store(url)
    with store.unit_of_work(actor) as repo:
        now = limits_of(repo.current_limits(pid))
        assert len(repo.limits_history(pid)) == 5
    store.close()
    assert now.channel(1) == DEMO_LIMITS.channel(1) and now.channel(3) == DEMO_LIMITS.channel(3)
    assert now.channel(2) == own  # the demo admin's window, naming no joint
