"""Plain sentences for a therapist: why a trial stopped and what to do, what an event means.

The session layer records machine kinds ('sensor-timeout') and details in SI; the screens and
the reports say the same thing in the same words, from here. No Textual or matplotlib.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from fesapp.units import deg

# abort kind -> (what happened, what to do next)
ABORTS: dict[str, tuple[str, str]] = {
    "estop": (
        "Stopped with the e-stop.",
        "Check the patient; press R to re-arm when ready.",
    ),
    "sensor-timeout": (
        "The elbow-angle sensor stopped sending, so stimulation was stopped at once.",
        "Check the encoder cable and its CAN connection, then press R to re-arm "
        "(re-arming checks the devices) and run the trial again.",
    ),
    "angle-out-of-range": (
        "The elbow left the patient's allowed joint-angle window, so stimulation was stopped.",
        "Check the patient's arm and the encoder's mounting, then press R to re-arm.",
    ),
    "trial-too-long": (
        "The trial ran longer than the patient's maximum trial length.",
        "Press R to re-arm; if it happens again, ask an admin to review the limits.",
    ),
    "session-too-long": (
        "The session reached the patient's maximum session length.",
        "End the session (E); a new session can start after a rest.",
    ),
    "limit-violation": (
        "The controller asked for more stimulation than the patient's limits allow.",
        "Check the electrodes and the current; press R to re-arm, or end the session.",
    ),
    "controller-exception": (
        "The controller failed during the trial (a software fault).",
        "End the session (E) and report the problem; the session record keeps the details.",
    ),
    "loop-exception": (
        "The trial loop failed (a software fault).",
        "End the session (E) and report the problem; the session record keeps the details.",
    ),
    "stim-error": (
        "The stimulator reported an error (for example electrode contact).",
        "Check the electrodes and their cables, then press R to re-arm.",
    ),
    "serial-disconnect": (
        "The connection to the stimulator was lost.",
        "Check the stimulator's USB/serial cable and that it is switched on, then press R.",
    ),
    "stimulator-nack": (
        "The stimulator refused a command.",
        "Press R to re-arm (the stimulator is set up again); end the session if it repeats.",
    ),
    "stimulator-timeout": (
        "The stimulator stopped answering.",
        "Check the stimulator and its cable, then press R to re-arm.",
    ),
    "stimulator-reset": (
        "The stimulator restarted during the trial.",
        "Press R to re-arm (the stimulator is set up again).",
    ),
    # Faults without a kind of their own (drivers.errors: abort_kind '<kind>-fault'), and
    # the real-time process lost (fesapp.session.realtime.client): never the bare machine name.
    "stimulator-fault": (
        "The stimulator reported a fault, so stimulation was stopped.",
        "Check the stimulator and its cable, then press R to re-arm (the stimulator is set up "
        "again).",
    ),
    "sensor-fault": (
        "The elbow-angle sensor reported a fault, so stimulation was stopped at once.",
        "Check the encoder cable and its CAN connection, then press R to re-arm.",
    ),
    "device-fault": (
        "A device of the rig reported a fault, so stimulation was stopped.",
        "Check the stimulator, the encoder and their cables, then press R to re-arm.",
    ),
    "realtime-process": (
        "The part of fesapp that runs the trial in real time stopped; stimulation was "
        "stopped (the trial's record says by whom and when).",
        "Check the patient; press R to re-arm (the devices are checked again), or end the "
        "session if it happens again.",
    ),
}
ABORTS["realtime-process-fault"] = ABORTS["realtime-process"]


JOINTS = ("shoulder", "elbow", "wrist")  # the joints a session's angles can be of


def abort_sentence(kind: str | None, detail: str | None = None, joints: bool = False) -> str:
    """Why a trial stopped, in plain words ('' when it did not stop). The sentences are the
    single-joint (elbow) rig's; `detail` naming the joint whose angle left the window ("wrist
    angle 3.000 rad outside ...") names it instead, and in a multi-joint session (`joints`) a
    sensor's sentence is of the joint the detail names as heard from last ("...; the wrist's
    sensor"), else of "a joint-angle sensor"."""
    if not kind:
        return ""
    what, _ = ABORTS.get(kind, (f"The trial stopped ({kind.replace('-', ' ')}).", ""))
    named = re.match(rf"({'|'.join(JOINTS)}) angle\b", detail or "")
    if kind == "angle-out-of-range" and (named or joints):
        what = what.replace("The elbow", f"The {named.group(1)}" if named else "A joint")
    if joints:
        stale = re.search(rf"the ({'|'.join(JOINTS)})'s sensor", detail or "")
        joint = f"The {stale.group(1)}-angle sensor" if stale else "A joint-angle sensor"
        what = what.replace("The elbow-angle sensor", joint)
    return what


def next_step(kind: str | None) -> str:
    """What the therapist can do after an abort of `kind`."""
    if not kind:
        return ""
    return ABORTS.get(kind, ("", "Check the patient and the rig, then press R to re-arm."))[1]


_NUMBER = r"-?\d+(?:\.\d+)?(?:e-?\d+)?"
_RANGE_RAD = re.compile(rf"\[\s*({_NUMBER})\s*,\s*({_NUMBER})\s*\]\s*rad\b")
_VALUE_RAD = re.compile(rf"({_NUMBER})\s*rad\b(?!/)")


def degrees_text(text: str) -> str:
    """Technical text with angles in rad ('angle 2.650 rad outside [-0.350, 2.600] rad') in
    degrees ('angle 151.8° outside [-20.1°, 149.0°]'); rad/s and other text unchanged."""
    text = _RANGE_RAD.sub(lambda m: f"[{deg(float(m[1])):.1f}°, {deg(float(m[2])):.1f}°]", text)
    return _VALUE_RAD.sub(lambda m: f"{deg(float(m[1])):.1f}°", text)


def abort_reason_sentence(reason: str | None) -> str:
    """A stored abort reason ('kind: detail') as a sentence with its technical detail (angles
    in degrees)."""
    if not reason:
        return ""
    kind, _, detail = reason.partition(": ")
    if kind not in ABORTS:
        return degrees_text(reason)
    sentence = abort_sentence(kind, detail)
    detail = degrees_text(detail)
    return f"{sentence} ({detail})" if detail else sentence


def _num(value: Any, unit: str = "", digits: str = "g") -> str:
    if not isinstance(value, int | float) or isinstance(value, bool):
        return "unknown"
    return f"{value:{digits}}{(' ' + unit) if unit else ''}"


