import json

import pytest

from fesapp.cli import main
from fesapp.control.bank import candidates_from_json

GRID = {"zeta": [0.8, 1.2], "omega": [4.0, 6.0], "k": [0.3, 0.5], "T": [40, 50]}
FAST = ["--samples", "16", "--starts", "1", "--N", "60", "--Ts", "0.02"]


@pytest.fixture
def grid_file(tmp_path):
    path = tmp_path / "grid.json"
    path.write_text(json.dumps(GRID))
    return path


def test_check_reports_the_cover_radius_over_the_hull(grid_file, tmp_path, capsys):
    out = tmp_path / "check.json"
    assert main(["bank", "check", str(grid_file), *FAST, "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert 0.0 < res["cover_radius"] < 1.0
    assert res["box"] == {a: [min(v), max(v)] for a, v in GRID.items()}
    for a, (lo, hi) in res["box"].items():
        assert lo <= res["worst_plant"][a] <= hi
    assert res["candidates"] == 16
    assert "cover radius" in capsys.readouterr().out


def test_check_accepts_a_scenario_and_a_box(tmp_path):
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps({"N": 60, "Ts": 0.02, "grid": GRID}))
    out = tmp_path / "check.json"
    argv = ["bank", "check", str(path), "--samples", "16", "--starts", "0", "--json", str(out)]
    assert main([*argv, "--zeta", "1.0:1.1", "--T", "45"]) == 0
    res = json.loads(out.read_text())
    assert res["box"]["zeta"] == [1.0, 1.1]
    assert res["box"]["T"] == [45.0, 45.0]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--zeta", "2:1"], "A <= B"),
        (["--omega", "a:b"], "numbers"),
        (["--zeta", "0:1"], "plant family"),
        (["--samples", "0"], "--samples"),
    ],
)
def test_check_rejects_bad_options(grid_file, capsys, extra, message):
    assert main(["bank", "check", str(grid_file), *FAST, *extra]) == 2
    assert message in capsys.readouterr().err


def test_check_rejects_a_bad_file(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"zeta": [1.0]}))
    assert main(["bank", "check", str(path)]) == 2
    assert "lacks" in capsys.readouterr().err
    assert main(["bank", "check", str(tmp_path / "none.json")]) == 2


def test_design_writes_a_checked_candidate_list(tmp_path):
    out, rep = tmp_path / "design.json", tmp_path / "report.json"
    box = ["--zeta", "0.9:1.1", "--omega", "4:5", "--k", "0.4:0.5", "--T", "40:45"]
    argv = ["bank", "design", *box, "--radius", "0.1", *FAST, "--out", str(out)]
    assert main([*argv, "--json", str(rep)]) == 0
    cands = candidates_from_json(json.loads(out.read_text()))
    res = json.loads(rep.read_text())
    assert res["design"]["count"] == len(cands)
    assert res["design"]["check"]["cover_radius"] <= 0.1
    assert res["uniform"]["checked_radius"] <= 0.1
    assert res["uniform"]["count"] >= 1
    # The design list is a valid input of check.
    assert main(["bank", "check", str(out), *FAST, *box]) == 0


def test_dwell_command(grid_file, tmp_path):
    out = tmp_path / "dwell.json"
    argv = ["bank", "dwell", str(grid_file), "--N", "60", "--Ts", "0.02", "--Q", "0.5"]
    assert main([*argv, "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["dwell"] >= 2
    assert res["kernel"] == [2.0]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--N", "0"], "--N must be"),
        (["--N", "-5"], "--N must be"),
        (["--Ts", "nan"], "--Ts must be"),
        (["--zeta", "nan:1"], "finite"),
        (["--omega", "1:inf"], "finite"),
        (["--json", "/nonexistent/dir/x.json"], "does not exist"),
        (["--max-candidates", "4"], "above the limit of 4"),
    ],
)
def test_check_refuses_bad_numbers_with_one_line(grid_file, capsys, extra, message):
    assert main(["bank", "check", str(grid_file), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_million_candidates_are_refused_by_check_and_dwell(tmp_path, capsys):
    big = tmp_path / "big.json"
    axes = {"zeta": 100, "omega": 100, "k": 10, "T": 10}
    big.write_text(
        json.dumps(
            {
                a: [round(0.5 + 0.01 * i, 3) if a != "T" else 20 + i for i in range(n)]
                for a, n in axes.items()
            }
        )
    )
    for cmd in ("check", "dwell"):
        assert main(["bank", cmd, str(big)]) == 2
        err = capsys.readouterr().err
        assert "1,000,000 candidates" in err and "--max-candidates" in err


def test_dwell_refuses_bad_numbers(grid_file, capsys):
    assert main(["bank", "dwell", str(grid_file), "--N", "0"]) == 2
    assert main(["bank", "dwell", str(grid_file), "--kernel", "inf"]) == 2
    assert main(["bank", "dwell", str(grid_file), "--Q", "nan"]) == 2
    err = capsys.readouterr().err
    assert "--N must be" in err and "--kernel must be" in err and "--Q must be" in err
