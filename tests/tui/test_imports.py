"""The TUI's plain-Python helpers stay importable and testable without Textual."""

from __future__ import annotations

import subprocess
import sys

import pytest

PLAIN = (
    "fesapp.tui",
    "fesapp.tui.forms",
    "fesapp.tui.data",
    "fesapp.tui.braille",
    "fesapp.tui.connection",
)


@pytest.mark.parametrize("module", PLAIN)
def test_helpers_do_not_import_textual(module):
    code = f"import sys, {module}; print(any(m.split('.')[0] == 'textual' for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
