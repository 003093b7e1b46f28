"""What the `fesapp` command imports before it does any work: the parser is built for every
command, so it must stay free of numpy and of the benchmarks' imports (issue 13)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fesapp.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _modules_after(code: str) -> set[str]:
    """Top-level package names in sys.modules after running `code` in a fresh interpreter."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    script = code + "\nimport sys, json\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    ).stdout
    return set(json.loads(out.strip().splitlines()[-1]))


def test_building_the_parser_imports_no_numpy_and_no_benchmark() -> None:
    mods = _modules_after("import fesapp.cli; fesapp.cli.build_parser()")
    assert "numpy" not in mods
    assert not {m for m in mods if m.startswith("fesapp.bench.")}
    assert not {m for m in mods if m.split(".")[0] in ("scipy", "drivers", "protocols")}


def test_bench_help_lists_every_benchmark_without_importing_it(capsys) -> None:
    from fesapp.bench import BENCHMARKS

    with pytest.raises(SystemExit) as exc:
        main(["bench", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in BENCHMARKS:
        assert f"  {name} " in out
    assert "Control core: precompute" in out


def test_bench_options_are_the_benchmarks_own(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["bench", "control", "--help"])
    assert exc.value.code == 0
    assert "--quick" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["bench", "control", "--no-such-option"])
    assert exc.value.code == 2
    assert "unrecognized arguments: --no-such-option" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["bench", "nosuch"])
    assert exc.value.code == 2
    assert "invalid choice: 'nosuch'" in capsys.readouterr().err


def test_paper_simulation_imports_no_scipy() -> None:
    # scipy costs a third of a second to import; paper mode needs none of it (issue 13)
    mods = _modules_after(
        "import contextlib, io\n"
        "from fesapp.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert main(['simulate', '--scenario', 'paper', '--trials', '3']) == 0"
    )
    assert "fesapp.control.engine" in mods
    assert not {m for m in mods if m.split(".")[0] == "scipy"}
