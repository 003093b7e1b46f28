"""An emulated SLCAN (Lawicel ASCII) USB-CAN adapter on a pseudo-terminal.

A CANUSB / CANable-style adapter seen from the host is a serial port speaking the Lawicel ASCII
protocol; on its other side is the CAN bus. Here the pty is the serial port (as in
`drivers.mock.pty_bridge`) and the bus is a python-can bus (default: the in-process virtual bus
that an `EncoderEmulator` sits on), so a host in ANOTHER process reaches the emulated encoder
through python-can's own `interface="slcan"` (can/interfaces/slcan.py is the host side's
reference) and the real `CanEncoder` driver.

The commands answered, as the LAWICEL CANUSB manual's "ASCII command set" lists them (every
command ends with CR; the answer is CR for OK, BEL (0x07) for an error):
- `Sn` (n = 0-8: 10, 20, 50, 100, 125, 250, 500, 800 kbit/s, 1 Mbit/s) and `sxxyy` (BTR0/BTR1):
  set the bit rate; only while the channel is closed, else BEL.
- `O`: open the channel (normal mode), `L`: open it listen-only; only when a bit rate was set
  and the channel is closed, else BEL. `C`: close it; only when open, else BEL.
- `tiiildd..` / `Tiiiiiiiildd..` / `riiil` / `Riiiiiiiil`: transmit a standard / extended data
  frame or remote frame; only while open (not listen-only); answered `z` CR (standard) or `Z`
  CR (extended), BEL when closed or malformed.
- `V`: version `Vhhss` CR; `N`: serial number `Nxxxx` CR; `F`: status flags `Fxx` CR (bit 0
  receive FIFO full, bit 3 data overrun; reading clears them); `Zn`: timestamps off/on (only
  off is emulated: frames carry no timestamp, answered CR for Z0, BEL for Z1); `Mxxxxxxxx` /
  `mxxxxxxxx`: acceptance code / mask (accepted while closed, all frames still pass).
- A bare CR (hosts send some to clear the adapter's line buffer) is answered CR; anything else
  BEL.
Received bus frames are sent to the host only while the channel is open, as `tiiildd..` CR
(`T...` for extended ids, `r`/`R` for remote frames). Output is whole lines: when the host does
not read and the pty buffer is full, the adapter's FIFO (FIFO_FRAMES) holds frames, then new
frames are dropped whole and flags bits 0 and 3 set (a real adapter overflows the same way);
never half a line, which the host would parse into a wrong frame. A host may close the port and
another open it again (`drivers.mock.pty_port`); the adapter stays powered meanwhile, so its
state (bit rate, an open channel, lines the last host did not read) stays as it was, as a USB
adapter's does while plugged in; python-can sends `C` (close) first. POSIX only.
"""

from __future__ import annotations

import collections
import os
import select
import threading

import can

from drivers.mock.pty_port import PtyPort

POLL_S = 0.005
FIFO_FRAMES = 64  # adapter-side receive FIFO towards the host
BITRATES = {f"S{i}": r for i, r in enumerate((10_000, 20_000, 50_000, 100_000, 125_000,
                                               250_000, 500_000, 800_000, 1_000_000))}  # fmt: skip
VERSION = "V1013"  # hardware 1.0, software 1.3 (python-can's get_version reads hh, ss)
SERIAL = "NFE01"
OK, ERROR = b"\r", b"\a"
FLAG_RX_FULL, FLAG_OVERRUN = 0x01, 0x08


def frame_line(msg: can.Message) -> bytes:
    """A received frame as the adapter sends it to the host (no timestamp, Z0)."""
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    data = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return (head + data).encode() + OK


def parse_frame(line: str) -> can.Message | None:
    """A host's transmit command (`t`, `T`, `r`, `R`) as a frame; None when malformed."""
    kind = line[:1]
    extended = kind in ("T", "R")
    id_len = 8 if extended else 3
    id_text, dlc_text = line[1 : 1 + id_len], line[1 + id_len : 2 + id_len]
    # Exactly id_len ASCII hex digits and one ASCII digit: int() would also take spaces,
    # "_" and non-ASCII digits, which the adapter's command parser does not.
    if len(id_text) != id_len or not _is_hex(id_text):
        return None
    if len(dlc_text) != 1 or dlc_text not in "012345678":
        return None
    can_id, dlc = int(id_text, 16), int(dlc_text)
    if can_id > (0x1FFFFFFF if extended else 0x7FF):
        return None
    if kind in ("r", "R"):
        if len(line) != 2 + id_len:
            return None
        return can.Message(
            arbitration_id=can_id, is_extended_id=extended, is_remote_frame=True, dlc=dlc
        )
    hexdata = line[2 + id_len :]
    if len(hexdata) != 2 * dlc or not _is_hex(hexdata, empty=True):
        return None
    try:
        data = bytes.fromhex(hexdata)
    except ValueError:
        return None
    return can.Message(arbitration_id=can_id, is_extended_id=extended, data=data)


