"""Typed faults of the RehaStim2 driver (all `drivers.base.StimulatorFault`)."""

from __future__ import annotations

from drivers.base import StimulatorFault
from protocols import sciencemode2 as sm2


class RehaStim2Fault(StimulatorFault):
    """Base of every RehaStim2 fault. `time` is the driver clock when it was detected."""


class StimulatorNack(RehaStim2Fault):
    """The device answered a command with a negative result (see protocols Result)."""

    def __init__(self, command: int, packet_number: int, result: int) -> None:
        name = _command_name(command)
        super().__init__(
            f"{name} (packet {packet_number}) refused: result {result} "
            f"({sm2.result_meaning(result)})"
        )
        self.command, self.packet_number, self.result = command, packet_number, result


class StimulatorTimeout(RehaStim2Fault):
    """No answer to a command within the answer timeout."""

    def __init__(self, command: int, packet_number: int, timeout_s: float) -> None:
        super().__init__(
            f"no answer to {_command_name(command)} (packet {packet_number}) "
            f"within {timeout_s * 1000:.0f} ms"
        )
        self.command, self.packet_number, self.timeout_s = command, packet_number, timeout_s


class StimulationErrorFault(RehaStim2Fault):
    """The device reported a StimulationError; it has stopped and is back in start mode."""

    def __init__(self, code: int) -> None:
        super().__init__(f"device stimulation error {code}: {sm2.error_meaning(code)}")
        self.code = code


class StimulatorLinkLost(RehaStim2Fault):
    """The serial port vanished or failed (USB pulled, device off). Persistent: every later call
    raises it. The device's own watchdog stops stimulation within 1.2 s of the last packet."""


class StimulatorReset(RehaStim2Fault):
    """The device sent Init again: its watchdog expired or it restarted; stimulation stopped.
    The driver has answered the Init; configure() again before update()."""


class StimulatorProtocolError(RehaStim2Fault):
    """An answer that does not fit: unknown command, malformed payload, incompatible version,
    or a stimulation mode other than the one the driver expects."""


class StimulatorDisarmed(RehaStim2Fault):
    """An update after a stop or e-stop, before the driver was re-armed (configure() or arm()
    at the start of a trial): refused, nothing sent. Defence in depth behind the session."""


class StimulatorUsageError(RuntimeError):
    """A call the driver's state does not allow (not connected, closed): a programming error."""


def _command_name(command: int) -> str:
    try:
        return sm2.Command(command).name
    except ValueError:
        return f"command {command}"
