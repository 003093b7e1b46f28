"""A stand-in application for test_rt_process: starts a real-time session and a trial, says
STIMULATING INDEX once the patient is being stimulated, then waits to be killed.

usage: python rt_parent.py DB_URL WIRE_LOG
"""

import functools
import sys
import time


def main() -> None:
    db_url, wire_log = sys.argv[1], sys.argv[2]
    import fesapp.session.setup as setup
    from fesapp.demo import open_demo_store
    from tests.session.rt_retry import calibrated, stimulating

    setup.RigSpec = functools.partial(setup.RigSpec, wire_log=wire_log)
    store, actor, patient_id = open_demo_store(db_url)
    runner = setup.build_session(store, actor, patient_id, setup.SessionConfig(realtime=True))
    print(f"SESSION {runner.recorder.session_id} {runner.rig.rt.process.pid}", flush=True)
    calibrated(runner)  # a trial aborted for a timing reason is retried (rt_retry)
    stimulating(runner)
    print(f"STIMULATING {runner.next_trial_index}", flush=True)  # the running trial's index
    time.sleep(60)


if __name__ == "__main__":
    main()
