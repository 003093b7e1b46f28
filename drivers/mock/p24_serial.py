"""The pyserial port of the P24 emulator: `serial.serial_for_url("mock-p24://NAME")`.

pyserial finds the scheme as the module `drivers.mock.protocol_mock-p24` (see
`drivers.mock.rehastim2_serial` for why a hyphen in a module name works). Opening NAME attaches
to the emulator registered under NAME, creating a real-time one if none exists (tests create
theirs first with `drivers.mock.p24.create_emulator(NAME, clock=ManualClock())`).
"""

from __future__ import annotations

import urllib.parse

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from drivers.mock.p24 import P24Emulator, get_or_create_emulator

SCHEME = "mock-p24"


def register() -> None:
    """Make `mock-p24://` URLs openable with `serial.serial_for_url` (idempotent)."""
    if "drivers.mock" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("drivers.mock")


def emulator_name(url: str) -> str:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != SCHEME or not parts.netloc or parts.path not in ("", "/"):
        raise SerialException(f"expected {SCHEME}://NAME, got {url!r}")
    return parts.netloc


class Serial(SerialBase):
    """A port on a P24 emulator; reads and writes go straight to the emulator."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.emulator: P24Emulator | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        emulator = get_or_create_emulator(emulator_name(self._port))
        emulator.host_open()
        self.emulator = emulator
        self.is_open = True
        self._reconfigure_port()

    def close(self) -> None:
        self.is_open = False
        self.emulator = None

    def _reconfigure_port(self) -> None:
        if self.emulator is not None:
            self.emulator.set_line_settings(
                baudrate=self._baudrate, bytesize=self._bytesize, parity=self._parity,
                stopbits=self._stopbits,
            )  # fmt: skip

    def _device(self) -> P24Emulator:
        if not self.is_open or self.emulator is None:
            raise PortNotOpenError()
        return self.emulator

    @property
    def in_waiting(self) -> int:
        return self._device().host_in_waiting()

    def read(self, size: int = 1) -> bytes:
        return self._device().host_read(size, self._timeout)

    def write(self, data: bytes) -> int:
        payload = to_bytes(data)
        self._device().host_write(payload)
        return len(payload)

    def flush(self) -> None:
        self._device()

    def reset_input_buffer(self) -> None:
        self._device().host_reset_input()

    def reset_output_buffer(self) -> None:
        self._device()

    @property
    def out_waiting(self) -> int:
        self._device()
        return 0

    def cancel_read(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass
