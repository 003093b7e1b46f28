"""The rig a session ran on, for people: the saved rig's name and settings and the devices'
identities as the drivers read them at connect (config["rig"], see fesapp.session.setup)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def rig_lines(config: Mapping[str, Any]) -> list[tuple[str, str]]:
    """(label, text) lines: Rig, Stimulator, Encoder; [] for a session recorded before."""
    from fesapp.wording import encoder_text, identity_text

    rig = config.get("rig")
    if not isinstance(rig, Mapping):
        return []
    saved = rig.get("saved_rig") if isinstance(rig.get("saved_rig"), Mapping) else None
    where = f"{rig.get('kind', '?')}, stimulator {rig.get('stimulator', '?')}"
    if rig.get("can"):
        where += f", encoder on {rig['can']}"
    if saved:
        settings = saved.get("settings")
        settings = settings if isinstance(settings, Mapping) else {}
        text = ", ".join(f"{k} {v}" for k, v in settings.items())
        where = f"saved rig {saved.get('name')} ({saved.get('file') or '?'}: {text}); {where}"
    lines = [("Rig", where)]
    devices = rig.get("devices") if isinstance(rig.get("devices"), Mapping) else {}
    if isinstance(devices.get("stimulator"), Mapping):
        lines.append(("Stimulator", identity_text(dict(devices["stimulator"]))))
    else:
        lines.append(("Stimulator", "identity not recorded"))
    if isinstance(devices.get("encoder"), Mapping):
        lines.append(("Encoder", encoder_text(dict(devices["encoder"]))))
    return lines
