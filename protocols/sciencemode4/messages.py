"""ScienceMode4 typed messages: the general level, the answers, and the registry (pure).

Every message is a frozen dataclass with `COMMAND`, `to_payload()` and `from_payload()`,
validated when built (ParameterError names the value); the mid-level ones are in
`protocols.sciencemode4.midlevel`, the numbers and limits in `protocols.sciencemode4.params`.
Layouts from the vendor's C library (smpt_packet_client.c, smpt_definitions_data_types.h):
answers are the request's command + 1, carry its packet number, and begin with an unsigned
result byte (0 successful). Project choices where the library is silent: General_Error and
Unknown_Cmd carry one result byte; Get_Device_Id answers 10 ASCII characters, NUL padded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from protocols.sciencemode4.midlevel import (
    MlGetCurrentData,
    MlGetCurrentDataAck,
    MlInit,
    MlUpdate,
)
from protocols.sciencemode4.params import (
    DEVICE_ID_LENGTH,
    Command,
    Empty,
    ParameterError,
    Result,
    ResultAck,
    UnsupportedCommand,
    check_int,
    expect_length,
)


@dataclass(frozen=True)
class GetDeviceIdAck:
    COMMAND: ClassVar[int] = Command.GET_DEVICE_ID_ACK
    result: int = Result.SUCCESSFUL
    device_id: str = ""

    def __post_init__(self) -> None:
        check_int("result", self.result, 0, 255)
        if not self.device_id.isascii() or len(self.device_id) > DEVICE_ID_LENGTH:
            raise ParameterError("device_id", self.device_id, "at most 10 ASCII characters")

    def to_payload(self) -> bytes:
        if self.result:
            return bytes((self.result,))
        return bytes((self.result,)) + self.device_id.encode().ljust(DEVICE_ID_LENGTH, b"\0")

    @classmethod
    def from_payload(cls, payload: bytes) -> GetDeviceIdAck:
        expect_length(cls, payload, 1, exact=False)
        if payload[0]:
            return cls(payload[0])
        expect_length(cls, payload, 1 + DEVICE_ID_LENGTH)
        text = payload[1:].split(b"\0", 1)[0]
        return cls(0, text.decode("ascii", errors="replace").replace("\ufffd", "?"))


@dataclass(frozen=True)
class GetVersionMainAck:
    """Firmware and ScienceMode versions, each (major, minor, revision)."""

    COMMAND: ClassVar[int] = Command.GET_VERSION_MAIN_ACK
    result: int = Result.SUCCESSFUL
    firmware: tuple[int, int, int] = (0, 0, 0)
    sciencemode: tuple[int, int, int] = (0, 0, 0)

    def __post_init__(self) -> None:
        check_int("result", self.result, 0, 255)
        for v in (*self.firmware, *self.sciencemode):
            check_int("version number", v, 0, 255)

    @property
    def firmware_text(self) -> str:
        return ".".join(str(v) for v in self.firmware)

    def to_payload(self) -> bytes:
        if self.result:
            return bytes((self.result,))
        return bytes((self.result, *self.firmware, *self.sciencemode))

    @classmethod
    def from_payload(cls, payload: bytes) -> GetVersionMainAck:
        expect_length(cls, payload, 1, exact=False)
        if payload[0]:
            return cls(payload[0])
        expect_length(cls, payload, 7)
        return cls(0, tuple(payload[1:4]), tuple(payload[4:7]))  # type: ignore[arg-type]


class MlInitAck(ResultAck):
    COMMAND: ClassVar[int] = Command.ML_INIT_ACK


class MlUpdateAck(ResultAck):
    COMMAND: ClassVar[int] = Command.ML_UPDATE_ACK


class MlStopAck(ResultAck):
    COMMAND: ClassVar[int] = Command.ML_STOP_ACK


class GeneralError(ResultAck):
    """Device -> PC, unsolicited."""

    COMMAND: ClassVar[int] = Command.GENERAL_ERROR


class UnknownCmd(ResultAck):
    """Device -> PC: the command number was not valid (echoes the packet number)."""

    COMMAND: ClassVar[int] = Command.UNKNOWN_CMD


class MlStop(Empty):
    """Mid level off: stimulation stops, high voltage off (40 ms); Ml_Init is needed again."""

    COMMAND: ClassVar[int] = Command.ML_STOP


class GetDeviceId(Empty):
    COMMAND: ClassVar[int] = Command.GET_DEVICE_ID


class GetVersionMain(Empty):
    COMMAND: ClassVar[int] = Command.GET_VERSION_MAIN


MESSAGE_TYPES: dict[int, type] = {
    cls.COMMAND: cls
    for cls in (
        MlInit, MlInitAck, MlUpdate, MlUpdateAck, MlStop, MlStopAck, MlGetCurrentData,
        MlGetCurrentDataAck, GetVersionMain, GetVersionMainAck, GetDeviceId, GetDeviceIdAck,
        GeneralError, UnknownCmd,
    )
}  # fmt: skip
ACK_FOR = {
    c: c + 1
    for c in (Command.ML_INIT, Command.ML_UPDATE, Command.ML_STOP, Command.ML_GET_CURRENT_DATA,
              Command.GET_VERSION_MAIN, Command.GET_DEVICE_ID)
}  # fmt: skip


def decode_message(frame: object) -> object:
    """The typed message of a decoded frame (anything with .command and .payload)."""
    cls = MESSAGE_TYPES.get(frame.command)  # type: ignore[attr-defined]
    if cls is None:
        raise UnsupportedCommand(frame.command)  # type: ignore[attr-defined]
    return cls.from_payload(frame.payload)  # type: ignore[attr-defined]
