"""Built-in scenarios (configuration shipped as JSON files beside this module)."""

from __future__ import annotations

import json
from importlib import resources
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fesapp.control.scenario import Scenario


def builtin_data(name: str) -> dict[str, Any]:
    """The JSON object of built-in scenario `name` (e.g. "paper")."""
    try:
        text = resources.files(__name__).joinpath(f"{name}.json").read_text()
    except FileNotFoundError:
        raise ValueError(f"no built-in scenario named {name!r}") from None
    return json.loads(text)


def builtin(name: str) -> Scenario:
    """Built-in scenario `name`, parsed and validated."""
    from fesapp.control.scenario import load_scenario

    return load_scenario(builtin_data(name))


def builtin_suite() -> list[dict[str, Any]]:
    """The JSON objects of the built-in scenario suite (`fesapp simulate --suite`), by name."""
    folder = resources.files(__name__).joinpath("suite")
    files = sorted((f for f in folder.iterdir() if f.name.endswith(".json")), key=lambda f: f.name)
    return [json.loads(f.read_text()) for f in files]
