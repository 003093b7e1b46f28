"""The new-session screen's "test connection" step (no Textual here).

It lists the serial ports, then opens the stimulator and the encoder with the same drivers a
session uses, reports what answered and closes them again. Nothing is stimulated: the
stimulator is only identified (ScienceMode2 handshake; ScienceMode4 device id and firmware
version), never configured or started.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field


@dataclass
class ConnectionReport:
    ok: bool = True
    lines: list[str] = field(default_factory=list)

    def add(self, ok: bool, text: str) -> None:
        self.ok = self.ok and ok
        self.lines.append(("ok    " if ok else "FAIL  ") + text)


def _finding(exc: BaseException, what: str) -> str:
    """The words for a failed probe: a device's or port's own error (the drivers' faults, which
    carry a bad port URL too; pyserial, python-can, canopen; the OS) is the finding; anything
    else is a bug, logged."""
    from drivers.base import DeviceFault
    from fesapp.tui.errors import unexpected_error

    module = type(exc).__module__.split(".")[0]
    if isinstance(exc, (DeviceFault, OSError)) or module in ("serial", "can", "canopen"):
        return " ".join(str(exc).split()) or type(exc).__name__
    return unexpected_error(f"{what[0].upper()}{what[1:]} failed", exc)


def serial_ports() -> list[tuple[str, str]]:
    """(device, description) of every serial port the system reports."""
    from serial.tools import list_ports

    return sorted((p.device, p.description or "") for p in list_ports.comports())


def test_connection(
    hardware: str,
    serial_url: str = "",
    can_interface: str = "socketcan",
    can_channel: str = "can0",
    node_id: int = 1,
    wait_s: float = 0.3,
    device: str = "rehastim2",
) -> ConnectionReport:
    from fesapp.session.devices import DEVICES

    report = ConnectionReport()
    label = DEVICES[device].label if device in DEVICES else device
    if hardware == "mock":
        report.add(True, f"mock rig: emulated {label} and CANopen encoder, no hardware")
        if device == "p24":  # the emulator answers the same identification as a real one
            report.add(*_probe_mock_p24())
        return report
    ports = serial_ports()
    report.lines.append(
        "serial ports: " + (", ".join(f"{d} ({desc})" for d, desc in ports) or "none found")
    )
    if not serial_url:
        report.add(False, "no stimulator serial port given")
    else:
        report.add(*_probe_stimulator(serial_url, device))
    if hardware == "bench":
        report.add(True, "bench rig: virtual arm and emulated encoder, no CAN bus needed")
        return report
    report.add(*_probe_encoder(can_interface, can_channel, node_id, wait_s))
    return report


def _probe_mock_p24() -> tuple[bool, str]:
    import uuid

    from drivers.mock.p24 import create_emulator, remove_emulator

    name = f"probe-{uuid.uuid4().hex[:8]}"
    create_emulator(name)
    try:
        ok, text = _probe_stimulator(f"mock-p24://{name}", "p24")
        return ok, text.replace(f"on mock-p24://{name}", "(emulated)")
    finally:
        remove_emulator(name)


def _probe_stimulator(url: str, device: str = "rehastim2") -> tuple[bool, str]:
    stim = None
    try:
        if device == "p24":
            from drivers.p24 import P24

            stim = P24(url)
            stim.connect(timeout=2.0)
            return True, (
                f"stimulator on {url}: RehaStim P24 / RehaMove3, device id {stim.device_id}, "
                f"firmware {stim.firmware} (ScienceMode {stim.sciencemode_version})"
            )
        from drivers.rehastim2 import RehaStim2

        stim = RehaStim2(url)
        stim.connect(timeout=2.0)
        return True, (
            f"stimulator on {url}: RehaStim2 answered the handshake "
            f"(ScienceMode2 protocol version {stim.device_version})"
        )
    except Exception as exc:  # a device failure is the finding to show; a bug is logged
        return False, f"stimulator on {url}: {_finding(exc, 'the stimulator test')}"
    finally:
        if stim is not None:
            with contextlib.suppress(Exception):
                stim.close()


def _probe_encoder(interface: str, channel: str, node_id: int, wait_s: float) -> tuple[bool, str]:
    from drivers.can_encoder import CanEncoder

    encoder = None
    where = f"encoder node {node_id} on {interface}:{channel}"
    try:
        encoder = CanEncoder(node_id, interface=interface, channel=channel)
        encoder.start(0.01)
        time.sleep(wait_s)
        sample = encoder.latest()
        if sample is None:
            return False, f"{where}: bus open but no angle received"
        return True, f"{where}: angle {sample.angle_rad:.3f} rad"
    except Exception as exc:
        return False, f"{where}: {_finding(exc, 'the encoder test')}"
    finally:
        if encoder is not None:
            with contextlib.suppress(Exception):
                encoder.close()
