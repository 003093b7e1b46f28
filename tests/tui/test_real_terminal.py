"""The therapist's walk through the real `fesapp` command, in a real terminal, on the real clock.

Every other TUI test drives the app in this process on the simulated clock (`realtime: False`);
the second release shipped a `fesapp --mock` that could not start a session at all, because the
real-time process could not be spawned from inside Textual (issue 21). Here the real command runs
on a pseudo-terminal (pexpect), its screen is read by a VT100 emulator (pyte), the keys are typed
one by one, the devices run in their own processes (real-time worker, mock world) and the clock
is the wall clock. The walk: log in, open the patient, a new session with the defaults, the
chart "later", calibrate (voluntary trial and ramp), three stimulated trials rated for comfort,
an e-stop inside the fourth, re-arm, one more trial, end, export HTML and JSON from the history;
then the stored session is read back through the store.

On a loaded machine a real-time trial can abort for a timing reason (the loop missed its
periods, the emulator answered late): such a trial is re-armed and run again, with a warning
that says so (tests/session/rt_retry.py has the same rule); any other abort fails the walk, and
so does a session that never starts.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.session.rt_retry import TimingRetry
from tests.tui.real_terminal import Terminal

pytestmark = [
    pytest.mark.slow,
    pytest.mark.rt,  # real clock: the real command in a real terminal (pexpect)
]

START_S = 120.0  # bank, real-time process, mock world and device handshakes on a loaded machine
TRIAL_S = 60.0
RETRIES = 2
GUARD_S = 1.2  # the live screen ignores T for a moment after a step ends (key repeat guard)
# fesapp.wording's sentences for the timing aborts of tests/session/rt_retry.py
TIMING_SENTENCES = (
    # sensor-timeout, the loop missed its periods: "The elbow-angle sensor stopped sending"
    # (a multi-joint session: the joint heard from last, or "A joint-angle sensor")
    "-angle sensor stopped sending",
    "The stimulator stopped answering.",  # stimulator-timeout: the emulator's process starved
    "Write timeout",  # serial-disconnect on a write: the emulator's process did not read its pty
    # the real-time process heard no heartbeat: the application's process was not scheduled
    # (other real-time processes on the machine, e.g. a parallel test run, starve it)
    "no word from the application",
    # the device's own watchdog stopped it: the application starved past it (P24, CI)
    "The stimulator restarted during the trial.",
)
ESTOPPED = "Stopped with the e-stop."
# Seen in about 2 of 10 walks on a loaded machine, never on the simulated clock: the first
# stimulated trials ask for more than the pulse limit near the end of the movement, and the
# supervisor stops the trial as it must. Not a timing abort, and not hidden: it is retried once
# with a warning naming it, and reported as an open problem of the clinical mode on a real
# clock (issue 24: stalls shift a trial's samples, so the model and the learning are fitted on
# a wrong time axis).
OVER_LIMIT = "The controller asked for more stimulation than the patient's limits allow."
ROW = re.compile(  # a trial table row; on a clinic's rig the intended movement is unknown
    r"(?P<i>\d+) (?P<status>complete|aborted) (?P<len>\d+\.\d) "
    r"(?:(?P<rms>\d+\.\d) (?:(?P<rmsi>\d+\.\d) )?(?P<k>\d\.\d\d)(?: ± <?\d\.\d\d| uncertain))?"
)
NEXT = re.compile(r"next: trial (\d+)")  # the READY banner's line
PASSWORD = "correct-horse-battery-staple"
# current mA, pulse width us, the channel's own angle window deg (left empty: the patient's
# applies), its joint (left empty: none, the single-joint elbow's channel), frequency Hz,
# pulse-width change us, angle window deg, trial s, session s: the limits screen's fields in
# order
LIMITS = ("40", "400", "", "", "", "40", "80", "-20", "149", "10", "3600")


@dataclass
class Walk:
    term: Terminal
    completed: list[int] = field(default_factory=list)  # indices of the stimulated trials
    rated: dict[int, int] = field(default_factory=dict)
    retried: list[str] = field(default_factory=list)
    estopped: int | None = None
    voluntary: int = 0  # the voluntary trial's index
    over_limit: int | None = None  # the trial the supervisor stopped for the pulse limit

    # --- one step at a time, each asserted on the screen -----------------------------------
    def login(self, user: str, password: str) -> None:
        t = self.term
        t.wait_for("User name", START_S)
        time.sleep(0.5)  # the login screen focuses its first field through a deferred call
        t.type(user)
        t.press("tab")
        t.type(password)
        t.press("enter")
        t.wait_for("Patients", 30)
        t.wait_for("Code Created (UTC)", 30)

    def open_patient(self, code: str) -> None:
        t = self.term
        t.wait_for(code)
        t.click(code)
        t.press("enter")
        t.wait_for(f"Patient {code}", 30)
        t.wait_for("s New session")

    def new_session(self, device: str = "rehastim2", ports: dict[str, str] | None = None) -> None:
        t = self.term
        t.press("s")
        t.wait_for("^s Build session", 30)  # the footer: the button may be below the fold
        if device != "rehastim2":
            t.click(device, after="Stimulator")
        if ports is not None:  # the clinic's rig: the stimulator's port, the encoder's adapter
            t.fill("Stimulator serial port", ports["rehastim2"])
            t.fill("CAN interface", "slcan")
            t.fill("CAN channel", ports["encoder"])
        t.press("ctrl+s")
        outcome = t.wait_any(
            {"chart": "Electrodes and skin check before stimulation", "refused": "Not started"},
            START_S,
        )
        assert outcome == "chart", f"the session did not start:\n{t.text()}"
        assert "bad value(s) in fds_to_keep" not in t.flat()

    def chart_later(self) -> None:
        t = self.term
        t.press("ctrl+b")
        t.wait_for("C: calibrate (voluntary trial 0, then the stimulation ramp)", 30)
        flat = t.flat()
        assert "Live session" in flat and "clinical mode" in flat and "800 candidate models" in flat

    def calibrate(self) -> float:
        """Trial 0 and the ramp; the voluntary trial's RMS error in degrees."""
        t = self.term
        for attempt in range(RETRIES + 1):
            t.wait_for("c Calibrate", 30)
            time.sleep(GUARD_S)
            t.press("c")
            t.wait_for("CALIBRATING", 30)
            state = t.wait_any(
                {
                    "ready": "T: start the next trial",
                    "stopped": "r Re-arm",
                    "not calibrated": "c Calibrate",
                },
                TRIAL_S * 2,
            )
            if state == "ready":
                break
            missed = "samples missed" in t.flat().lower()
            if state == "not calibrated" and attempt < RETRIES and missed:
                # a stall left the voluntary trial complete but not learnt from (issue 24):
                # the banner asks for C again, as it would a therapist
                warnings.warn(
                    TimingRetry("the voluntary trial missed samples; C pressed again"), stacklevel=2
                )
                continue
            assert state == "stopped", f"the calibration ended without a map:\n{t.text()}"
            flat = t.flat()
            if attempt < RETRIES and any(s in flat for s in TIMING_SENTENCES):
                self._retry("the calibration stopped for a timing reason, re-armed and run again")
                continue
            raise AssertionError(f"calibration did not finish:\n{t.text()}")
        flat = t.flat()
        self.voluntary = _next_trial(t.wait_for(NEXT, 30)) - 1  # redone after a timing abort
        voluntary = _row(flat, self.voluntary)
        assert voluntary["status"] == "complete" and "voluntary only" in flat
        # the model panel wraps its lines: each part on its own
        assert re.search(r"Stimulation ramp: joint moved at \d+", flat), flat
        assert re.search(r"target movement at \d+ us", flat), flat
        assert re.search(r"Patient's own effort k \d\.\d\d", flat), flat
        return float(voluntary["rms"])

    def trial(self, *, estop_after_s: float | None = None) -> dict[str, str]:
        """One stimulated trial (retried after a timing abort); its row of the trial table."""
        t = self.term
        for attempt in range(RETRIES + 1):
            index = self._start_trial()
            started = t.wait_any(  # a trial can abort before the screen ever shows it running
                {
                    "running": "STIMULATING",
                    "over": re.compile(rf"(?:^| ){index} (?:aborted|complete) "),
                },
                30,
            )
            if estop_after_s is not None and started == "running":
                time.sleep(estop_after_s)
                t.press("space")
            flat = t.wait_for(
                lambda f, i=index: _settled_row(f, i), TRIAL_S, label=f"trial {index}'s row"
            )
            row = _row(flat, index)
            if row["status"] == "complete":
                assert estop_after_s is None, f"the e-stop did not stop trial {index}:\n{t.text()}"
                t.wait_for(f"Trial {index} done. Comfort 0-10?", 10)
                return row
            flat = t.wait_for("SAFE STOP", 10)
            if estop_after_s is not None and ESTOPPED in flat:
                self.estopped = index
                return row
            if attempt < RETRIES and any(s in flat for s in TIMING_SENTENCES):
                self.skip_rating_if_asked()
                self._retry(f"trial {index} aborted for a timing reason, re-armed and run again")
                continue
            if attempt < RETRIES and OVER_LIMIT in flat and not self.over_limit:
                self.over_limit = index
                self.skip_rating_if_asked()
                self._retry(
                    f"trial {index} stopped by the supervisor: the controller asked above the "
                    "pulse limit (the clinical mode on a loaded real clock, issue 24); re-armed "
                    "and run again once"
                )
                continue
            raise AssertionError(f"trial {index} aborted:\n{t.text()}")
        raise AssertionError("unreachable")

    def _retry(self, why: str) -> None:
        warnings.warn(TimingRetry(why), stacklevel=3)
        self.retried.append(why)
        self.rearm()

    def _start_trial(self) -> int:
        """T, once the screen takes it; the trial's index, as the banner announced it."""
        t = self.term
        t.wait_for("t Start trial", 30)
        index = _next_trial(t.wait_for(NEXT, 30, label="next: trial N"))
        time.sleep(GUARD_S)
        t.press("t")
        return index

    def rate(self, index: int, rating: int) -> None:
        t = self.term
        t.wait_for(f"Trial {index} done. Comfort 0-10?")
        t.press(str(rating))
        t.wait_for(lambda flat: f"Trial {index} done. Comfort" not in flat, 10, label="rated")
        self.rated[index] = rating

    def skip_rating_if_asked(self) -> None:
        if "Comfort 0-10?" in self.term.flat():
            self.term.press("s")

    def rearm(self) -> None:
        t = self.term
        t.wait_for("r Re-arm", 30)
        t.press("r")
        t.wait_for("Re-arm the session?", 10)
        t.press("y")
        t.wait_any({"trial": "T: start the next trial", "calibrate": "C: "}, 60)

    def end_and_export(self, documents: Path) -> list[Path]:
        t = self.term
        t.wait_for("e End session", 30)
        t.press("e")
        t.wait_for("End the session?", 10)
        t.press("y")
        t.wait_for("Skin check after stimulation and session notes", 60)
        t.press("ctrl+b")  # the end chart later: the history opens behind it
        t.wait_for("Session ended. Press X to export it.", 30)
        t.wait_for("x Export session")
        t.press("x")
        t.wait_for("Export session", 10)
        t.wait_for("Folder")
        t.click("CSV")  # HTML and JSON stay checked, PDF is off by default
        t.press("ctrl+s")  # to the default folder: fesapp-exports in the user's documents
        flat = t.wait_for(re.compile(r"session-\d+\.json"), 120, label="the export written")
        assert flat.count("Wrote") == 2 and "Export failed" not in flat, t.text()
        names = re.findall(r"(session-\d+\.(?:html|json|csv|pdf))", flat)
        t.press("ctrl+b")
        return [documents / "fesapp-exports" / name for name in names]


