"""fesapp.report reads stored data only: it never pulls in devices, control, session or TUI."""

from tests.test_layers import imported_after

FORBIDDEN = (
    "serial", "can", "canopen", "textual", "drivers", "protocols",
    "fesapp.control", "fesapp.session", "fesapp.tui", "matplotlib.pyplot",
)  # fmt: skip


def test_report_imports_stay_in_their_layer() -> None:
    loaded = imported_after("fesapp.report")
    bad = sorted(m for m in loaded for f in FORBIDDEN if m == f or m.startswith(f + "."))
    assert not bad, f"fesapp.report imports {bad}"
    assert "fesapp.store" in loaded and "matplotlib.figure" in loaded
