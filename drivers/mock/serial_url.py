"""The pyserial port of an emulator: `serial.serial_for_url("mock-rehastim2://NAME?...")`.

pyserial 3.5 looks a URL scheme up as the module `<package>.protocol_<scheme>` for each package in
`serial.protocol_handler_packages`, with the scheme lower-cased and used verbatim, hyphen included:
"mock-rehastim2" needs a module named `protocol_mock-rehastim2`. That is not a valid identifier
for an `import` statement, but `importlib.import_module` (which pyserial uses) finds the file
`drivers/mock/protocol_mock-rehastim2.py` all the same. `register()` (run on `import drivers.mock`)
adds "drivers.mock" to the package list.

Opening NAME attaches to the emulator registered under NAME, creating a real-time one if none
exists (tests create theirs first with `create_emulator(NAME, clock=ManualClock())`). The query
sets the answer latency (`latency_from_query`); on an existing emulator it replaces its latency.
A bad URL is a SerialException naming the parameter and the value; the driver's "cannot open URL"
fault adds the URL.
"""

from __future__ import annotations

import math
import urllib.parse
from typing import Any, ClassVar

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from drivers.mock.emulator_base import Latency, Registry, SerialEmulator

QUERY_KEYS = ("latency_ms", "tail", "max_ms", "seed")
EXAMPLE_QUERY = "latency_ms=10-24&tail=0.01&max_ms=100&seed=3"
LATENCY_LIMIT_MS = 1000.0  # an answer later than a second is no latency any more but a fault


def register() -> None:
    """Make the `mock-*://` URLs openable with `serial.serial_for_url` (idempotent)."""
    if "drivers.mock" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("drivers.mock")


def parse_url(url: str, scheme: str) -> tuple[str, dict[str, str]]:
    """NAME and the query parameters of `scheme://NAME[?key=value&...]`."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != scheme or not parts.netloc or parts.path not in ("", "/"):
        raise SerialException(f"expected {scheme}://NAME or {scheme}://NAME?{EXAMPLE_QUERY}, "
                              f"got {url!r}")  # fmt: skip
    try:
        pairs = urllib.parse.parse_qsl(parts.query, keep_blank_values=True, strict_parsing=True)
    except ValueError:
        pairs = []
    if parts.query and not pairs:
        raise SerialException(f"the query must be key=value pairs joined by '&', as in "
                              f"?{EXAMPLE_QUERY}")  # fmt: skip
    params: dict[str, str] = {}
    for key, value in pairs:
        if key not in QUERY_KEYS:
            raise SerialException(f"unknown parameter {key!r} (known: {', '.join(QUERY_KEYS)})")
        if key in params:
            raise SerialException(f"{key} is given twice")
        params[key] = value
    return parts.netloc, params


def _ms(key: str, text: str, shown: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or not 0 <= value <= LATENCY_LIMIT_MS:
        raise SerialException(f"{key} must be milliseconds from 0 to {LATENCY_LIMIT_MS:.0f}, "
                              f"got {shown!r}")  # fmt: skip
    return value


def latency_from_query(params: dict[str, str], default: Latency) -> Latency | None:
    """The latency the query asks for, None if it names none. Keys not given keep the device's
    default, except that a single `latency_ms=A` (exactly A ms) has no slow tail unless `tail`
    is given; the slowest answer is at least the typical maximum.

    latency_ms=A-B  typical answer latency, uniform in A..B ms;  latency_ms=A  exactly A ms
    tail=P          probability (0..1) of a slow answer, uniform from B up to max_ms
    max_ms=M        the slowest answer [ms]
    seed=N          the seed of the draws (an integer >= 0): the same seed, the same latencies
    """
    if not params:
        return None
    lo, hi = default.typical_min_s * 1000, default.typical_max_s * 1000
    tail, top, seed = default.tail_probability, default.max_s * 1000, default.seed
    if "latency_ms" in params:
        text = params["latency_ms"]
        bounds = text.split("-")
        if len(bounds) > 2:
            raise SerialException(f"latency_ms must be A or A-B in ms, got {text!r}")
        lo, hi = (_ms("latency_ms", b, text) for b in (bounds[0], bounds[-1]))
        if lo > hi:
            raise SerialException(f"latency_ms {text!r}: the lower bound is above the upper")
        if len(bounds) == 1 and "tail" not in params:
            tail = 0.0
        top = max(top, hi)
    if "tail" in params:
        try:
            tail = float(params["tail"])
        except ValueError:
            tail = math.nan
        if not 0 <= tail <= 1:  # NaN fails too
            raise SerialException(f"tail must be a probability from 0 to 1, got "
                                  f"{params['tail']!r}")  # fmt: skip
    if "max_ms" in params:
        top = _ms("max_ms", params["max_ms"], params["max_ms"])
        if top < hi:
            raise SerialException(f"max_ms {params['max_ms']!r} is below the typical latency's "
                                  f"upper bound {hi:g} ms")  # fmt: skip
    if "seed" in params:
        text = params["seed"]
        if not (text.isascii() and text.isdigit()) or int(text) >= 2**32:
            raise SerialException(f"seed must be an integer from 0 to 2**32-1, got {text!r}")
        seed = int(text)
    return Latency(lo / 1000, hi / 1000, tail, top / 1000, seed)


def attach(registry: Registry[Any], url: str, scheme: str) -> Any:
    """The emulator a URL names, created on the real clock if there is none; a latency in the
    query is given to a new one and replaces an existing one's."""
    name, params = parse_url(url, scheme)
    latency = latency_from_query(params, registry.factory.DEFAULT_LATENCY)
    emulator, created = registry.get_or_create(name, **({} if latency is None else
                                                        {"latency": latency}))  # fmt: skip
    if latency is not None and not created:
        emulator.set_latency(latency)
    return emulator


class EmulatorSerial(SerialBase):
    """A port on an emulator; reads and writes go straight to the emulator. Subclasses set
    SCHEME and REGISTRY (the emulators their URLs name)."""

    SCHEME: ClassVar[str]
    REGISTRY: ClassVar[Registry[Any]]

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.emulator: SerialEmulator | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        emulator = attach(self.REGISTRY, self._port, self.SCHEME)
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

    def _device(self) -> SerialEmulator:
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
