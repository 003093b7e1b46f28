import json

import pytest

from fesapp.cli import main


def test_simulate_json_has_the_documented_shape(tmp_path, capsys):
    out = tmp_path / "run.json"
    assert main(["simulate", "--trials", "3", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "[3/3]" in table and "800 candidates (160 distinct dynamics)" in table
    data = json.loads(out.read_text())
    assert data["config"]["Q"] == 10.0 and data["config"]["on_switch"] == "reset"
    assert data["config"]["dwell"] == 1 and data["config"]["forgetting"] == 1.0
    assert [t["trial"] for t in data["trials"]] == [1, 2, 3]
    first = data["trials"][0]
    assert set(first) >= {
        "trial",
        "index",
        "selected",
        "switched",
        "error_reference",
        "error_intent",
    }
    assert set(first["selected"]) == {"zeta", "omega", "k", "T"}
    assert isinstance(first["selected"]["T"], int) and first["switched"] is False


def test_simulate_custom_grid_and_plots(tmp_path, capsys):
    grid = tmp_path / "grid.json"
    grid.write_text(
        json.dumps({"zeta": [0.7, 1.0], "omega": [5, 8], "k": [0.3, 0.5], "T": [200, 320]})
    )
    plots = tmp_path / "plots"
    assert (
        main(["simulate", "--trials", "2", "--grid", str(grid), "--plot", str(plots), "--quiet"])
        == 0
    )
    assert "16 candidates" not in capsys.readouterr().out  # quiet: no table
    names = sorted(p.name for p in plots.iterdir())
    assert names == [
        "errors.png",
        "fig4_voluntary.png",
        "fig4_voluntary_after_change.png",
        "fig5_trials.png",
        "fig6_switching.png",
    ]
    assert all((plots / n).read_bytes()[:4] == b"\x89PNG" for n in names)


def test_compare_clinical_mode_is_better(capsys):
    assert main(["simulate", "--compare"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("ratio clinical/paper"))
    ratio = float(line.rsplit(":", 1)[1])
    assert ratio < 0.6


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--grid", "/nonexistent/grid.json"], "does not exist"),
        (["--dwell", "zero"], "--dwell must be"),
        (["--forget", "1.5"], "forgetting lambda"),
        (["--observer", "1"], "observer_gain"),
        (["--scenario", "nosuch"], "no built-in scenario"),
        (["--trials", "0"], "--trials must be"),
    ],
)
def test_bad_options_give_a_clear_error(argv, message, capsys):
    assert main(["simulate", *argv]) == 2
    assert message in capsys.readouterr().err


def test_bad_grid_file_content(tmp_path, capsys):
    grid = tmp_path / "grid.json"
    grid.write_text("{not json")
    assert main(["simulate", "--grid", str(grid)]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_dwell_auto_uses_the_bank_convergence(tmp_path, capsys):
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps({"zeta": [1.0], "omega": [5, 8], "k": [0.3, 0.5], "T": [300]}))
    out = tmp_path / "run.json"
    assert (
        main(
            [
                "simulate",
                "--trials",
                "2",
                "--grid",
                str(grid),
                "--dwell",
                "auto",
                "--json",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    from fesapp.control.bank import CandidateBank
    from fesapp.control.dwell import auto_dwell

    bank = CandidateBank.from_grid(json.loads(grid.read_text()))
    expected = auto_dwell(bank, 400, 0.01, 10.0, (2.0,))
    assert json.loads(out.read_text())["config"]["dwell"] == expected >= 1
