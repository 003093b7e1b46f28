"""`fesapp bench rig --trials 3` (issue 24): a mock session on the real clock through the
real-time process and the mock world, one JSON row per trial and the targets' summary."""

import json

import pytest

from fesapp.cli import main


@pytest.mark.rt
def test_bench_rig_three_trials(tmp_path, capsys):
    out = tmp_path / "rig.json"
    assert main(["bench", "rig", "--trials", "3", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == data
    done = [r for r in data["trials"] if r["status"] == "complete" and r["index"] > 0]
    assert len(done) == 3  # --trials counts completed stimulated trials
    for r in data["trials"]:
        assert {"index", "status", "missing_samples", "error_intent_deg", "k_shown", "k_se",
                "k_uncertain", "k_true", "used_for_learning"} <= r.keys()  # fmt: skip
        assert r["k_true"] == 0.5
    assert data["muscle_delay_ms"] == 30.0
    assert data["rig"]["recruitment"]["muscle_delay_ms"] == 30.0
    assert "targets" in data["summary"]


@pytest.mark.rt
def test_bench_rig_refuses_a_bad_delay(capsys):
    assert main(["bench", "rig", "--trials", "3", "--muscle-delay-ms", "500"]) == 2
    assert "--muscle-delay-ms must be between 0 and 200 ms" in capsys.readouterr().err


@pytest.mark.parametrize("learnt", [True, False])
def test_a_trial_not_learnt_from_reports_the_k_still_shown_from_earlier_trials(learnt):
    # runs on no clock: trial_row only reads a trial's summary
    from types import SimpleNamespace

    from fesapp.bench.rig import trial_row

    def update(k):
        return SimpleNamespace(clinical=SimpleNamespace(
            k_shown=k, k_se=0.01, k_uncertain=False, was_check=False))  # fmt: skip

    summary = SimpleNamespace(
        index=9, status="complete", abort_kind=None, abort_detail=None,
        missing_samples=0 if learnt else 12, result=None,
        error_intent=0.0 if learnt else None, samples=400,
        update=update(0.49) if learnt else None,
    )  # fmt: skip
    patient = SimpleNamespace(params=lambda trial: SimpleNamespace(k=0.5))
    row = trial_row(summary, patient, 9, shown=update(0.48))
    assert row["used_for_learning"] is learnt
    assert row["k_shown"] == (0.49 if learnt else 0.48)
    assert row["k_from_earlier_trial"] is not learnt
