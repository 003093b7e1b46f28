"""Writing export files: atomically (a reader never sees half a file), with progress steps."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

# progress(done, total, what): `done` of `total` steps finished, `what` is the step just done.
Progress = Callable[[int, int, str], None]


class ExportError(Exception):
    """An export that cannot be made; the message says why and what to do."""


class OutputNotWritable(ExportError):
    """The output directory cannot be created or written."""


class Steps:
    """Counts the steps of one export and reports each to an optional progress callback."""

    def __init__(self, total: int, progress: Progress | None) -> None:
        self.total, self.done, self.progress = total, 0, progress

    def advance(self, what: str) -> None:
        self.done += 1
        if self.progress is not None:
            self.progress(self.done, self.total, what)


def prepare_directory(out_dir: Path | str) -> Path:
    """`out_dir`, created if missing (only the folder itself: a missing parent is a typo more
    often than a wish, and folders made silently elsewhere hold clinical data unnoticed);
    OutputNotWritable if its parent is missing, creating fails or it is not writable."""
    path = Path(out_dir)
    if path.exists() and not path.is_dir():
        raise OutputNotWritable(f"output path {path} exists and is not a directory")
    parent = path.absolute().parent
    if not path.exists() and not parent.exists():
        raise OutputNotWritable(
            f"the folder {parent} does not exist (nothing was created): create it first or "
            "correct --out"
        )
    try:
        path.mkdir(exist_ok=True)
    except OSError as exc:
        raise OutputNotWritable(f"cannot create output directory {path}: {exc.strerror}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputNotWritable(f"output directory {path} is not writable")
    return path


def write_bytes(path: Path, data: bytes) -> Path:
    """Write `data` to `path` through a temporary file in the same directory and a rename.

    The file is created owner-only (0600, as mkstemp makes it): exports hold clinical data.
    """
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputNotWritable(f"cannot write in {path.parent}: {exc.strerror}") from exc
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OutputNotWritable(f"cannot write {path}: {exc.strerror}") from exc
    return path


def write_text(path: Path, text: str) -> Path:
    return write_bytes(path, text.encode("utf-8"))
