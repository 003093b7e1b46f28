"""The pyserial port of the RehaStim2 emulator: `serial.serial_for_url("mock-rehastim2://NAME")`,
with the answer latency in the query (`?latency_ms=10-24&tail=0.01&max_ms=100&seed=3`, see
`drivers.mock.serial_url.latency_from_query`). The scheme's module is
`drivers/mock/protocol_mock-rehastim2.py` (`drivers.mock.serial_url` says why the hyphen works).
"""

from __future__ import annotations

from drivers.mock.rehastim2 import registry
from drivers.mock.serial_url import EmulatorSerial, register

SCHEME = "mock-rehastim2"
__all__ = ["SCHEME", "Serial", "register"]


class Serial(EmulatorSerial):
    """A port on a RehaStim2 emulator."""

    SCHEME = SCHEME
    REGISTRY = registry
