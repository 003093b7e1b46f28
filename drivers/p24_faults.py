"""Typed faults of the P24 / RehaMove3 driver (all `drivers.base.StimulatorFault`).

The class names are the RehaStim2 driver's (StimulationErrorFault, StimulatorLinkLost,
StimulatorNack, StimulatorTimeout, StimulatorReset, ...), so the session names a fault the same
way whichever stimulator raised it; nothing here imports the RehaStim2 driver.
"""

from __future__ import annotations

from drivers.base import LinkLost, StimulatorFault
from protocols import sciencemode4 as sm4


class P24Fault(StimulatorFault):
    """Base of every P24 fault. `time` is the driver clock when it was detected."""


def _command_name(command: int) -> str:
    try:
        return sm4.Command(command).name
    except ValueError:
        return f"command {command}"


class StimulatorNack(P24Fault):
    """The device answered a command with a result other than successful."""

    def __init__(self, command: int, packet_number: int, result: int) -> None:
        super().__init__(
            f"{_command_name(command)} (packet {packet_number}) refused: result {result} "
            f"({sm4.result_meaning(result)})"
        )
        self.command, self.packet_number, self.result = command, packet_number, result


class StimulatorTimeout(P24Fault):
    def __init__(self, command: int, packet_number: int, timeout_s: float) -> None:
        super().__init__(
            f"no answer to {_command_name(command)} (packet {packet_number}) "
            f"within {timeout_s * 1000:.0f} ms"
        )
        self.command, self.packet_number, self.timeout_s = command, packet_number, timeout_s


class StimulationErrorFault(P24Fault):
    """A channel reported an error state (electrode error, low current, timeout); with
    stop_all_channels_on_error the device has stopped every channel."""

    def __init__(self, channel: int, state: int) -> None:
        where = f"channel {channel}: " if channel else ""  # 0: a refused command, no channel
        super().__init__(f"{where}{sm4.state_meaning(state)}; stimulation stopped")
        self.channel, self.state = channel, state
        self.code = state


class StimulatorLinkLost(P24Fault, LinkLost):
    """The serial port vanished or failed. Persistent. The device stops by itself when it is
    not polled for 2 s (Ml_Get_Current_Data keep-alive)."""


class StimulatorReset(P24Fault):
    """The device is no longer initialised (it restarted, or stopped because it was not
    polled): stimulation has stopped; configure() again before update()."""


class StimulatorProtocolError(P24Fault):
    """An answer that does not fit: unknown command, malformed payload, General_Error."""


class StimulatorUsageError(RuntimeError):
    """A call the driver's state does not allow (not connected, closed): a programming error."""
