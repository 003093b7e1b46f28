"""The pyserial port of the P24 emulator: `serial.serial_for_url("mock-p24://NAME")`, with the
answer latency in the query as for the RehaStim2 (`?latency_ms=2-5&seed=3`, see
`drivers.mock.serial_url.latency_from_query`; default 2 ms). The scheme's module is
`drivers/mock/protocol_mock-p24.py`.
"""

from __future__ import annotations

from drivers.mock.p24 import registry
from drivers.mock.serial_url import EmulatorSerial, register

SCHEME = "mock-p24"
__all__ = ["SCHEME", "Serial", "register"]


class Serial(EmulatorSerial):
    """A port on a P24 emulator."""

    SCHEME = SCHEME
    REGISTRY = registry
