"""`fesapp session --mock --joints`: its voluntary trial through the runner's
`calibrate_until_learnt` (issue 25), three runs in all as before: run again when a host stall
leaves it complete but not learnt from, re-armed (logged) after an abort, each run's line shown;
a session whose voluntary trial never completes ends with the aborted exit code."""

from __future__ import annotations

import pytest

from fesapp.cli import build_parser
from fesapp.session.faults import FaultPlan, FaultSpec
from fesapp.session.state import State

ARGV = ["session", "--mock", "--joints", "elbow,wrist", "--trials", "1", "--no-ramp"]


def _run(monkeypatch, tmp_path, capsys, *faults: FaultSpec):
    """The command in this process, `faults` injected; (exit code, its trial lines and its
    summary line, the runner, the re-arms' `who`)."""
    import fesapp.session.setup as setup

    monkeypatch.setenv("FESAPP_DEMO_DB", f"sqlite:///{tmp_path / 'demo.db'}")
    monkeypatch.setenv("FESAPP_LOG_DIR", str(tmp_path / "logs"))
    built, rearms = [], []
    build = setup.build_session

    def build_with_faults(*a, **kw):
        runner = build(*a, **kw)
        runner.fault_plan = FaultPlan(list(faults), runner.settings.period_s)
        rearm = runner.rearm

        def logged(*ra, **rkw):
            rearms.append(rkw.get("who"))
            return rearm(*ra, **rkw)

        runner.rearm = logged
        built.append(runner)
        return runner

    monkeypatch.setattr(setup, "build_session", build_with_faults)
    args = build_parser().parse_args(ARGV)
    code = args.func(args)
    out = capsys.readouterr().out.splitlines()
    lines = [line for line in out if line.startswith("trial ")]
    return code, (lines, out[-1]), built[0], rearms


def test_an_aborted_then_stalled_voluntary_trial_is_redone_until_learnt(
    monkeypatch, tmp_path, capsys
) -> None:
    code, (lines, summary), runner, rearms = _run(
        monkeypatch, tmp_path, capsys, FaultSpec("estop", 0, 1.0), FaultSpec("loop-stall", 1, 1.5)
    )
    assert lines[0].startswith("trial  0: ABORTED   estop")
    assert lines[1].startswith("trial  1: complete (voluntary)") and "not learnt from" in lines[1]
    assert lines[2].startswith("trial  2: complete (voluntary)") and "not learnt" not in lines[2]
    assert lines[3].startswith("trial  3: complete  ") and len(lines) == 4  # the stimulated one
    assert rearms == ["headless automatic re-arm"]  # after the abort only
    assert code == 3  # a trial was aborted
    assert summary.startswith("summary: 4 trials (1 aborted), session completed")
    assert runner.voluntary_done and runner.state is State.ENDED


@pytest.mark.parametrize("kind", ["estop", "loop-stall"])
def test_three_runs_in_all_then_the_session_ends(monkeypatch, tmp_path, capsys, kind) -> None:
    faults = [FaultSpec(kind, n, 1.5) for n in range(3)]
    code, (lines, summary), runner, rearms = _run(monkeypatch, tmp_path, capsys, *faults)
    assert [line[:10] for line in lines] == ["trial  0: ", "trial  1: ", "trial  2: "]
    if kind == "estop":  # each abort re-armed, the last too (as the command always did)
        assert all("ABORTED   estop" in line for line in lines)
        assert rearms == ["headless automatic re-arm"] * 3
    else:  # complete each time, never learnt from: no re-arm
        assert all("not learnt from" in line for line in lines) and rearms == []
    assert code == 3 and runner.state is State.ENDED and not runner.voluntary_done
    assert summary.startswith("summary: 3 trials (")
    assert ", session aborted;" in summary  # ended by "the voluntary trial did not complete"
