"""Every command line of README.md runs as written (issue 21, item 3).

The forms come from the README itself (its `| command | what |` table and ```bash blocks,
parsed by readme_forms.py), so a README change changes what runs here. What this file adds is
only how to run a form: how each placeholder is filled (PLACEHOLDERS), what each subcommand
needs (RUNNERS: a login, the emulated devices of `fesapp mock-devices --pty`, a terminal for
the UI) and the smallest options of the benchmarks. A form with a subcommand or a placeholder
not listed here fails, so a new README line cannot go untested.

Each line runs as `python -m fesapp ...` against temporary databases (the demo database and a
clinical one) and folders; it must give the exit code the README states and no traceback.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from fesapp.cli.bench import EXIT_DEVICE_FAULT
from tests.cli import readme_forms
from tests.cli.clinic import ADMIN, CODE, FAST_HASHER, PASSWORD, THERAPIST, make_clinic

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX"),
]

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
NEW_PASSWORD = "readme-new-pass-42"
SPARE = "P-099"  # archived and restored by `patient archive|restore CODE`
DISABLED = "readme-off"  # a disabled account for `user enable NAME`
EXIT_INTERNAL = 70
TIMING_ABORTS = frozenset({"stimulator-timeout", "sensor-timeout"})  # late, not wrong
# Optional parts a short run must always give: `[--trials N]` (the default is 10 real-time
# trials), a row's `[...]` ("the options above": here `--trials 1`) and `--suite [DIR]`: a
# one-case DIR, as the built-in suite (23 cases in two modes) takes over 3 minutes here.
ALWAYS_GIVEN = frozenset({"--trials", "...", "DIR"})
# The benchmarks at their smallest (their own options, `fesapp bench NAME --help`).
BENCH_SMALL = {
    "control": ["--quick"],
    "realtime": ["--seconds", "1", "--estops", "0"],
    "estop": ["--repeat", "20"],  # its smallest (the p99 needs 20)
    "bank": ["--samples", "256", "--starts", "1", "--repeat", "1"],
    "rig": ["--trials", "1"],
    "joints": ["--trials", "1", "--no-ramp"],
}


# --- the world the commands run in -------------------------------------------------------
@dataclass
class World:
    root: Path
    env: dict[str, str]
    clinic_url: str
    demo_url: str
    files: dict[str, Path] = field(default_factory=dict)
    sessions: dict[str, int] = field(default_factory=dict)  # "demo" / "clinic" -> a session id
    devices: dict[str, tuple[subprocess.Popen, str, str]] = field(default_factory=dict)
    counter: int = 0
    ran: set[tuple[str, ...]] = field(default_factory=set)  # lines run already, as written

    def fresh(self, stem: str) -> Path:
        self.counter += 1
        return self.root / "out" / f"{stem}-{self.counter}"

    def rig(self, name: str = "readme-bench", *, system: bool = False) -> str:
        """A saved rig of `fesapp mock-devices --pty`'s RehaStim2 (saved once)."""
        key = ("rig", name, system)
        if key not in self.ran:
            port = self.device("rehastim2")[0]
            argv = ["rig", "add", name, "--stimulator", port, "--replace"]
            code, out = run(self, argv + (["--system"] if system else []))
            assert code == 0, out
            self.ran.add(key)
        return name

    def device(self, kind: str) -> tuple[str, str]:
        """(stimulator pty, encoder pty) of a running `fesapp mock-devices --pty --device`."""
        if kind not in self.devices:
            proc = subprocess.Popen(
                [sys.executable, "-m", "fesapp", "mock-devices", "--pty", "--device", kind],
                env=self.env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            stim = proc.stdout.readline()  # type: ignore[union-attr]
            enc = proc.stdout.readline()  # type: ignore[union-attr]
            assert stim.startswith(f"{kind}: ") and enc.startswith("encoder: "), (stim, enc)
            self.devices[kind] = (proc, stim.split(": ", 1)[1].strip(), enc.split()[1])
        _, stim_path, enc_path = self.devices[kind]
        return stim_path, enc_path


def run(world: World, argv: list[str], timeout: float = 240, stdin: str = "", split: bool = False):
    """(exit code, stdout + stderr), or (exit code, stdout, stderr) with `split`."""
    proc = subprocess.run(
        [sys.executable, "-m", "fesapp", *argv],
        env=world.env,
        input=stdin,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=world.root,
    )
    if split:
        return proc.returncode, proc.stdout, proc.stderr
    return proc.returncode, proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> World:
    root = tmp_path_factory.mktemp("readme")
    (root / "out").mkdir()
    clinic_url = make_clinic(root / "clinic.db")
    from fesapp.store import open_store

    with open_store(clinic_url, hasher=FAST_HASHER) as store:
        admin = store.authenticate(ADMIN, PASSWORD)
        with store.unit_of_work(admin) as repo:
            repo.create_patient(SPARE)
            repo.create_therapist(DISABLED, PASSWORD, "therapist")
    env = {k: v for k, v in os.environ.items() if not k.startswith("FESAPP_") and k != "PYTHONPATH"}
    env |= {
        "PYTHONPATH": str(ROOT),  # this worktree's fesapp, whatever is pip-installed
        "FESAPP_DB": clinic_url,
        "FESAPP_DEMO_DB": f"sqlite:///{root / 'demo.db'}",
        "FESAPP_LOG_DIR": str(root / "logs"),
        "FESAPP_USER": ADMIN,
        "FESAPP_PASSWORD": PASSWORD,
        "MPLBACKEND": "Agg",
        # saved rigs: the user's and the system-wide file (platformdirs reads both variables)
        "XDG_CONFIG_HOME": str(root / "config"),
        "XDG_CONFIG_DIRS": str(root / "site-config"),
        "TERM": "xterm-256color",
    }
    w = World(root, env, clinic_url, env["FESAPP_DEMO_DB"])
    paper = json.loads((ROOT / "fesapp/scenarios/suite/paper.json").read_text())
    small_grid = {"zeta": [0.7, 1.3], "omega": [5, 8], "k": [0.3, 0.5], "T": [260, 300]}
    w.files["grid"] = root / "grid.json"
    w.files["grid"].write_text(json.dumps(small_grid))
    w.files["scenario"] = root / "scenario.json"
    w.files["scenario"].write_text(json.dumps(paper | {"trials": 3, "grid": small_grid}))
    suite = root / "suite"
    suite.mkdir()
    shutil.copy(w.files["scenario"], suite / "small.json")
    w.files["suite"] = suite
    code, out = run(w, ["user", "disable", DISABLED])
    assert code == 0, out
    # A session in each database, for SESSION_ID (both at once: two separate databases).
    setups = {"demo": [], "clinic": ["--db", clinic_url, "--patient", CODE]}
    with ThreadPoolExecutor(2) as pool:
        session = ["session", "--mock", "--trials", "1"]
        done = pool.map(lambda extra: run(w, [*session, *extra]), setups.values())
        for db, (code, out) in zip(setups, done, strict=True):
            assert code == 0, out
            w.sessions[db] = int(re.search(r"^session (\d+):", out, re.M).group(1))
    yield w
    for proc, _, _ in w.devices.values():
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


# --- how to fill a placeholder -----------------------------------------------------------
Filler = Callable[[World, list[str], str], "list[str] | str"]


def _db_of(line: list[str]) -> str:
    """Which database a line works on: the clinical one unless it asks for the demo one."""
    return "clinic" if "--db" in line or "--mock" not in line else "demo"


def _by_flag(table: dict[str, str | Callable[[World], str]]) -> Filler:
    def fill(world: World, line: list[str], prev: str) -> str:
        value = table.get(prev, table.get(""))
        if value is None:
            raise LookupError(f"no value for the placeholder after {prev!r}")
        return value(world) if callable(value) else value

    return fill


def _code(world: World, line: list[str], prev: str) -> str:
    if prev in ("archive", "restore"):
        return SPARE
    return CODE if _db_of(line) == "clinic" else "DEMO-001"


def _name(world: World, line: list[str], prev: str) -> str:
    if line[1] == "rig":
        return _rig_name(world, line, prev)
    if prev == "--rig":
        return world.rig()
    if prev == "add":
        world.counter += 1
        return f"readme{world.counter}"
    return {"passwd": THERAPIST, "disable": THERAPIST, "enable": DISABLED}[prev]


def _rig_name(world: World, line: list[str], prev: str) -> str:
    """`rig add NAME`: a new name; `remove NAME`: a rig saved for it; others: the bench rig."""
    if prev == "--can-interface":
        return "slcan"
    if prev == "add":
        world.counter += 1
        return f"readme-rig{world.counter}"
    if prev == "remove":
        return world.rig(f"readme-gone{world.counter}", system="--system" in line)
    return world.rig()


def _device_of(line: list[str]) -> str:
    return line[line.index("--device") + 1] if "--device" in line else "rehastim2"


def _others(world: World, line: list[str], prev: str) -> list[str]:
    if prev == "--fault":
        return ["estop@1:1.5"]
    if line[1] == "session":  # `[...]` of a session row: the options above, kept short
        return [] if "--trials" in line else ["--trials", "1"]
    raise LookupError("`...` here means nothing this test can run")


PLACEHOLDERS: dict[str, Filler] = {
    "URL": lambda w, line, prev: w.clinic_url,
    "N": _by_flag({"--trials": "1", "--max-candidates": "20000", "--load": "1", "--node-id": "1"}),
    "Q": lambda w, line, prev: "10",
    "D": lambda w, line, prev: "2",
    "LAMBDA": lambda w, line, prev: "0.95",
    "O1,O2": lambda w, line, prev: "0.01,0",
    "FILE": _by_flag(
        {
            "--grid": lambda w: str(w.files["grid"]),
            "--json": lambda w: str(w.fresh("out.json")),
            "--record": lambda w: str(w.fresh("record.json")),
        }
    ),
    "DIR": _by_flag(
        {
            "--plot": lambda w: str(w.fresh("plots")),
            "--out": lambda w: str(w.fresh("export")),
            "--suite": lambda w: str(w.files["suite"]),
        }
    ),
    "FILE.json": lambda w, line, prev: str(w.files["scenario"]),
    "GRID.json": lambda w, line, prev: str(w.files["grid"]),
    "CODE": _code,
    "SESSION_ID": lambda w, line, prev: str(w.sessions[_db_of(line)]),
    "KIND@TRIAL:SECONDS": lambda w, line, prev: "estop@1:1.5",
    "...": _others,
    "MS": lambda w, line, prev: "50",
    "CH": lambda w, line, prev: w.device(_device_of(line))[1],
    "PORT": lambda w, line, prev: w.device(_device_of(line))[0],
    "PATH": lambda w, line, prev: w.device(_device_of(line))[1],
    "FIELD=VALUE": lambda w, line, prev: "max_session_s=3000",
    "0-10": lambda w, line, prev: "8",
    "NAME": _name,
    "A:B": _by_flag({"--zeta": "0.7:1.3", "--omega": "5:8", "--k": "0.3:0.5", "--T": "260:300"}),
    "R": lambda w, line, prev: "0.5",
    "S": lambda w, line, prev: "1",
    "SEGMENTS": lambda w, line, prev: "upper_arm,forearm,hand",  # `mock-devices --imu`
    "J1,J2": lambda w, line, prev: "elbow,wrist",  # `--joints J1,J2[,J3]`: two joints
    ",J3": lambda w, line, prev: [],  # the optional third joint: none
    # `--channels C1,C2[,C3]`: one channel per joint of the line's --joints (the demo patient's
    # shoulder 2, elbow 1, wrist 3, in a joint order of shoulder, elbow, wrist)
    "C1,C2": lambda w, line, prev: ",".join("213"[: _joint_count(line)]),
    ",C3": lambda w, line, prev: [],  # in C1,C2's value already
}


def _joint_count(line: list[str]) -> int:
    joints = line[line.index("--joints") + 1].split("|")[0]
    return len(joints.split(","))


def is_placeholder(word: str) -> bool:
    return not word.startswith("-") and (word in PLACEHOLDERS or word != word.lower())


def fill(world: World, line: list[str]) -> list[str]:
    """The line with every placeholder filled (LookupError for one this test cannot fill)."""
    out: list[str] = []
    for word in line:
        if not is_placeholder(word):
            out.append(word)
            continue
        if word not in PLACEHOLDERS:
            raise LookupError(f"unknown placeholder {word!r}")
        value = PLACEHOLDERS[word](world, line, out[-1] if out else "")
        out += value if isinstance(value, list) else [value]
    return out


# --- how to run a command line -----------------------------------------------------------
def check_plain(world: World, argv: list[str], form: str) -> None:
    code, out = run(world, argv, stdin=NEW_PASSWORD + "\n")
    assert_clean(code, out, argv)
    assert code == 0, f"{argv}: exit {code}\n{out[-2000:]}"


def check_session(world: World, argv: list[str], form: str) -> None:
    # The README: exit 0 if every trial completed, 3 if any trial or ramp was aborted (by the
    # injected fault here; on the real clock of a loaded machine also by a late answer or a
    # stale angle, which the supervisor must stop: exit 3 then, said so, and still no crash).
    code, out = run(world, argv)
    assert_clean(code, out, argv)
    expected = 3 if "--fault" in argv else 0
    realtime = "--realtime" in argv or "--stimulator" in argv or "--rig" in argv
    kinds = set(re.findall(r"ABORTED\s+([a-z-]+)\b", out))
    if code == 3 and expected == 0 and realtime and kinds and kinds <= TIMING_ABORTS:
        warnings.warn(f"{argv}: aborted for timing under load ({sorted(kinds)})", stacklevel=1)
        return
    assert code == expected, f"{argv}: exit {code}, README says {expected}\n{out[-2000:]}"


def check_bench(world: World, argv: list[str], form: str) -> None:
    name = argv[1]
    small = [o for o in BENCH_SMALL[name] if o not in argv[2:]]
    if "--seconds" in argv:
        small = [o for o in small if o not in ("--seconds", "1")]
    code, out, err = run(world, [*argv, *small], timeout=300, split=True)
    for _ in range(2):  # CI: INIT_CHANNEL_LIST_MODE late twice in a row once
        if code != EXIT_DEVICE_FAULT:  # e.g. an answer late while the devices start under load
            break
        warnings.warn(f"{argv}: devices late under load, run again: {err.strip()}", stacklevel=1)
        code, out, err = run(world, [*argv, *small], timeout=300, split=True)
    assert_clean(code, out + err, argv)
    assert code == 0, f"{argv}: exit {code}\n{(out + err)[-2000:]}"
    assert isinstance(json.loads(out), dict), out[:500]  # "JSON on stdout"


def check_mock_devices(world: World, argv: list[str], form: str) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "fesapp", *argv],
        env=world.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        kind = _device_of(argv)
        expected = _joint_devices(argv) if "--joints" in argv else _arm_devices(argv)
        lines = [proc.stdout.readline() for _ in range(1 + len(expected))]  # type: ignore[union-attr]
        assert lines[0].startswith(f"{kind}: /dev/"), lines
        for line, pattern in zip(lines[1:], expected, strict=True):
            assert re.fullmatch(pattern + r"\n", line), (pattern, lines)
        proc.send_signal(signal.SIGINT)  # Ctrl-C stops it
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert_clean(proc.returncode, out + err, argv)
    assert proc.returncode == 0, err
    if "--record" in argv:  # written at exit
        record = json.loads(Path(argv[argv.index("--record") + 1]).read_text())
        assert record["device"] == kind, record.keys()


