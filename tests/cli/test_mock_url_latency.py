"""`fesapp session --stimulator mock-rehastim2://NAME?latency_ms=...`: the emulator's answer
latency from the URL, reached from the command; a bad value is one line on the terminal (the
real-time process included: capfd sees its stderr too)."""

import pytest

from fesapp.cli import main

pytestmark = pytest.mark.rt  # real clock: --stimulator runs in the real-time process


def test_a_bad_latency_in_the_url_is_one_line_naming_the_url_and_value(tmp_path, capfd,
                                                                        monkeypatch):  # fmt: skip
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    url = "mock-rehastim2://cli-bad?latency_ms=10-24&tail=2"
    assert main(["session", "--stimulator", url, "--trials", "1"]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert f"cannot open {url}: tail must be a probability from 0 to 1, got '2'" in err


def test_a_bench_session_on_an_emulator_with_the_latency_from_the_url(tmp_path, capfd,
                                                                      monkeypatch):  # fmt: skip
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path}/demo.db")
    url = "mock-rehastim2://cli-lat?latency_ms=5-9&tail=0&seed=4"
    rc = main(["session", "--stimulator", url, "--trials", "1", "--no-ramp"])
    out = capfd.readouterr().out
    assert f"RehaStim2 at {url} with a virtual arm" in out
    assert "trial  1:" in out and rc in (0, 3)  # 3 only if this loaded machine starved a trial
