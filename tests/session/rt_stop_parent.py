"""A stand-in application for test_rt_stop_path: a bench session (the stimulator driver in the
real-time process, on the pty of a `fesapp mock-devices` process), a calibration, then a
stimulated trial. Prints SESSION, STIMULATING once the patient is stimulated, then waits for
the trial to end (the test signals the real-time process), prints TRIAL with the stored
outcome as JSON, ends the session and exits.

usage: python rt_stop_parent.py DB_URL PORT DEVICE
"""

import json
import sys


def main() -> None:
    db_url, port, device = sys.argv[1:4]
    import fesapp.session.setup as setup
    from fesapp.demo import open_demo_store
    from tests.session.rt_retry import calibrated, stimulating

    store, actor, patient_id = open_demo_store(db_url)
    with store.unit_of_work(actor) as repo:
        code = repo.get_patient(patient_id).code
    config = setup.SessionConfig(hardware="bench", serial_url=port, device=device)
    runner = setup.build_session(store, actor, patient_id, config)
    rt = runner.rig.rt
    line = rt.guard.wait_line(5)
    print(f"SESSION {runner.recorder.session_id} {rt.process.pid} {int(line)} {code}", flush=True)
    calibrated(runner)  # a trial aborted for a timing reason is retried (rt_retry)
    stimulating(runner)
    print(f"STIMULATING {runner.next_trial_index}", flush=True)
    ended = runner.wait(60)
    summary = runner.trials[-1]
    loss = rt.guard.loss
    stop = None if loss is None else loss.stop
    outcome = {
        "ended": ended,
        "status": summary.status,
        "abort_kind": summary.abort_kind,
        "detail": summary.abort_detail,
        "samples": summary.samples,
        "why": None if loss is None else loss.why,
        "detected_at": None if loss is None else loss.detected_at,
        "stop_written_at": None if stop is None else stop.written_at,
        "acknowledged": None if stop is None else stop.acknowledged,
    }
    print("TRIAL " + json.dumps(outcome), flush=True)
    runner.end("aborted", "the real-time process was lost")
    runner.close()
    store.close()
    print("DONE", flush=True)


if __name__ == "__main__":
    main()