# The segments an IMU joint links, in the order `mock-devices --joints` lists them (docs/imu.md).
IMU_JOINT_SEGMENTS = {
    "shoulder": ("trunk", "upper_arm"),
    "elbow": ("upper_arm", "forearm"),
    "wrist": ("forearm", "hand"),
}
SEGMENT_ORDER = ("trunk", "upper_arm", "forearm", "hand")


def _arm_devices(argv: list[str]) -> list[str]:
    """The lines after the stimulator's of `mock-devices --pty [--imu SEGMENTS]`: the encoder,
    then `imu SEGMENT: PATH` per segment given."""
    segments = argv[argv.index("--imu") + 1].split(",") if "--imu" in argv else []
    return [r"encoder: /dev/\S+ \(slcan\)"] + [rf"imu {s}: /dev/\S+" for s in segments]


def _joint_devices(argv: list[str]) -> list[str]:
    """The lines after the stimulator's of `mock-devices --pty --joints J1[:SENSOR],...`: each
    encoder joint's encoder on node j, then each segment an IMU joint links, once."""
    joints = [part.partition(":") for part in argv[argv.index("--joints") + 1].split(",")]
    encoders = [
        rf"encoder {name}: /dev/\S+ \(slcan, node {node}\)"
        for node, (name, _, sensor) in enumerate(joints, start=1)
        if sensor in ("", "encoder")
    ]
    linked = {s for name, _, sensor in joints if sensor == "imu" for s in IMU_JOINT_SEGMENTS[name]}
    return encoders + [rf"imu {s}: /dev/\S+" for s in SEGMENT_ORDER if s in linked]