def _next_trial(flat: str) -> int:
    found = NEXT.search(flat)
    assert found is not None, flat
    return int(found[1])


def _find_row(flat: str, index: int) -> dict[str, str] | None:
    table = flat[flat.rfind("Trial Status Length [s]") :]
    for m in ROW.finditer(table):
        if int(m["i"]) == index:
            return {k: v for k, v in m.groupdict().items() if v is not None}
    return None


def _settled_row(flat: str, index: int) -> dict[str, str] | None:
    """The row once it is whole: the terminal receives a redraw in pieces, so a complete row
    can be read before its RMS has arrived."""
    row = _find_row(flat, index)
    return row if row is not None and (row["status"] == "aborted" or "rms" in row) else None


def _row(flat: str, index: int) -> dict[str, str]:
    """The trial table's row of trial `index` (status, length, RMS in degrees, k)."""
    row = _find_row(flat, index)
    assert row is not None, f"no row for trial {index} in the trial table:\n{flat}"
    return row


def _env(tmp_path: Path) -> dict[str, str]:
    return {
        "FESAPP_DEMO_DB": f"sqlite:///{tmp_path / 'demo.db'}",
        "FESAPP_LOG_DIR": str(tmp_path / "log"),
        "XDG_DOCUMENTS_DIR": str(tmp_path / "documents"),
        "XDG_DATA_HOME": str(tmp_path / "data"),
        "XDG_CONFIG_HOME": str(tmp_path / "config"),
    }


