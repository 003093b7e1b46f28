"""The pyserial port of the RehaStim2 emulator: `serial.serial_for_url("mock-rehastim2://NAME")`.

pyserial 3.5 looks a URL scheme up as the module `<package>.protocol_<scheme>` for each package in
`serial.protocol_handler_packages`, with the scheme lower-cased and used verbatim, hyphen included:
"mock-rehastim2" needs a module named `protocol_mock-rehastim2`. That is not a valid identifier
for an `import` statement, but `importlib.import_module` (which pyserial uses) finds the file
`drivers/mock/protocol_mock-rehastim2.py` all the same. `register()` (run on `import drivers.mock`)
adds "drivers.mock" to the package list.

Opening NAME attaches to the emulator registered under NAME, creating a real-time one if none
exists (tests create theirs first with `create_emulator(NAME, clock=ManualClock())`).
"""

from __future__ import annotations

import urllib.parse

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from drivers.mock.rehastim2 import RehaStim2Emulator, get_or_create_emulator

SCHEME = "mock-rehastim2"


def register() -> None:
    """Make `mock-rehastim2://` URLs openable with `serial.serial_for_url` (idempotent)."""
    if "drivers.mock" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("drivers.mock")


def emulator_name(url: str) -> str:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != SCHEME or not parts.netloc or parts.path not in ("", "/"):
        raise SerialException(f"expected {SCHEME}://NAME, got {url!r}")
    return parts.netloc


class Serial(SerialBase):
    """A port on a RehaStim2 emulator; reads and writes go straight to the emulator."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.emulator: RehaStim2Emulator | None = None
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
                baudrate=self._baudrate,
                bytesize=self._bytesize,
                parity=self._parity,
                stopbits=self._stopbits,
            )

    def _device(self) -> RehaStim2Emulator:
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