def check_tui(world: World, argv: list[str], form: str) -> None:
    """On a pseudo-terminal: the login screen, then Ctrl+Q quits cleanly."""
    import pexpect
    import pyte

    screen = pyte.Screen(120, 40)
    stream = pyte.Stream(screen)
    child = pexpect.spawn(
        sys.executable,
        ["-m", "fesapp", *argv],
        env=world.env,
        cwd=str(world.root),
        dimensions=(40, 120),
        encoding="utf-8",
        codec_errors="replace",
    )
    want = ["User name", "Password"] + (["DEMO", "demo-password"] if "--mock" in argv else [])
    text = ""
    try:
        deadline = time.monotonic() + 90
        while not all(w in text for w in want):
            assert time.monotonic() < deadline, f"{argv}: no login screen\n{text}"
            try:
                stream.feed(child.read_nonblocking(65536, timeout=0.5))
            except pexpect.TIMEOUT:
                continue
            except pexpect.EOF:
                raise AssertionError(f"{argv}: ended before the login screen\n{text}") from None
            text = "\n".join(screen.display)
        child.sendcontrol("q")
        deadline = time.monotonic() + 30
        while child.isalive() and time.monotonic() < deadline:
            with contextlib.suppress(pexpect.TIMEOUT, pexpect.EOF):
                stream.feed(child.read_nonblocking(65536, timeout=0.5))
        assert not child.isalive(), f"{argv}: Ctrl+Q did not quit\n" + "\n".join(screen.display)
    finally:
        child.close(force=True)
    assert child.exitstatus == 0, f"{argv}: exit {child.exitstatus} {child.signalstatus}"
    assert "Traceback" not in text


