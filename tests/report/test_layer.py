"""fesapp.report reads stored data only: it never pulls in devices, control, session or TUI.

Every import statement of the package (function-level ones too) is checked against its rule in
tests/test_layers.py; here, what importing it really loads."""

import subprocess
import sys

from tests.test_layers import FORBIDDEN, violations


def test_report_imports_stay_in_their_layer() -> None:
    assert "fesapp.session" in FORBIDDEN["fesapp.report"]
    bad = violations("fesapp.report")
    assert not bad, "fesapp.report breaks its layer:\n" + "\n".join(bad)


def test_report_loads_the_store_and_figures_but_no_device_or_screen() -> None:
    code = (
        "import importlib, pkgutil, sys, fesapp.report as pkg\n"
        "for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
        "    importlib.import_module(m.name)\n"
        "print('\\n'.join(sorted(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = set(out.stdout.split())
    assert "fesapp.store" in loaded and "matplotlib.figure" in loaded
    forbidden = FORBIDDEN["fesapp.report"]
    bad = sorted(m for m in loaded for f in forbidden if m == f or m.startswith(f + "."))
    assert not bad, f"importing fesapp.report loads {bad}"