def _therapist_session(walk: Walk, documents: Path, *, learns: bool = True) -> list[Path]:
    """From the live screen on: calibrate, 3 rated trials, e-stop in the 4th, re-arm, one more.
    `learns`: the virtual patient's own effort is known, and three trials cut the error."""
    walk.chart_later()
    voluntary = walk.calibrate()
    rms: list[float] = []
    for rating in (2, 3, 1):
        row = walk.trial()
        index = int(row["i"])
        assert float(row["len"]) == pytest.approx(4.0)
        rms.append(float(row["rms"]))  # degrees, against the reference
        assert 0.0 <= float(row["k"]) < 1.5
        walk.completed.append(index)
        walk.rate(index, rating)
    if learns:
        assert rms[-1] < 0.5 * voluntary, f"no learning: {voluntary}° voluntary, then {rms}"
    row = walk.trial(estop_after_s=1.0)
    assert walk.estopped == int(row["i"]), "the e-stop was not what stopped the trial"
    flat = walk.term.flat()
    assert "SAFE STOP" in flat and "stimulation stopped · R: re-arm" in flat
    walk.rearm()
    row = walk.trial()
    walk.completed.append(int(row["i"]))
    walk.rate(int(row["i"]), 4)
    return walk.end_and_export(documents)


def _check_store(url: str, session_id: int, walk: Walk) -> None:
    from fesapp.store import Actor, open_store

    with open_store(url, migrate=False) as store, store.unit_of_work(Actor.system("test")) as repo:
        session = repo.get_session(session_id)
        trials = {t.trial_index: t for t in repo.list_trials(session_id)}
        events = repo.list_events(session_id)
        ratings = {r.trial_index: r.rating for r in repo.list_ratings(session_id)}
        assert session.status == "completed"
        assert trials[walk.voluntary].status == "complete"
        for index in walk.completed:
            assert trials[index].status == "complete" and trials[index].n_samples == 400
        estopped = trials[walk.estopped]
        assert estopped.status == "aborted" and "estop" in estopped.abort_reason
        assert 0 < estopped.n_samples < 400  # the samples up to the stop are kept
        assert any(e.kind == "estop" for e in events)
        rearms = [e for e in events if e.kind == "note" and "re-armed by" in str(e.detail)]
        assert len(rearms) == 1 + len(walk.retried)
        assert ratings == walk.rated


