"""`fesapp user add|passwd|disable|enable|list`, passwords from stdin or a prompt."""

from __future__ import annotations

import io

import pytest

import fesapp.cli
from fesapp.store import AccountDisabled, Actor, WrongPassword, open_store

PASSWORD = "correct horse battery"
ROOT_PASSWORD = "root has a long secret"


@pytest.fixture(autouse=True)
def only_store_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fesapp.cli, "SUBCOMMANDS", ("db", "user"))


@pytest.fixture
def url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'users.db'}"


def run(monkeypatch: pytest.MonkeyPatch, stdin: str, *argv: str) -> int:
    monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    return fesapp.cli.main(list(argv))


def bootstrap(monkeypatch, url: str) -> None:
    """The first admin `root` of an empty database (no login needed), then log in as root."""
    assert (
        run(
            monkeypatch, ROOT_PASSWORD + "\n", "user", "add", "root", "--role", "admin", "--db", url
        )
        == 0
    )
    monkeypatch.setenv("FESAPP_USER", "root")
    monkeypatch.setenv("FESAPP_PASSWORD", ROOT_PASSWORD)


def test_add_passwd_disable_via_stdin(monkeypatch, url, capsys) -> None:
    bootstrap(monkeypatch, url)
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
            entries = repo.audit_entries("therapist")
    by_root = {e.field for e in entries if e.actor == "root"}  # audited under the admin's name
    assert {"username", "password_hash", "active"} <= by_root
    bootstrap_rows = {e.actor for e in entries if e.entity_id == 1 and e.field == "username"}
    assert {a[:11] for a in bootstrap_rows} == {"system:cli:"}


def test_once_an_admin_exists_account_commands_need_an_admin_login(monkeypatch, url, capsys):
    """Issue 12 item 7: before, anyone who could write the file could add an admin."""
    bootstrap(monkeypatch, url)
    monkeypatch.delenv("FESAPP_USER")
    monkeypatch.delenv("FESAPP_PASSWORD")
    for argv in (
        ("user", "add", "eve", "--role", "admin"),
        ("user", "passwd", "root"),
        ("user", "disable", "root"),
        ("user", "list"),
    ):
        assert run(monkeypatch, PASSWORD + "\n", *argv, "--db", url) == 2, argv
        assert "needs an admin's login" in capsys.readouterr().err
    monkeypatch.setenv("FESAPP_USER", "root")
    monkeypatch.setenv("FESAPP_PASSWORD", "not the password")
    assert (
        run(monkeypatch, PASSWORD + "\n", "user", "add", "eve", "--role", "admin", "--db", url) == 2
    )
    assert "login failed" in capsys.readouterr().err
    monkeypatch.setenv("FESAPP_PASSWORD", ROOT_PASSWORD)
    assert (
        run(monkeypatch, PASSWORD + "\n", "user", "add", "tess", "--role", "therapist", "--db", url)
        == 0
    )
    # a therapist may change their own password, nothing else
    monkeypatch.setenv("FESAPP_USER", "tess")
    monkeypatch.setenv("FESAPP_PASSWORD", PASSWORD)
    assert (
        run(monkeypatch, PASSWORD + "\n", "user", "add", "eve", "--role", "admin", "--db", url) == 2
    )
    assert "only an admin may create accounts" in capsys.readouterr().err
    assert run(monkeypatch, "tess has a new pass\n", "user", "passwd", "root", "--db", url) == 2
    assert run(monkeypatch, "tess has a new pass\n", "user", "passwd", "tess", "--db", url) == 0
    with open_store(url) as store, store.unit_of_work(Actor.system("test")) as repo:
        names = [t.username for t in repo.list_therapists()]
    assert names == ["root", "tess"]


def test_interactive_admin_login_is_prompted(monkeypatch, url, capsys) -> None:
    bootstrap(monkeypatch, url)
    monkeypatch.delenv("FESAPP_USER")
    monkeypatch.delenv("FESAPP_PASSWORD")
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    monkeypatch.setattr("builtins.input", lambda prompt="": "root")
    answers = iter([ROOT_PASSWORD, PASSWORD, PASSWORD])  # login, new password, repeat
    monkeypatch.setattr("getpass.getpass", lambda prompt="": next(answers))
    assert fesapp.cli.main(["user", "add", "ann", "--role", "therapist", "--db", url]) == 0