class SlcanAdapter:
    """The adapter: the pty's slave path is the host's serial port (`start()` returns it);
    frames go between the host and python-can `interface`/`channel` (the emulated bus)."""

    def __init__(self, channel: str, *, interface: str = "virtual") -> None:
        self._bus = can.Bus(interface=interface, channel=channel)
        self.port: PtyPort | None = None
        self._master: int | None = None
        self._path: str | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._out_lock = threading.Lock()
        self._out = bytearray()  # bytes of whole lines not yet taken by the pty
        self._fifo: collections.deque[bytes] = collections.deque()
        self.bitrate: int | None = None
        self.is_open = False
        self.listen_only = False
        self.flags = 0
        self.frames_to_host = 0
        self.frames_from_host = 0
        self.frames_dropped = 0
        self.errors = 0  # BEL answers
        self.commands: list[str] = []  # what the host sent, in order (without the CR)

    @property
    def path(self) -> str:
        if self._path is None:
            raise RuntimeError("the adapter is not started")
        return self._path

    def start(self) -> str:
        if self._threads:
            raise RuntimeError("the adapter is already started")
        self.port = PtyPort()
        self._master, self._path = self.port.fd, self.port.path
        for target, name in ((self._host_side, "slcan-host"), (self._bus_side, "slcan-bus")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self._path

    def unplug(self) -> None:
        """The adapter vanishes (USB pulled): the host's port hangs up."""
        self._stop.set()
        self._master = None
        if self.port is not None:
            self.port.close()

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        self.unplug()
        self._bus.shutdown()

    def __enter__(self) -> SlcanAdapter:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- the host's commands ------------------------------------------------------------------
    def handle(self, line: str) -> bytes:
        """One command line (without its CR) -> the answer bytes."""
        self.commands.append(line)
        cmd = line[:1]
        if line == "":
            return OK
        if cmd in ("t", "T", "r", "R"):
            msg = parse_frame(line)
            if msg is None or not self.is_open or self.listen_only:
                return self._error()
            self._bus.send(msg)
            self.frames_from_host += 1
            return (b"Z" if msg.is_extended_id else b"z") + OK
        if cmd == "S" and line in BITRATES:
            return self._closed_only(lambda: setattr(self, "bitrate", BITRATES[line]))
        if cmd == "s" and len(line) == 5 and _is_hex(line[1:]):
            return self._closed_only(lambda: setattr(self, "bitrate", -int(line[1:], 16)))
        if line in ("O", "L"):
            if self.is_open or self.bitrate is None:
                return self._error()
            with self._out_lock:
                self._fifo.clear()
            self.is_open, self.listen_only = True, line == "L"
            return OK
        if line == "C":
            if not self.is_open:
                return self._error()
            self.is_open = self.listen_only = False
            return OK
        if line == "V":
            return VERSION.encode() + OK
        if line == "N":
            return SERIAL.encode() + OK
        if line == "F":
            flags, self.flags = self.flags, 0
            return f"F{flags:02X}".encode() + OK
        if line == "Z0":
            return OK
        if cmd in ("M", "m") and len(line) == 9 and _is_hex(line[1:]):
            return self._closed_only(lambda: None)
        return self._error()

    def _closed_only(self, action) -> bytes:
        if self.is_open:
            return self._error()
        action()
        return OK

    def _error(self) -> bytes:
        self.errors += 1
        return ERROR

    # --- threads ------------------------------------------------------------------------------
    def _host_side(self) -> None:
        line = bytearray()
        while not self._stop.is_set():
            master = self._master
            if master is None or self.port is None:
                return
            self.port.keep_reopenable()  # the next host's open must succeed
            try:
                readable, _, _ = select.select([master], [], [], POLL_S)
            except (OSError, ValueError):
                return
            if readable:
                try:
                    data = os.read(master, 4096)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:
                    return
                for byte in data:
                    if byte == 0x0D:
                        answer = self.handle(line.decode("ascii", "replace"))
                        line.clear()
                        self._put(answer, frame=False)
                    elif len(line) < 64:  # the longest command is 26 characters
                        line.append(byte)
            self._flush()

    def _bus_side(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self._bus.recv(POLL_S * 10)
            except (can.CanError, OSError, ValueError):
                return
            if msg is not None and self.is_open and not msg.is_error_frame:
                self._put(frame_line(msg), frame=True)
            self._flush()

    def _put(self, data: bytes, *, frame: bool) -> None:
        with self._out_lock:
            if frame and len(self._fifo) >= FIFO_FRAMES:
                self.frames_dropped += 1
                self.flags |= FLAG_RX_FULL | FLAG_OVERRUN
                return
            self._fifo.append(data)
            if frame:
                self.frames_to_host += 1

    def _flush(self) -> None:
        with self._out_lock:
            master = self._master
            while master is not None and (self._out or self._fifo):
                if not self._out:
                    self._out += self._fifo.popleft()
                try:
                    n = os.write(master, self._out)
                except (BlockingIOError, InterruptedError):
                    return  # the host is not reading: whole lines wait in the FIFO
                except OSError:
                    return
                del self._out[:n]


_HEX = frozenset("0123456789abcdefABCDEF")


def _is_hex(text: str, empty: bool = False) -> bool:
    """ASCII hex digits only (no sign, space, "_" or other scripts' digits, which int(x, 16)
    accepts): what the adapter's parser reads as a number."""
    return (empty or bool(text)) and all(c in _HEX for c in text)
