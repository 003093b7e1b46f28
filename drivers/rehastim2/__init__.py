"""The HASOMED RehaStim2 over ScienceMode2: `driver` (the `RehaStim2` stimulator: modes, pacing,
sending, answer checks, keep-alive) and `link` (the serial link: port, packet numbers, answer
matching, and the driver's faults as ScienceMode2 names them). Its faults are drivers.errors."""

from drivers.rehastim2.driver import RehaStim2

__all__ = ["RehaStim2"]