def assert_clean(code: int, out: str, argv: list[str]) -> None:
    assert code != EXIT_INTERNAL and "Traceback" not in out, f"{argv}: crashed\n{out[-3000:]}"


# Every subcommand the README may name, and how its lines run. None: `fesapp` alone (the UI).
RUNNERS: dict[str | None, Callable[[World, list[str], str], None]] = {
    None: check_tui,
    "tui": check_tui,
    "simulate": check_plain,
    "session": check_session,
    "export": check_plain,  # needs a login: FESAPP_USER/FESAPP_PASSWORD (the demo one with --mock)
    "report": check_plain,
    "bank": check_plain,
    "db": check_plain,
    "user": check_plain,  # an admin's login; new passwords on stdin
    "patient": check_plain,
    "mock-devices": check_mock_devices,
    "rig": check_plain,
    "bench": check_bench,
}
# Lines that neither change what another line reads nor need the real clock to pass (`patient
# archive` and `restore`, `user disable` and `enable` go in order; real-time sessions alone:
# under load they abort. A benchmark's figures are not judged here, only that it runs).
INDEPENDENT = frozenset({"simulate", "export", "report", "bank", "bench"})
CODE_BLOCK_TOOLS = ("pip install ", "pytest")  # set-up lines of the ```bash block, not run


