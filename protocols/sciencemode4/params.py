"""ScienceMode4 numbers: command and result codes, channel states, limits, codec errors (pure).

From the vendor's C library (smpt_definitions_data_types.h, smpt_ml_definitions_data_types.h).
Exported by `protocols.sciencemode4`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar, Protocol

CHANNELS = tuple(range(1, 9))
POINTS_MAX = 16
POINT_TIME_MAX_US = 4095
POINT_TIME_MIN_US = 10  # "every value < 10 = 10 us": 1-9 are refused, 0 is a pause point
CURRENT_MAX_MA = 150.0
PERIOD_MIN_MS = 0.5
PERIOD_MAX_MS = 16383.0
DEVICE_ID_LENGTH = 10


class Command(IntEnum):
    ML_INIT = 30
    ML_INIT_ACK = 31
    ML_UPDATE = 32
    ML_UPDATE_ACK = 33
    ML_STOP = 34
    ML_STOP_ACK = 35
    ML_GET_CURRENT_DATA = 36
    ML_GET_CURRENT_DATA_ACK = 37
    GET_VERSION_MAIN = 50
    GET_VERSION_MAIN_ACK = 51
    GET_DEVICE_ID = 52
    GET_DEVICE_ID_ACK = 53
    GENERAL_ERROR = 66
    UNKNOWN_CMD = 67


class Result(IntEnum):
    SUCCESSFUL = 0
    TRANSFER_ERROR = 1
    PARAMETER_ERROR = 2
    PROTOCOL_ERROR = 3
    UC_STIM_TIMEOUT_ERROR = 4
    NOT_INITIALIZED_ERROR = 7
    HV_ERROR = 8
    ELECTRODE_ERROR = 10
    INVALID_CMD_ERROR = 11
    PULSE_TIMEOUT_ERROR = 16
    PULSE_LOW_CURRENT_ERROR = 28


class ChannelState(IntEnum):
    OK = 0
    ELECTRODE_ERROR = 1
    TIMEOUT_ERROR = 2
    LOW_CURRENT_ERROR = 3


class DataSelection(IntEnum):
    STIMULATION = 2
    STIMULATION_EIGHT_CHANNELS = 3
    CHANNELS = 4


_RESULT_MEANING = {
    0: "successful",
    1: "transfer error (checksum or length)",
    2: "parameter error",
    3: "protocol version not supported",
    4: "internal stimulation timeout",
    7: "not initialised",
    8: "high-voltage error",
    10: "electrode error",
    11: "invalid command",
    16: "pulse timeout",
    28: "pulse current too low",
}
_STATE_MEANING = {
    0: "ok",
    1: "electrode error (the measured load says the electrode came off)",
    2: "timeout error (the pulse period cannot be achieved)",
    3: "low current error (the selected current cannot be reached)",
}


def result_meaning(result: int) -> str:
    return _RESULT_MEANING.get(result, f"result {result}")


def state_meaning(state: int) -> str:
    return _STATE_MEANING.get(state, f"channel state {state}")


class ProtocolError(ValueError):
    """Base of every ScienceMode4 codec error."""


class ParameterError(ProtocolError):
    def __init__(self, parameter: str, value: object, allowed: str) -> None:
        super().__init__(f"{parameter} = {value!r} is not allowed: {allowed}")
        self.parameter, self.value, self.allowed = parameter, value, allowed


class MalformedPayload(ProtocolError):
    def __init__(self, command: int, payload: bytes, reason: str) -> None:
        super().__init__(f"command {command}: malformed payload {payload.hex(' ')}: {reason}")
        self.command, self.payload = command, payload


class UnsupportedCommand(ProtocolError):
    def __init__(self, command: int) -> None:
        super().__init__(f"command {command} is not supported by this codec")
        self.command = command


def check_int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ParameterError(name, value, f"an integer in {lo}-{hi}")
    return value


class Message(Protocol):
    COMMAND: ClassVar[int]

    def to_payload(self) -> bytes: ...


def expect_length(cls: type, payload: bytes, n: int, exact: bool = True) -> None:
    if len(payload) < n or (exact and len(payload) != n):
        want = f"{n}" if exact else f"at least {n}"
        raise MalformedPayload(cls.COMMAND, payload, f"{len(payload)} bytes, expected {want}")  # type: ignore[attr-defined]


@dataclass(frozen=True)
class Empty:
    COMMAND: ClassVar[int] = -1

    def to_payload(self) -> bytes:
        return b""

    @classmethod
    def from_payload(cls, payload: bytes) -> Empty:
        expect_length(cls, payload, 0)
        return cls()


@dataclass(frozen=True)
class ResultAck:
    """An answer carrying only its result byte."""

    COMMAND: ClassVar[int] = -1
    result: int = Result.SUCCESSFUL

    def __post_init__(self) -> None:
        check_int("result", self.result, 0, 255)

    @property
    def ok(self) -> bool:
        return self.result == Result.SUCCESSFUL

    def to_payload(self) -> bytes:
        return bytes((self.result,))

    @classmethod
    def from_payload(cls, payload: bytes) -> ResultAck:
        expect_length(cls, payload, 1)
        return cls(payload[0])