def event_sentence(kind: str, detail: Mapping[str, Any]) -> str:
    """A stored session event (kind and JSON detail) as one plain sentence."""
    d = dict(detail or {})
    if kind == "clipped" and {"max_requested_us", "limit_us"} <= d.keys():
        what = "pulse-width limit" if d.get("kind") == "pulse_limit" else "pulse-width change"
        return (
            f"Channel {d.get('channel', '?')}: the controller asked for up to "
            f"{_num(d.get('max_requested_us'), 'us')}; held at the {what} "
            f"{_num(d.get('limit_us'), 'us')} for {d.get('count', '?')} samples "
            f"from sample {d.get('first_sample', '?')}."
        )
    if kind in ("estop", "fault"):
        sentence = abort_sentence(d.get("kind") or kind, d.get("detail"))
        if kind == "estop" and not d.get("kind"):
            during = d.get("during")
            sentence = "E-stop pressed" + (f" while {during.replace('_', ' ')}." if during else ".")
        if d.get("detail"):
            sentence += f" Detail: {degrees_text(str(d['detail']))}."
        if isinstance(d.get("stop_written_at_s"), int | float) and isinstance(
            d.get("fault_at_s"), int | float
        ):
            ms = 1e3 * (d["stop_written_at_s"] - d["fault_at_s"])
            sentence += f" Stop command sent {ms:.0f} ms after the fault."
        return sentence
    if kind == "note" and "ramp" in d:
        r = d.get("ramp") or {}
        # a multi-joint session's ramp names its joint (one ramp per joint)
        joint = d["joint"] if isinstance(d.get("joint"), str) else None
        ramp = "Stimulation calibration ramp" + (f" of the {joint}" if joint else "")
        if d.get("status") != "complete":
            return f"{ramp} stopped early ({d.get('abort') or 'aborted'})."
        if r.get("target_us") is None:
            return (
                f"{ramp}: the target movement was not reached within the "
                f"patient's limits (moved {_num(_deg(r.get('reached_rad')), '°', '.0f')}); "
                "the default stimulation map was kept."
            )
        return (
            f"{ramp}: the joint first moved at "
            f"{_num(r.get('motor_threshold_us'), 'us')}, the target movement at "
            f"{_num(r.get('target_us'), 'us')}; map threshold "
            f"{_num(r.get('threshold_us'), 'us', '.0f')}, gain {_num(r.get('gain_us'), '', '.0f')} "
            "us per unit input."
        )
    if kind == "note" and isinstance(d.get("detail") or d.get("text"), str):
        text = d.get("detail") or d["text"]
        return text[:1].upper() + text[1:] + ("" if text.endswith(".") else ".")
    parts = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sorted(d.items()))
    # e.g. a violation's reason 'angle 2.31 rad above the limit 2.2 rad': degrees, as elsewhere
    text = f"{kind.replace('_', ' ').capitalize()}" + (f": {parts}." if parts else ".")
    return degrees_text(text)


def _deg(rad: Any) -> float | None:
    return deg(rad) if isinstance(rad, int | float) and not isinstance(rad, bool) else None


# --- the devices of a rig, as their drivers identified them at connect (stored with the
# session: `fesapp.session.rigs.devices.rig_identities`) -----------------------------------------
def identity_text(ident: dict[str, object]) -> str:
    """One line: 'RehaStim2, ScienceMode2 protocol version 1' or 'P24 device id X, firmware
    Y, ScienceMode 4.0.0'."""
    parts = [str(ident.get("kind", "unknown device"))]
    if "device_id" in ident:  # the P24's own words since it was first shown
        kind = "P24" if "P24" in parts[0] else parts[0]
        parts = [f"{kind} device id {ident['device_id']}"]
    if "firmware" in ident:
        parts.append(f"firmware {ident['firmware']}")
    if "protocol_version" in ident:
        if str(ident.get("protocol", "")).startswith("ScienceMode4"):
            parts.append(f"ScienceMode {ident['protocol_version']}")
        else:
            parts.append(f"{ident.get('protocol')} protocol version {ident['protocol_version']}")
    else:
        parts.append(f"{ident.get('protocol')} (no version read)")
    return ", ".join(parts)


def encoder_text(ident: dict[str, object]) -> str:
    parts = [f"{ident.get('kind', 'encoder')} node {ident.get('node_id')}"]
    parts += encoder_identity_parts(ident)
    if "units_per_rev" in ident:
        parts.append(f"{ident['units_per_rev']} counts per revolution")
    if "heartbeat_ms" in ident:
        parts.append(f"heartbeat {ident['heartbeat_ms']} ms")
    return ", ".join(parts)


def encoder_identity_parts(ident: dict[str, object]) -> list[str]:
    """The identity object's entries the node has (0x1018), in words."""
    parts = []
    for key, label in (
        ("vendor_id", "vendor"),
        ("product_code", "product"),
        ("revision", "revision"),
    ):
        value = ident.get(key)
        if isinstance(value, int):
            parts.append(f"{label} 0x{value:08X}")
    if "serial_number" in ident:
        parts.append(f"serial {ident['serial_number']}")
    return parts