# --- the README's forms --------------------------------------------------------------------
def subcommand(text: str) -> str | None:
    """`fesapp SUB ...` -> SUB; None for `fesapp`, `fesapp --mock`, `fesapp [--db URL]`."""
    toks = [t for t, _ in readme_forms.tokens(text)]
    return toks[1] if len(toks) > 1 and toks[1] not in "[|]" and toks[1][0] != "-" else None


@functools.cache
def _parser():  # -> argparse.ArgumentParser; imports every subcommand's module once
    from fesapp.cli import build_parser

    return build_parser()


@functools.cache
def subcommand_names(sub: str | None) -> frozenset[str]:
    """The names one level below `fesapp SUB` (its subparsers or its first choices)."""
    import argparse

    def first_level(parser: argparse.ArgumentParser) -> set[str]:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                return set(action.choices)
            if action.option_strings == [] and action.choices:
                return {str(c) for c in action.choices}
        return set()

    if sub is None:
        return frozenset()
    for action in _parser()._actions:
        if isinstance(action, argparse._SubParsersAction) and sub in action.choices:
            return frozenset(first_level(action.choices[sub]))
    return frozenset()


def all_forms() -> list[readme_forms.Form]:
    text = README.read_text(encoding="utf-8")
    forms = readme_forms.command_tables(text)
    for line in readme_forms.bash_blocks(text):
        for part in (p.strip() for p in line.split("&&")):
            if not part.startswith(CODE_BLOCK_TOOLS):
                forms.append(readme_forms.Form(part, "```bash block"))
    return forms