def test_without_an_admin_only_the_first_admin_can_be_created(monkeypatch, url, capsys):
    assert (
        run(monkeypatch, PASSWORD + "\n", "user", "add", "ann", "--role", "therapist", "--db", url)
        == 2
    )
    assert "no admin account yet" in capsys.readouterr().err
    bootstrap(monkeypatch, url)


def test_weak_or_invisible_passwords_are_refused_with_a_message(monkeypatch, url, tmp_path, capsys):
    for password, message in (
        ("\u200b" * 12, "blank"),
        ("aaaaaaaaaaaa", "fewer than 4 different"),
        ("1234567890", "too easy to guess"),
    ):
        argv = ("user", "add", "root", "--role", "admin", "--db", url)
        assert run(monkeypatch, password + "\n", *argv) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "users.db").exists()  # refused before the database was created


def test_password_never_printed(monkeypatch, url, capsys) -> None:
    bootstrap(monkeypatch, url)
    run(monkeypatch, PASSWORD + "\n", "user", "add", "ann", "--role", "therapist", "--db", url)
    run(monkeypatch, PASSWORD + "\n", "user", "add", "ann", "--role", "therapist", "--db", url)
    out = capsys.readouterr()
    assert PASSWORD not in out.out + out.err
    assert "already exists" in out.err


def test_read_only_database_is_one_line_without_the_hash(monkeypatch, url, capsys):
    """Issue 12: `user add` on a read-only database printed a traceback with the new hash.
    The tests may run as root (who writes any file), so the database is made read-only the
    way SQLite itself enforces it: `PRAGMA query_only` on every connection of the store."""
    from sqlalchemy import event

    import fesapp.store

    bootstrap(monkeypatch, url)
    real_open = fesapp.store.open_store

    def read_only_store(*args, **kwargs):
        store = real_open(*args, **kwargs)
        event.listen(
            store.engine, "connect", lambda conn, _: conn.execute("PRAGMA query_only = ON")
        )
        store.engine.dispose()  # pooled connections were opened before the listener
        return store

    monkeypatch.setattr(fesapp.store, "open_store", read_only_store)
    code = run(monkeypatch, PASSWORD + "\n", "user", "add", "ann", "--role", "admin", "--db", url)
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and "argon2" not in err and "INSERT" not in err
    assert err.count("\n") == 1 and "readonly database" in err


def test_short_password_is_refused_with_the_rule(monkeypatch, url, capsys) -> None:
    assert run(monkeypatch, "short\n", "user", "add", "ann", "--role", "admin", "--db", url) == 2
    assert "at least 10 visible characters" in capsys.readouterr().err
    assert run(monkeypatch, "", "user", "add", "ann", "--role", "admin", "--db", url) == 2
    assert "no password on stdin" in capsys.readouterr().err


def test_prompt_needs_matching_confirmation(monkeypatch, url, capsys) -> None:
    answers = iter([PASSWORD, PASSWORD + "x"])
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    monkeypatch.setattr("getpass.getpass", lambda prompt="": next(answers))
    assert fesapp.cli.main(["user", "add", "ann", "--role", "admin", "--db", url]) == 2
    assert "do not match" in capsys.readouterr().err
    answers = iter([PASSWORD, PASSWORD])
    assert fesapp.cli.main(["user", "add", "ann", "--role", "admin", "--db", url]) == 0
    with open_store(url) as store:
        store.authenticate("ann", PASSWORD)


def test_unknown_user_and_bad_role(monkeypatch, url, capsys) -> None:
    bootstrap(monkeypatch, url)
    assert run(monkeypatch, "", "user", "disable", "nobody", "--db", url) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run(monkeypatch, PASSWORD, "user", "add", "ann", "--role", "root", "--db", url)


def test_commands_other_than_add_create_no_database(monkeypatch, tmp_path, capsys) -> None:
    url = f"sqlite:///{tmp_path / 'none.db'}"
    for argv in (("list",), ("disable", "x"), ("enable", "x"), ("passwd", "x")):
        assert run(monkeypatch, PASSWORD + "\n", "user", *argv, "--db", url) == 2
        assert "no database file" in capsys.readouterr().err
    assert not (tmp_path / "none.db").exists()