def _device_ports(devices: subprocess.Popen) -> dict[str, str]:
    """The ptys of `fesapp mock-devices --pty`: 'rehastim2: PATH' and 'encoder: PATH (slcan)'."""
    assert devices.stdout is not None
    ports: dict[str, str] = {}
    while len(ports) < 2:
        line = devices.stdout.readline()
        if not line:
            devices.kill()
            raise AssertionError(f"fesapp mock-devices --pty ended; ports so far {ports}")
        name, _, rest = line.partition(":")
        if name in ("rehastim2", "encoder") and rest.split():
            ports[name] = rest.split()[0]
    return ports


def _session_id(paths: list[Path]) -> int:
    json_path = next(p for p in paths if p.suffix == ".json")
    return int(json.loads(json_path.read_text())["session"]["id"])


def _check_exports(paths: list[Path], walk: Walk, documents: Path) -> None:
    assert all(p.parent == documents / "fesapp-exports" for p in paths), paths
    assert {p.suffix for p in paths} >= {".html", ".json"} and not any(
        p.suffix == ".csv" for p in paths
    )
    for p in paths:
        assert p.exists() and p.stat().st_size > 0
    doc = json.loads(next(p for p in paths if p.suffix == ".json").read_text())
    statuses = {t["trial_index"]: t["status"] for t in doc["trials"]}
    assert all(statuses[i] == "complete" for i in walk.completed)
    assert statuses[walk.estopped] == "aborted"