@functools.cache
def lines_of(form: readme_forms.Form) -> list[list[str]]:
    words = form.text.split()
    assert words[0] == "fesapp", f"{form.where}: `{form.text}` is not a fesapp command"
    tree = readme_forms.parse(form.text, subcommand_names(subcommand(form.text)))
    return readme_forms.expand(tree, always=ALWAYS_GIVEN)


FORMS = all_forms()


def _once(forms: list[readme_forms.Form]) -> list[readme_forms.Form]:
    """Each command once: `fesapp --mock` is in the table and in the ```bash block."""
    seen: set[str] = set()
    return [f for f in forms if not (f.text in seen or seen.add(f.text))]


RUN_FORMS = _once([f for f in FORMS if not f.reference])


def test_the_readme_has_its_forms_and_setup_lines() -> None:
    text = README.read_text(encoding="utf-8")
    block = readme_forms.bash_blocks(text)
    parts = [p.strip() for line in block for p in line.split("&&")]
    assert "pip install -e ." in parts and "pip install -e '.[test]'" in parts
    assert "pytest -n 2 --dist loadgroup" in parts  # the whole suite, on two workers
    assert "fesapp --mock" in parts
    assert len(RUN_FORMS) >= 20  # the command table was found and read


@pytest.mark.parametrize("form", [f for f in FORMS if f.reference], ids=lambda f: f.text)
def test_a_command_named_in_an_explanation_is_a_form_of_the_table(form) -> None:
    """`fesapp mock-devices --pty`, `fesapp patient limits`: a command the table runs."""
    runnable = [line for f in RUN_FORMS for line in lines_of(f)]
    for line in lines_of(form):
        words = [w for w in line if not w.startswith("-") and not is_placeholder(w)]
        assert any(
            [w for w in r if not w.startswith("-") and not is_placeholder(w)][: len(words)] == words
            for r in runnable
        ), f"{form.where}: `{form.text}` names no command of the table"


@pytest.mark.parametrize("form", RUN_FORMS, ids=lambda f: f.text[:60])
def test_every_readme_form_runs_as_written(world, form) -> None:
    lines = lines_of(form)
    sub = subcommand(form.text)
    assert sub in RUNNERS, f"{form.where}: `{form.text}`: no runner for subcommand {sub!r}"
    argvs = []
    for line in lines:
        if tuple(line) in world.ran:  # `fesapp bench estop`: in the bench row and its text
            continue
        world.ran.add(tuple(line))
        try:
            argvs.append(fill(world, line)[1:])
        except LookupError as exc:
            pytest.fail(f"{form.where}: `{' '.join(line)}`: {exc}")
    if sub in INDEPENDENT:  # two at a time: the machine has two cores
        with ThreadPoolExecutor(2) as pool:
            for done in [pool.submit(RUNNERS[sub], world, argv, form.text) for argv in argvs]:
                done.result()
    else:
        for argv in argvs:
            RUNNERS[sub](world, argv, form.text)
