"""`fesapp.cli.files.read_json`: every unreadable file is one UsageError naming it."""

from __future__ import annotations

import pytest

from fesapp.cli import UsageError
from fesapp.cli.files import read_json


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("[" * 100_000 + "]" * 100_000, "nested too deeply"),  # RecursionError before
        ("{", "not valid JSON"),
        (b"\xff\xfe\x00", "cannot be read"),
    ],
)
def test_bad_files_are_one_usage_error(tmp_path, content, message) -> None:
    path = tmp_path / "grid.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(UsageError, match=message):
        read_json(path, "grid file")


def test_missing_and_directory(tmp_path) -> None:
    with pytest.raises(UsageError, match="does not exist"):
        read_json(tmp_path / "none.json", "grid file")
    with pytest.raises(UsageError, match="cannot be read"):
        read_json(tmp_path, "grid file")