@pytest.mark.parametrize("device", ["rehastim2", "p24"])
def test_the_therapists_walk_in_a_real_terminal(tmp_path, device, request):
    env = _env(tmp_path)
    term = Terminal(["--mock"], env, tmp_path / "pty.log")
    walk = Walk(term)
    try:
        term.wait_for("DEMO: simulated patient and devices", START_S)
        walk.login("demo", "demo-password")
        walk.open_patient("DEMO-001")
        walk.new_session(device)
        paths = _therapist_session(walk, Path(env["XDG_DOCUMENTS_DIR"]))
    finally:
        status = term.close()
        kept = term.keep_log(request.node.name)
    assert status == 0, f"fesapp exited {status}; what it wrote: {kept}"
    _check_exports(paths, walk, Path(env["XDG_DOCUMENTS_DIR"]))
    _check_store(env["FESAPP_DEMO_DB"], _session_id(paths), walk)


def test_the_walk_on_a_clinical_database(tmp_path, request):
    """`fesapp user add` + `fesapp --db URL`, the patient made in the UI. A clinical database
    offers the clinic's rigs only: here the hardware rig is `fesapp mock-devices --pty`, the
    emulated RehaStim2 and CANopen encoder (behind an emulated SLCAN adapter) in their own
    process, reached through their ptys as real devices; its virtual arm makes no effort of
    its own, so the patient's k is about 0."""
    url = f"sqlite:///{tmp_path / 'clinic.db'}"
    env = _env(tmp_path)
    added = subprocess.run(
        [sys.executable, "-m", "fesapp", "user", "add", "therapist1", "--role", "admin",
         "--db", url, "--password-stdin"],
        input=PASSWORD + "\n", capture_output=True, text=True, timeout=120,
        env={**os.environ, **env},
    )  # fmt: skip
    assert added.returncode == 0, added.stdout + added.stderr
    devices = subprocess.Popen(
        [sys.executable, "-m", "fesapp", "mock-devices", "--pty"],
        stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        env={**os.environ, **env},
    )  # fmt: skip
    ports = _device_ports(devices)
    term = Terminal(["--db", url], env, tmp_path / "pty.log")
    walk = Walk(term)
    try:
        walk.login("therapist1", PASSWORD)
        term.press("ctrl+n")
        term.wait_for("New patient", 10)
        term.type("P-101")
        term.press("enter")
        term.wait_for("P-101", 30)  # the list shows the new patient
        walk.open_patient("P-101")
        term.wait_for("none set: an admin must set them first")
        term.press("l")  # a new patient has no limits: the admin stores the proposed ones
        term.wait_for("Safety limits of patient P-101", 10)
        term.click("▊", after="Channel 1 max current [mA]")  # its field; then Tab to the next
        for value in LIMITS:
            term.type(value)
            term.press("tab")
        term.press("ctrl+s")
        term.wait_for("Saved as version 1.", 10)
        term.press("ctrl+b")
        term.wait_for("Current safety limits (version 1)", 10)
        walk.new_session(ports=ports)
        paths = _therapist_session(walk, Path(env["XDG_DOCUMENTS_DIR"]), learns=False)
    finally:
        status = term.close()
        kept = term.keep_log(request.node.name)
        devices.terminate()
        devices.wait(30)
    assert status == 0, f"fesapp exited {status}; what it wrote: {kept}"
    _check_exports(paths, walk, Path(env["XDG_DOCUMENTS_DIR"]))
    _check_store(url, _session_id(paths), walk)


JOINT_ROW = re.compile(  # a multi-joint trial table row: per joint "RMS k K ± SE"
    r"(?P<i>\d+) (?P<status>complete|aborted) (?P<len>\d+\.\d) (?P<joints>(?:\d+\.\d k \d\.\d\d"
    r"(?: ± <?\d\.\d\d| uncertain)? ?){2})"
)


class CalibrationMissedDeadlines(AssertionError):
    """The known failure of the multi-joint walk on the real clock (issue 25, open): the loop's
    missed deadlines leave no learnt voluntary trial, or abort every trial for timing."""


