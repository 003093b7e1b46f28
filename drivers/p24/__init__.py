"""The HASOMED RehaStim P24 / RehaMove3 over ScienceMode4 (mid level): `driver` (the `P24`
stimulator: set-up, paced updates, keep-alive polls, answer checks) and `link` (the serial link:
port, packet numbers, answer matching, and the driver's faults as ScienceMode4 names them). Its
faults are drivers.errors."""

from drivers.p24.driver import P24

__all__ = ["P24"]
