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
