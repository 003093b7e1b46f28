"""A stand-in application for test_rt_process: starts a real-time session and a trial, says
STIMULATING once the patient is being stimulated, then waits to be killed.

usage: python rt_parent.py DB_URL WIRE_LOG
"""

import functools
import sys
import time


def main() -> None:
    db_url, wire_log = sys.argv[1], sys.argv[2]
    import fesapp.session.setup as setup
    from fesapp.demo import open_demo_store

    setup.RigSpec = functools.partial(setup.RigSpec, wire_log=wire_log)
    store, actor, patient_id = open_demo_store(db_url)
    runner = setup.build_session(store, actor, patient_id, setup.SessionConfig(realtime=True))
    print(f"SESSION {runner.recorder.session_id} {runner.rig.rt.process.pid}", flush=True)
    runner.calibrate()
    runner.confirm_map("the test", "the configured map, no ramp")
    runner.start_trial()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        live = runner.live()
        if live is not None and len(live["time"]) > 100 and live["pulse_us"].max() > 0:
            print("STIMULATING", flush=True)
            break
        time.sleep(0.01)
    time.sleep(60)


if __name__ == "__main__":
    main()
