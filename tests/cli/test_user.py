"""`fesapp user add|passwd|disable|enable|list`, passwords from stdin or a prompt."""

from __future__ import annotations

import io

import pytest

import fesapp.cli
from fesapp.store import AccountDisabled, Actor, WrongPassword, open_store

PASSWORD = "correct horse battery"


@pytest.fixture(autouse=True)
def only_store_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fesapp.cli, "SUBCOMMANDS", ("db", "user"))


@pytest.fixture
def url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'users.db'}"


def run(monkeypatch: pytest.MonkeyPatch, stdin: str, *argv: str) -> int:
    monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    return fesapp.cli.main(list(argv))


def test_add_passwd_disable_via_stdin(monkeypatch, url, capsys) -> None:
    assert (
        run(monkeypatch, PASSWORD + "\n", "user", "add", "ann", "--role", "admin", "--db", url) == 0
    )
    assert "created admin ann" in capsys.readouterr().out
    with open_store(url) as store:
        assert store.authenticate("ann", PASSWORD).role == "admin"
    new = "a completely new secret"
    assert (
        run(monkeypatch, new + "\n", "user", "passwd", "ann", "--password-stdin", "--db", url) == 0
    )
    with open_store(url) as store:
        with pytest.raises(WrongPassword):
            store.authenticate("ann", PASSWORD)
        store.authenticate("ann", new)
    assert run(monkeypatch, "", "user", "disable", "ann", "--db", url) == 0
    with open_store(url) as store, pytest.raises(AccountDisabled):
        store.authenticate("ann", new)
    assert run(monkeypatch, "", "user", "list", "--db", url) == 0
    listing = capsys.readouterr().out
    assert "ann" in listing and "disabled" in listing
    assert PASSWORD not in listing and new not in listing
    assert run(monkeypatch, "", "user", "enable", "ann", "--db", url) == 0
    with open_store(url) as store:
        store.authenticate("ann", new)
        with store.unit_of_work(Actor.system("test")) as repo:
            actors = {a.actor for a in repo.audit_entries("therapist")}
    assert all(a.startswith("system:cli:") for a in actors - {"system:login"})


def test_password_never_printed(monkeypatch, url, capsys) -> None:
    run(monkeypatch, PASSWORD + "\n", "user", "add", "ann", "--role", "therapist", "--db", url)
    run(monkeypatch, PASSWORD + "\n", "user", "add", "ann", "--role", "therapist", "--db", url)
    out = capsys.readouterr()
    assert PASSWORD not in out.out + out.err
    assert "already exists" in out.err


def test_short_password_is_refused_with_the_rule(monkeypatch, url, capsys) -> None:
    assert (
        run(monkeypatch, "short\n", "user", "add", "ann", "--role", "therapist", "--db", url) == 2
    )
    assert "at least 10 characters" in capsys.readouterr().err
    assert run(monkeypatch, "", "user", "add", "ann", "--role", "therapist", "--db", url) == 2
    assert "no password on stdin" in capsys.readouterr().err


def test_prompt_needs_matching_confirmation(monkeypatch, url, capsys) -> None:
    answers = iter([PASSWORD, PASSWORD + "x"])
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    monkeypatch.setattr("getpass.getpass", lambda prompt="": next(answers))
    assert fesapp.cli.main(["user", "add", "ann", "--role", "therapist", "--db", url]) == 2
    assert "do not match" in capsys.readouterr().err
    answers = iter([PASSWORD, PASSWORD])
    assert fesapp.cli.main(["user", "add", "ann", "--role", "therapist", "--db", url]) == 0
    with open_store(url) as store:
        store.authenticate("ann", PASSWORD)


def test_unknown_user_and_bad_role(monkeypatch, url, capsys) -> None:
    assert run(monkeypatch, "", "user", "disable", "nobody", "--db", url) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run(monkeypatch, PASSWORD, "user", "add", "ann", "--role", "root", "--db", url)
