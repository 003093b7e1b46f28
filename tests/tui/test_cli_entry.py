"""`fesapp` (no subcommand) and `fesapp --mock` open the TUI on the right database."""

from __future__ import annotations

import pytest

from fesapp.cli import main
from fesapp.demo import DEMO_PASSWORD, DEMO_USERNAME


@pytest.fixture
def launched(monkeypatch, tmp_path):
    calls = []

    def fake_run_tui(store, **options):
        calls.append((store.url, options))

    monkeypatch.setattr("fesapp.tui.app.run_tui", fake_run_tui)
    monkeypatch.setenv("FESAPP_DB", f"sqlite:///{tmp_path / 'clinic.db'}")
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path / 'demo.db'}")
    return calls


def test_plain_fesapp_opens_the_clinical_database(launched, tmp_path):
    assert main([]) == 0
    [(url, options)] = launched
    assert url.endswith("clinic.db")
    assert options == {"mock": False, "demo_credentials": None, "realtime": False}


def test_mock_opens_the_seeded_demo_database_in_real_time(launched, tmp_path):
    assert main(["--mock"]) == 0
    [(url, options)] = launched
    assert url.endswith("demo.db")
    assert options == {
        "mock": True,
        "demo_credentials": (DEMO_USERNAME, DEMO_PASSWORD),
        "realtime": True,
    }


@pytest.mark.parametrize("argv", [["--db", "{url}"], ["tui", "--db", "{url}"]])
def test_db_url_at_top_level_and_after_tui(launched, tmp_path, argv):
    url = f"sqlite:///{tmp_path / 'other.db'}"
    assert main([a.format(url=url) for a in argv]) == 0
    assert launched[0][0].endswith("other.db")


def test_an_unusable_database_is_a_usage_error(launched, tmp_path, capsys):
    assert main(["--db", "nosuchdialect://x"]) == 2
    assert "cannot open the database" in capsys.readouterr().err
    assert not launched
