"""Reading the JSON files users give on the command line, with errors that name the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fesapp.errors import UsageError


def read_json(path: str | Path, what: str) -> Any:
    """The parsed content of `path`; `what` names it in errors ("grid file", ...)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise UsageError(f"{what} {path} does not exist") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{what} {path} is not valid JSON: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{what} {path} cannot be read: {exc}") from None
    except RecursionError:  # json's decoder recurses once per nesting level
        raise UsageError(f"{what} {path} is nested too deeply to be a {what}") from None
