"""The CANopen encoder driver's SDO start sequence and the SDO answer pump of polled mode (see
drivers.can_encoder.driver; its faults are in drivers.errors).

`configure_node` runs on a canopen RemoteNode whose SDO answers are being delivered (by a Notifier
thread): NMT pre-operational first (a STOPPED node answers no SDO, CiA 301); 0x1000 must be a CiA
406 device; 0x1001 error register (an error raised while the node was STOPPED, which sends no EMCY,
shows only there); 0x1017 producer heartbeat, set to HEARTBEAT_MS when off (the heartbeat is how
a node that left OPERATIONAL is seen); 0x6001 and 0x6002 give the conversion (the device's own
scaling); TPDO1 communication and mapping are read with canopen's PDO support (event driven,
0x6004 as byte-aligned UNSIGNED32); the period goes to 0x6200 cyclic timer or 0x1800 sub 5 TPDO1
event timer ("auto": 0x6200 unless the node answers that it has no such object); NMT start; one
SDO read of 0x6004. That last read is a barrier: the node handles frames in order, so its answer
proves the start command was processed before this returns.
An SDO answer canopen cannot parse (CiA 301: always 8 bytes) is an EncoderConfigError, never a
bare struct.error.
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Literal, TypeVar

import can
import canopen
from canopen.sdo import SdoAbortedError, SdoCommunicationError
from canopen.sdo.base import SdoVariable

from drivers.errors import (
    CanLinkError,
    EncoderConfigError,
    EncoderNotResponding,
)
from protocols import cia406

T = TypeVar("T")
TimerChoice = Literal["auto", "cyclic_timer", "event_timer"]
TIMER_CHOICES = ("auto", "cyclic_timer", "event_timer")
ABORT_OBJECT_DOES_NOT_EXIST = 0x06020000
# Producer heartbeat set on a node that has none (0x1017 = 0, the EDS default): without it a
# node another master stops (or that leaves OPERATIONAL on its own) only goes quiet, and a
# STOPPED node answers no SDO (CiA 301), so nothing else would tell. 100 ms: a few frames a
# second, and the driver knows within a tenth of a second why the samples stopped.
HEARTBEAT_MS = 100
_TEMP_NOTIFIER_CYCLE = 0.005  # its stop() waits up to one cycle
# A USB-CAN adapter speaking SLCAN (CANable, CANUSB; python-can's interface "slcan", channel =
# its serial port): the adapter needs a bit rate before "O" opens it (Lawicel CANUSB manual),
# 500 kbit/s is the encoder's (its EDS lists 50-1000 kbit/s); a USB CDC adapter does not reset
# when the port opens, so python-can's 2 s wait after opening is not needed.
SLCAN_DEFAULTS: dict[str, object] = {"bitrate": 500_000, "sleep_after_open": 0.0}
# Polled mode drains the bus each sample; python-can's slcan ends every drain with one read of
# its serial timeout (default 1 ms): a sleep inside the loop's sample, where a SCHED_FIFO loop
# can lose its CPU to another task of its priority until that one yields (measured: samples
# 90-115 ms long on a machine with other real-time processes). So the drain does not wait
# (timeout 0), and only while canopen waits for an SDO answer does the short-lived reader wait
# 1 ms per read (else it would spin at the loop's priority). Nor does the drain end with a read
# of the empty port: it asks the port how much arrived first (driver.nothing_arrived; a read
# or select of an empty tty waits for the kernel's tty worker, 20-100 ms under real-time load).
SLCAN_POLLED_READ_TIMEOUT_S = 0.0
SLCAN_SDO_READ_TIMEOUT_S = 0.001


@dataclass(frozen=True)
class EncoderSetup:
    """What the start sequence established."""

    conversion: cia406.AngleConversion
    layout: cia406.PositionLayout
    tpdo_cob_id: int
    timer_object: str  # "0x6200" or "0x1800 sub 5"
    error_register: int | None = None  # 0x1001 when configured; None if the node refused it
    heartbeat_ms: int | None = None  # the node's producer heartbeat; None: it has none
    identity: dict[str, int] = field(default_factory=dict)  # 0x1018 as far as the node has it


def configure_node(
    node: canopen.RemoteNode,
    period_ms: int,
    timer: TimerChoice,
    *,
    zero_offset_rad: float,
    expected_units_per_rev: int | None = None,
) -> EncoderSetup:
    """The start sequence of the module doc; raises EncoderNotResponding, EncoderConfigError or
    CanLinkError."""
    try:
        return _configure(node, period_ms, timer, zero_offset_rad, expected_units_per_rev)
    except (can.CanError, OSError) as exc:
        raise CanLinkError(f"CAN link failed while configuring node {node.id}: {exc!r}") from exc


def _configure(
    node: canopen.RemoteNode,
    period_ms: int,
    timer: TimerChoice,
    zero_offset_rad: float,
    expected_units: int | None,
) -> EncoderSetup:
    sdo, nid = node.sdo, node.id
    node.nmt.state = "PRE-OPERATIONAL"
    device_type = _sdo(nid, lambda: sdo[cia406.OD_DEVICE_TYPE].raw, "0x1000")
    try:
        cia406.encoder_type(device_type)
    except cia406.Cia406Error as exc:
        raise EncoderConfigError(f"node {nid}: {exc}") from exc
    error_register = _error_register(node)
    identity = _identity(node)
    heartbeat_ms = _ensure_heartbeat(node)
    units = _sdo(nid, lambda: sdo[cia406.OD_UNITS_PER_REV].raw, "0x6001")
    total = _sdo(nid, lambda: sdo[cia406.OD_TOTAL_RANGE].raw, "0x6002")
    if expected_units is not None and units != expected_units:
        raise EncoderConfigError(
            f"node {nid} has {units} units per revolution, expected {expected_units}"
        )
    try:
        conversion = cia406.AngleConversion(units, zero_offset_rad, total)
    except ValueError as exc:
        raise EncoderConfigError(f"node {nid} scaling: {exc}") from exc

    tpdo = node.tpdo[1]
    _sdo(nid, tpdo.read, "TPDO1 0x1800/0x1A00")
    if not tpdo.enabled:
        raise EncoderConfigError(f"node {nid}: TPDO1 is disabled (0x1800 sub 1)")
    if tpdo.trans_type not in (254, 255):
        raise EncoderConfigError(
            f"node {nid}: TPDO1 transmission type {tpdo.trans_type} is not event driven "
            "(254/255); SYNC-driven transmission is not supported"
        )
    try:
        layout = cia406.locate_position([(v.index, v.subindex, v.length) for v in tpdo.map])
    except cia406.MappingError as exc:
        raise EncoderConfigError(f"node {nid} TPDO1 mapping: {exc}") from exc

    timer_object = _write_period(node, period_ms, timer)
    node.nmt.state = "OPERATIONAL"
    _sdo(nid, lambda: sdo[cia406.OD_POSITION].raw, "0x6004 (start barrier)")
    return EncoderSetup(
        conversion, layout, tpdo.cob_id, timer_object, error_register, heartbeat_ms, identity
    )


IDENTITY_SUBS = {1: "vendor_id", 2: "product_code", 3: "revision", 4: "serial_number"}


def _identity(node: canopen.RemoteNode) -> dict[str, int]:
    """The identity object 0x1018 (CiA 301: sub 1 vendor id mandatory, 2-4 optional), for the
    session's record; what the node refuses is left out, and a node that stops answering here
    is found by the next mandatory read."""
    out: dict[str, int] = {}
    for sub, name in IDENTITY_SUBS.items():
        try:
            out[name] = int.from_bytes(node.sdo.upload(0x1018, sub)[:4], "little")
        except (SdoAbortedError, struct.error, ValueError):  # not there, or not readable
            continue
        except SdoCommunicationError:
            break
    return out


def _error_register(node: canopen.RemoteNode) -> int | None:
    """0x1001 (CiA 301, mandatory; read by index, so an EDS without it does not matter). An
    error raised while the node was STOPPED is only here: no EMCY is sent in that state."""
    try:
        data = _sdo(node.id, lambda: node.sdo.upload(cia406.OD_ERROR_REGISTER, 0), "0x1001")
    except EncoderConfigError:  # refused (a node short of CiA 301): no error is known
        return None
    return data[0] if data else None


def _ensure_heartbeat(node: canopen.RemoteNode) -> int | None:
    """The node's producer heartbeat 0x1017 [ms] (by index: an EDS without it does not
    matter); HEARTBEAT_MS written when it is 0. None when the node has none and refuses one:
    then stale samples are the only sign of a node that left OPERATIONAL."""
    index = cia406.OD_PRODUCER_HEARTBEAT
    try:
        ms = int.from_bytes(_sdo(node.id, lambda: node.sdo.upload(index, 0), "0x1017"), "little")
        if ms:
            return ms
        payload = HEARTBEAT_MS.to_bytes(2, "little")
        _sdo(node.id, lambda: node.sdo.download(index, 0, payload), "write 0x1017")
    except EncoderConfigError:  # refused or no such object: a node without heartbeat
        return None
    return HEARTBEAT_MS


def _write_period(node: canopen.RemoteNode, ms: int, timer: TimerChoice) -> str:
    sdo = node.sdo
    if timer in ("auto", "cyclic_timer"):
        try:
            _sdo(node.id, lambda: _set_raw(sdo[cia406.OD_CYCLIC_TIMER], ms), "write 0x6200")
            return "0x6200"
        except EncoderConfigError as exc:
            cause = exc.__cause__
            missing = (
                isinstance(cause, SdoAbortedError) and cause.code == ABORT_OBJECT_DOES_NOT_EXIST
            )
            if timer == "cyclic_timer" or not missing:
                raise
    event_timer = sdo[cia406.OD_TPDO1_COMM][cia406.SUB_EVENT_TIMER]
    _sdo(node.id, lambda: _set_raw(event_timer, ms), "write 0x1800 sub 5")
    return "0x1800 sub 5"


@contextlib.contextmanager
def sdo_pump(
    bus: can.BusABC,
    listeners: list[can.Listener],
    on_link_error: Callable[[BaseException], None],
) -> Iterator[None]:
    """Polled mode: a short-lived Notifier delivers SDO answers while canopen's client blocks
    for them; an slcan port reads with a 1 ms timeout meanwhile (SLCAN_SDO_READ_TIMEOUT_S)."""
    port = getattr(bus, "serialPortOrig", None)  # slcan: its serial port
    polled_timeout = getattr(port, "timeout", None)
    if port is not None:
        port.timeout = SLCAN_SDO_READ_TIMEOUT_S
    notifier = can.Notifier(bus, listeners, _TEMP_NOTIFIER_CYCLE)
    try:
        yield
    finally:
        notifier.stop(1.0)
        if port is not None:
            port.timeout = polled_timeout
        if notifier.exception is not None:
            on_link_error(notifier.exception)


def _set_raw(variable: SdoVariable, value: int) -> None:
    variable.raw = value


def _sdo(node_id: int, action: Callable[[], T], what: str) -> T:
    """Run one canopen SDO action, turning its errors into sensor faults."""
    try:
        return action()
    except SdoCommunicationError as exc:
        raise EncoderNotResponding(f"node {node_id} did not answer SDO {what}: {exc}") from exc
    except SdoAbortedError as exc:
        raise EncoderConfigError(f"node {node_id} refused SDO {what}: {exc}") from exc
    except (struct.error, ValueError, KeyError) as exc:  # an answer canopen cannot parse
        raise EncoderConfigError(
            f"node {node_id} sent a malformed SDO answer to {what}: {exc!r}"
        ) from exc
