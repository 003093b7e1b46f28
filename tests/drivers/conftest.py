"""What the RehaStim2 driver tests share: a simulated clock, an emulator without answer latency
(each test that times answers sets its own), the driver connected to it, and its faults."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

import drivers.mock  # noqa: F401  (registers mock-rehastim2://)
from drivers.base import ManualClock
from drivers.errors import StimulatorFault
from drivers.mock.emulator_base import Latency
from drivers.mock.rehastim2 import RehaStim2Emulator, remove_emulator
from drivers.rehastim2 import RehaStim2
from tests.drivers.rehastim2_wire import new_emulator


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock(100.0)


@pytest.fixture
def emulator(clock: ManualClock) -> Iterator[RehaStim2Emulator]:
    emu = new_emulator(clock, Latency.none())
    yield emu
    remove_emulator(emu.name)


@pytest.fixture
def faults() -> list[StimulatorFault]:
    return []


@pytest.fixture
def driver(
    emulator: RehaStim2Emulator, clock: ManualClock, faults: list[StimulatorFault]
) -> Iterator[RehaStim2]:
    drv = RehaStim2(f"mock-rehastim2://{emulator.name}", clock, on_fault=faults.append)
    drv.connect()
    yield drv
    drv.close()
