"""The TUI's plain-Python helpers stay importable and testable without Textual."""

from __future__ import annotations

import subprocess
import sys

PLAIN = (
    "fesapp.tui",
    "fesapp.tui.forms",
    "fesapp.tui.data",
    "fesapp.tui.braille",
    "fesapp.tui.connection",
    "fesapp.tui.errors",
)


def test_helpers_do_not_import_textual():
    # One interpreter for all: if none of them pulls Textual in, their union does not either.
    code = (
        f"import sys; import {', '.join(PLAIN)}; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'textual'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
