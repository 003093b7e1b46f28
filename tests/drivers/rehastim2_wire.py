"""Helpers of the RehaStim2 driver tests: emulators by unique name, the driver on one, the
control loop's 10 ms periods, and raw frames written to the emulator as a host would."""

from __future__ import annotations

import itertools

from drivers.base import ManualClock
from drivers.mock.emulator_base import Latency
from drivers.mock.rehastim2 import RehaStim2Emulator, create_emulator
from drivers.rehastim2 import RehaStim2
from protocols import sciencemode2 as sm2

_names = itertools.count()


def new_emulator(clock: ManualClock, latency: Latency | None = None) -> RehaStim2Emulator:
    """An emulator of its own name (`latency` None: the vendor's answer latency)."""
    return create_emulator(f"rs2-test-{next(_names)}", clock=clock, latency=latency)


def connected_driver(emu: RehaStim2Emulator, clock: ManualClock, **kw: object) -> RehaStim2:
    drv = RehaStim2(f"mock-rehastim2://{emu.name}", clock, **kw)  # type: ignore[arg-type]
    drv.connect()
    return drv


def run(
    clock: ManualClock, emulator: RehaStim2Emulator, driver: RehaStim2 | None, s: float
) -> None:
    """Advance simulated time in 10 ms control periods, servicing driver and emulator."""
    for _ in range(round(s / 0.01)):
        clock.advance(0.01)
        if driver is not None:
            driver.service()
        emulator.poll()


def send(emu: RehaStim2Emulator, pkt: int, message: object) -> list[tuple[int, object]]:
    """Write one frame to the emulator as the host; the frames it answers."""
    emu.host_reset_input()
    emu.host_write(sm2.encode_message(pkt, message))  # type: ignore[arg-type]
    return [(f.packet_number, sm2.decode_message(f)) for f in sm2.StreamDecoder().feed(
        emu.host_read(1000))]  # fmt: skip


def handshake(emu: RehaStim2Emulator) -> None:
    """Acknowledge the emulator's latest Init as the host."""
    emu.host_write(sm2.encode_message(emu.sent(sm2.Command.INIT)[-1].packet_number, sm2.InitAck(0)))
    assert emu.acknowledged
