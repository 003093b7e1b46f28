"""The engine's configuration by mode and the control package's imports (issue 23, part 3):
the mode is which configs are given, the stored flat record is what it always was, and no
control module imports another that imports it back (function-level imports counted)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from fesapp.control.clinical import ClinicalConfig
from fesapp.control.config import (
    CLINICAL_MODE,
    EngineConfig,
    PaperConfig,
    engine_config,
    record,
    with_options,
)

CONTROL = Path(__file__).resolve().parents[2] / "fesapp" / "control"


def test_the_mode_is_which_configs_are_given():
    assert EngineConfig().mode == "paper" and EngineConfig().clinical is None
    c = engine_config("clinical", N=100, Ts=0.02, window=None)
    assert c.mode == "clinical" and c.clinical == ClinicalConfig(window=None)
    assert c.paper == PaperConfig(N=100, Ts=0.02)
    assert with_options(c, mode="paper").clinical is None
    with pytest.raises(ValueError, match="clinical-mode option"):
        engine_config(hysteresis=0.2)
    with pytest.raises(ValueError, match="unknown engine option"):
        engine_config(nosuch=1)


def test_the_flat_record_keeps_the_stored_keys_and_the_paper_modes_off_values():
    paper = record(EngineConfig())
    assert paper == {
        "N": 400, "Ts": 0.01, "kernel": (2.0,), "Q": 10.0, "dwell": 1, "on_switch": "reset",
        "forgetting": 1.0, "observer_gain": None, "hysteresis": 0.0, "window": None,
        "change_ratio": None, "refine": False, "check_after": None, "check_assistance": 0.7,
        "drift_score": None, "fit_gain": False, "noise_floor": 0.005, "q_filter_hz": None,
        "drift_guard": False,
    }  # fmt: skip
    clinical = record(with_options(EngineConfig(), **CLINICAL_MODE))
    assert {k: clinical[k] for k in ("on_switch", "hysteresis", "window", "change_ratio")} == {
        "on_switch": "carry", "hysteresis": 0.2, "window": 20, "change_ratio": 2.0,
    }  # fmt: skip
    assert clinical["refine"] and clinical["fit_gain"] and clinical["check_after"] == 10


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_no_import_cycle_among_the_control_modules():
    mods = {}
    for p in CONTROL.rglob("*.py"):
        parts = ("fesapp", *p.relative_to(CONTROL.parent).with_suffix("").parts)
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p

    def targets(m: str, t: str) -> set[str]:
        # importing a.b.c runs the inits of a.b on the way (not a package's own, for its modules)
        parts = t.split(".")
        prefixes = {".".join(parts[:i]) for i in range(2, len(parts) + 1)}
        return {x for x in prefixes if x in mods and x != m and not m.startswith(x + ".")}

    graph = {m: set().union(*(targets(m, t) for t in _imports(p))) for m, p in mods.items()}
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def cycle_from(m: str, path: list[str]) -> list[str] | None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return [*path, n]
            if n not in state and (found := cycle_from(n, [*path, n])):
                return found
        state[m] = 2
        return None

    for m in sorted(mods):
        if m not in state:
            assert cycle_from(m, [m]) is None
    assert not any(t.startswith("fesapp.") and not t.startswith("fesapp.control")
                   for p in mods.values() for t in _imports(p))  # fmt: skip


def test_every_function_the_algorithms_steps_name_is_in_the_file_they_name():
    import importlib
    import re

    import fesapp.control.clinical as package

    steps = re.findall(r"\n(\d+)\. .*?(?=\n\d+\. |\n\n)", package.__doc__, re.S)
    assert steps == [str(i) for i in range(11)]  # steps 0-10, in order
    named = 0
    for file, names in re.findall(r"\((\w+)\.py[,;]? ([^)]*)\)", package.__doc__):
        module = importlib.import_module(f"fesapp.control.clinical.{file}")
        for name in re.findall(r"`(\w+)`", names):
            if name[0].islower():  # a function (settings are ClinicalConfig's)
                assert callable(getattr(module, name)), (file, name)
                named += 1
    assert named >= 10
