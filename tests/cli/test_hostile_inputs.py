"""Hostile command lines (issue 12, "clear errors instead of tracebacks").

Property: for every generated bad input to the commands that touch a database (`db`, `user`,
`export`, `session --mock`, the UI), the command exits non-zero with a message and no
traceback, and no existing database file changes (hashed before and after, -wal/-shm
included), nor does a missing one appear. Run in-process through `fesapp.cli.main` (fast;
an exception escaping it fails the test), with a sample through a real subprocess.

Wrong logins are left out on purpose: a failed login is recorded (failed_logins, lockout),
which is a change by design (tests/cli/test_user.py covers it).
"""

from __future__ import annotations

import hashlib
import io
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fesapp.cli
from fesapp.demo import open_demo_store
from fesapp.store import Actor, open_store
from tests.store.factories import example_limits

ADMIN_PASSWORD = "root has a long secret"
# Examples that log in hash a password (Argon2id, the real cost): fewer of them.
LOGIN_SETTINGS = settings(
    max_examples=8,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
SETTINGS = settings(
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


class World:
    """The files every example runs against; `snapshot` hashes them all."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.clinical = root / "clinic.db"
        self.demo = root / "demo.db"
        self.foreign = root / "foreign.sqlite"
        self.text = root / "notes.txt"
        self.folder = root / "folder.db"
        self.missing = root / "missing" / "never.db"

    def build(self) -> World:
        url = f"sqlite:///{self.clinical}"
        with open_store(url) as store, store.unit_of_work(Actor.system("test")) as repo:
            repo.create_therapist("root", ADMIN_PASSWORD, "admin")
            repo.create_therapist("tess", ADMIN_PASSWORD + "!", "therapist")
            repo.set_limits(repo.create_patient("P-017").id, example_limits())
        open_demo_store(f"sqlite:///{self.demo}")[0].close()
        conn = sqlite3.connect(self.foreign)
        conn.execute("CREATE TABLE notes (id INTEGER PRIMARY KEY, text TEXT)")
        conn.commit()
        conn.close()
        self.text.write_text("not a database\n")
        self.folder.mkdir()
        return self

    def snapshot(self) -> dict[str, str | None]:
        files = {}
        for path in sorted(self.root.rglob("*")):
            if path.is_file():
                files[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
        return files

    def bad_urls(self) -> list[str]:
        return [
            f"sqlite:///{self.foreign}",
            f"sqlite:///{self.text}",
            f"sqlite:///{self.folder}",
            f"sqlite:///{self.root / ('x' * 300)}",
            "sqlite://",
            "sqlite:///:memory:",
            "",
            " ",
            "mysql://user@host/db",
            "not a url",
            "://",
            "sqlite:///file:x?mode=memory&uri=true",
        ]


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> World:
    return World(tmp_path_factory.mktemp("hostile")).build()


# Text that is no database URL of ours: never starts like one, so it is always an error.
junk_url = st.text(min_size=0, max_size=40).filter(
    lambda s: not s.strip().lower().startswith(("sqlite", "postgres"))
)


def _run(monkeypatch, argv: list[str], stdin: str = "") -> tuple[int, str]:
    monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    err = io.StringIO()
    monkeypatch.setattr("sys.stderr", err)
    monkeypatch.setattr("sys.stdout", io.StringIO())
    try:
        code = fesapp.cli.main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def _check(world: World, monkeypatch, argv: list[str], stdin: str = "") -> None:
    before = world.snapshot()
    code, err = _run(monkeypatch, argv, stdin)
    assert code != 0, (argv, err)
    assert "Traceback" not in err, (argv, err)
    assert err.strip(), f"no message for {argv}"
    assert world.snapshot() == before, argv
    assert not world.missing.exists() and not world.missing.parent.exists()


COMMANDS_WITH_DB = [
    ["db", "check"],
    ["db", "upgrade"],
    ["user", "list"],
    ["user", "add", "ann", "--role", "admin"],
    ["user", "passwd", "root"],
    ["user", "disable", "tess"],
    ["export", "1", "--format", "json", "--out", "{out}"],
    ["session", "--mock", "--trials", "1", "--no-ramp"],
    ["tui"],
]


@SETTINGS
@given(command=st.sampled_from(COMMANDS_WITH_DB), choice=st.integers(0, 11), junk=junk_url)
def test_any_bad_db_is_one_line_and_changes_nothing(world, monkeypatch, command, choice, junk):
    monkeypatch.setenv("FESAPP_USER", "root")
    monkeypatch.setenv("FESAPP_PASSWORD", ADMIN_PASSWORD)
    urls = [*world.bad_urls(), junk]
    url = urls[choice] if choice < len(urls) - 1 else junk
    argv = [a.replace("{out}", str(world.root / "out")) for a in command]
    _check(world, monkeypatch, [*argv, "--db", url], "a fine long password\n")
    assert not (world.root / "out").exists()


@SETTINGS
@given(
    command=st.sampled_from(
        [
            ["db", "check"],
            ["user", "list"],
            ["user", "passwd", "x"],
            ["export", "1", "--format", "csv", "--out", "o"],
        ]
    )
)
def test_read_commands_create_no_database(world, monkeypatch, command) -> None:
    _check(world, monkeypatch, [*command, "--db", f"sqlite:///{world.missing}"], "pw\n")


weak_passwords = st.one_of(
    st.text(alphabet=" \t\u200b\u00a0\ufeff\u2060\u3000", min_size=0, max_size=20),
    st.text(min_size=0, max_size=9),
    st.builds(lambda c, n: c * n, st.characters(codec="utf-8"), st.integers(10, 30)),
)


@LOGIN_SETTINGS
@given(password=weak_passwords, role=st.sampled_from(["admin", "therapist"]))
def test_weak_passwords_are_refused_and_change_nothing(world, monkeypatch, password, role):
    monkeypatch.setenv("FESAPP_USER", "root")
    monkeypatch.setenv("FESAPP_PASSWORD", ADMIN_PASSWORD)
    url = f"sqlite:///{world.clinical}"
    password = password.replace("\n", "").replace("\r", "")
    _check(
        world, monkeypatch, ["user", "add", "newbie", "--role", role, "--db", url], password + "\n"
    )
    _check(world, monkeypatch, ["user", "passwd", "tess", "--db", url], password + "\n")


bad_names = st.one_of(
    st.text(min_size=0, max_size=70).filter(lambda s: s.strip() not in ("root", "tess")),
)


@LOGIN_SETTINGS
@given(name=bad_names, action=st.sampled_from(["disable", "enable", "passwd"]))
def test_unknown_or_bad_account_names(world, monkeypatch, name, action) -> None:
    monkeypatch.setenv("FESAPP_USER", "root")
    monkeypatch.setenv("FESAPP_PASSWORD", ADMIN_PASSWORD)
    url = f"sqlite:///{world.clinical}"
    _check(world, monkeypatch, ["user", action, name, "--db", url], "another fine password\n")


session_ids = st.one_of(
    st.text(max_size=25),
    st.integers(-(10**30), 0).map(str),
    st.integers(2, 10**30).map(str),  # no session 2 or above exists
    st.sampled_from(["1e3", "0x1", "1.0", " 1_0 ", "NaN", "inf", "-0", "٣"]),
)


@SETTINGS
@given(session_id=session_ids, fmt=st.sampled_from(["html", "pdf", "csv", "json", "xml", ""]))
def test_export_of_no_such_session(world, monkeypatch, session_id, fmt) -> None:
    out = world.root / "exports"
    url = f"sqlite:///{world.clinical}"
    argv = ["export", session_id, "--format", fmt, "--out", str(out), "--db", url]
    _check(world, monkeypatch, argv)
    assert not out.exists()


@SETTINGS
@given(
    trials=st.one_of(st.integers(-(10**25), 0), st.integers(1001, 10**25)).map(str)
    | st.sampled_from(["", "x", "1.5", "nan", "1e9"]),
)
def test_session_trials_out_of_range(world, monkeypatch, trials) -> None:
    argv = ["session", "--mock", "--trials", trials, "--db", f"sqlite:///{world.demo}"]
    _check(world, monkeypatch, argv)


@SETTINGS
@given(
    dwell=st.one_of(st.integers(-(10**25), 0), st.integers(1001, 10**25)).map(str)
    | st.sampled_from(["", "x", "1.5", "nan", "AUTO "])
)
def test_session_dwell_out_of_range(world, monkeypatch, dwell) -> None:
    argv = [
        "session",
        "--mock",
        "--trials",
        "1",
        "--dwell",
        dwell,
        "--db",
        f"sqlite:///{world.demo}",
    ]
    _check(world, monkeypatch, argv)


@SETTINGS
@given(patient=st.text(max_size=40).filter(lambda s: s != "DEMO-001"), demo=st.booleans())
def test_session_patient_that_is_not_there(world, monkeypatch, patient, demo) -> None:
    monkeypatch.delenv("FESAPP_USER", raising=False)
    monkeypatch.delenv("FESAPP_PASSWORD", raising=False)
    db = world.demo if demo else world.clinical
    argv = ["session", "--mock", "--trials", "1", "--patient", patient, "--db", f"sqlite:///{db}"]
    _check(world, monkeypatch, argv)


SUBPROCESS_SAMPLE = [
    ["db", "check", "--db", "sqlite:///{foreign}"],
    ["db", "upgrade", "--db", "sqlite:///{text}"],
    ["session", "--mock", "--trials", "1", "--db", ""],
    ["session", "--mock", "--trials", "1", "--db", "sqlite:///{clinical}"],
    ["user", "add", "eve", "--role", "admin", "--db", "sqlite:///{clinical}"],
    ["export", "99999999999999999999", "--format", "json", "--out", "o", "--db", "sqlite://"],
    ["--db", "sqlite:///{foreign}"],
]


@pytest.mark.parametrize("argv", SUBPROCESS_SAMPLE, ids=lambda a: " ".join(a)[:40])
def test_a_sample_through_a_real_process(world, argv) -> None:
    argv = [
        a.format(**{k: getattr(world, k) for k in ("foreign", "text", "clinical")}) for a in argv
    ]
    env = {k: v for k, v in os.environ.items() if not k.startswith("FESAPP_")}
    env["PYTHONPATH"] = str(Path(fesapp.__file__).resolve().parents[1])  # this checkout
    env["FESAPP_DEMO_DB"] = f"sqlite:///{world.root / 'demo-of-subprocess.db'}"
    before = world.snapshot()
    proc = subprocess.run(
        [sys.executable, "-m", "fesapp", *argv],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        env=env,
        timeout=120,
        cwd=world.root,
    )
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()  # argparse may print its usage lines first
    assert lines and lines[-1].startswith("fesapp") and "error:" in lines[-1], proc.stderr
    assert not [line for line in lines if "error" in line][1:], proc.stderr
    assert world.snapshot() == before