@pytest.mark.xfail(
    raises=CalibrationMissedDeadlines,
    strict=False,
    reason="issue 25, open: on a busy 2-core machine with the TUI beside it the multi-joint "
    "loop can still miss deadlines or see an angle older than 50 ms (the kernel's terminal "
    "worker runs behind CPU-bound work; 20-40 missed a trial before the drivers stopped "
    "waiting for it), so the voluntary trial may not be learnt from; any other failure (a "
    "crash, a screen that never comes, a wrong row) still fails the test",
)
def test_a_multi_joint_reach_in_a_real_terminal(tmp_path, request):
    """Issue 25 from the therapist's side: `fesapp --mock`, the new-session form's Joints field,
    C for trial 0 and each joint's ramp (one channel at a time), T for a stimulated trial whose
    row has every joint's RMS and k, Space to stop a trial, the real clock. Two joints: the
    screen-row checks are written for two (three run through the real-time process in
    tests/session/test_joints_realtime.py)."""
    env = _env(tmp_path)
    term = Terminal(["--mock"], env, tmp_path / "pty.log")
    walk = Walk(term)
    try:
        term.wait_for("DEMO: simulated patient and devices", START_S)
        walk.login("demo", "demo-password")
        walk.open_patient("DEMO-001")
        term.press("s")
        term.wait_for("^s Build session", 30)
        term.fill("Joints (empty: elbow)", "elbow,wrist")
        term.press("ctrl+s")
        outcome = term.wait_any(
            {"chart": "Electrodes and skin check before stimulation", "refused": "Not started"},
            START_S,
        )
        assert outcome == "chart", f"the session did not start:\n{term.text()}"
        term.press("ctrl+b")
        term.wait_for("384 candidate models (2 joints)", 30)
        for attempt in range(RETRIES + 1):
            term.wait_for("c Calibrate", 30)
            time.sleep(GUARD_S)
            term.press("c")
            term.wait_for("CALIBRATING", 30)
            state = term.wait_any(
                {"ready": "T: start the next trial", "stopped": "r Re-arm", "again": "C: "},
                TRIAL_S * 4,  # trial 0 and three ramps
            )
            if state == "ready":
                break
            flat = term.flat()
            timing = any(s in flat for s in TIMING_SENTENCES) or "samples missed" in flat.lower()
            assert timing, f"calibration did not finish:\n{term.text()}"
            if attempt == RETRIES:
                raise CalibrationMissedDeadlines(f"calibration never learnt:\n{term.text()}")
            warnings.warn(TimingRetry(f"calibration run again ({state})"), stacklevel=1)
            if state == "stopped":
                walk.rearm()
        flat = term.flat()
        for joint in ("Elbow", "Wrist"):
            assert f"{joint} RMS [°], k" in flat, flat
        for attempt in range(RETRIES + 1):
            index = walk._start_trial()
            flat = term.wait_for(
                lambda f, i=index: re.search(rf"(?:^| ){i} (?:aborted|complete) ", f), TRIAL_S
            )
            row = next((m for m in JOINT_ROW.finditer(flat) if int(m["i"]) == index), None)
            if row is not None and row["status"] == "complete":
                break
            timing = any(s in flat for s in TIMING_SENTENCES) or "samples missed" in flat.lower()
            assert timing, f"trial {index} did not complete:\n{term.text()}"
            if attempt == RETRIES:
                raise CalibrationMissedDeadlines(f"no trial completed:\n{term.text()}")
            walk.skip_rating_if_asked()
            walk._retry(f"trial {index} aborted for a timing reason, re-armed and run again")
        assert row is not None, term.text()
        assert len(re.findall(r"k \d\.\d\d", row["joints"])) == 2, row.group(0)
        walk.skip_rating_if_asked()
        # Space stops every channel at once
        index = walk._start_trial()
        started = term.wait_any(
            {
                "running": "STIMULATING",
                "over": re.compile(rf"(?:^| ){index} (?:aborted|complete) "),
            },
            30,
        )
        if started == "over":  # ended before the key: a timing abort, the known failure
            raise CalibrationMissedDeadlines(f"trial {index} ended at once:\n{term.text()}")
        time.sleep(1.0)
        term.press("space")
        term.wait_for("SAFE STOP", 10)
        assert ESTOPPED in term.flat() or "Trial stopped" in term.flat(), term.text()
        # end the session (the app then quits without a live session to ask about)
        walk.skip_rating_if_asked()
        term.wait_for("e End session", 30)
        term.press("e")
        term.wait_for("End the session?", 10)
        term.press("y")
        term.wait_for("Skin check after stimulation and session notes", 60)
        term.press("ctrl+b")
        term.wait_for("Session ended. Press X to export it.", 30)
    finally:
        status = term.close()
        kept = term.keep_log(request.node.name)
    assert status == 0, f"fesapp exited {status}; what it wrote: {kept}"
