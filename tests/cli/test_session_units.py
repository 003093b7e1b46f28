"""The headless session prints what a therapist reads (issue 14): durations in seconds, RMS
errors in degrees, the model with T in seconds; no radian 2-norms."""

import math
import re

from fesapp.cli import main
from fesapp.store import Actor, open_store


def test_trial_lines_are_in_degrees_seconds_and_rms(tmp_path, capsys, monkeypatch):
    db = tmp_path / "demo.db"
    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{db}")
    main(["session", "--mock", "--trials", "2", "--fault", "angle-out-of-range@2:1"])
    out = capsys.readouterr().out
    assert not re.search(r"\brad\b(?!/s)", out), out  # only omega's rad/s
    assert "|B" not in out
    with open_store(f"sqlite:///{db}") as store, store.unit_of_work(Actor.system("t")) as repo:
        trials = {t.trial_index: t for t in repo.load_session(1).trials}
    t1 = trials[1]
    line = next(x for x in out.splitlines() if x.startswith("trial  1: complete"))
    m = re.search(r"RMS error ([\d.]+)° vs reference, ([\d.]+)° vs intended movement", line)
    assert m, line
    expected = math.degrees(t1.error_reference / math.sqrt(t1.n_samples))
    assert float(m[1]) == round(expected, 1)
    assert re.search(r"complete +4\.0 s ", line) and re.search(r"T \d\.\d\d s", line)
    aborted = next(x for x in out.splitlines() if x.startswith("trial  2: ABORTED"))
    assert "°" in aborted and "after 1.0" in aborted and "joint-angle window" in aborted
    # --trials 2 counts completed trials: the aborted trial 2 is redone as trial 3 (issue 24)
    assert out.count(": complete  ") == 2 and "trial  3: complete" in out
    summary = r"RMS error vs intended movement [\d.]+° \(trial 0\) -> [\d.]+° \(trial 3\)"
    assert re.search(summary, out)


def test_trial_line_shows_the_patients_k_and_flags_it_when_the_data_do_not_pin_it():
    from types import SimpleNamespace

    from fesapp.cli.session import _k_shown

    assert _k_shown(SimpleNamespace(k_shown=None)) == ""  # paper mode: the grid's k only
    sure = SimpleNamespace(k_shown=0.3, k_uncertain=False, k_se=0.012)
    assert _k_shown(sure) == "; patient's k 0.30 ± 0.01"
    # e.g. the fit on its bound (1.15): never shown as if it were measured
    bound = SimpleNamespace(k_shown=1.15, k_uncertain=True, k_se=0.2)
    assert _k_shown(bound) == "; patient's k 1.15 (uncertain)"


def test_an_aged_k_says_which_trial_last_measured_it():
    from types import SimpleNamespace

    from fesapp.cli.session import _k_shown

    aged = SimpleNamespace(k_shown=0.33, k_uncertain=True, k_se=0.06)
    assert _k_shown(aged, 13) == "; patient's k 0.33 (uncertain: last measured on trial 13)"
