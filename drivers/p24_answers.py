"""How the P24 driver reads the device: answers nobody waited for (updates, polls, the
emergency stop), the per-channel status of Ml_Get_Current_Data, refusals, as typed faults.

A mixin of `drivers.p24.P24` (split out for size); it uses the driver's state. Channel states
from the vendor's smpt_ml_definitions_data_types.h, results from smpt_definitions_data_types.h.
"""

from __future__ import annotations

from typing import Any

from drivers.p24_faults import (
    P24Fault,
    StimulationErrorFault,
    StimulatorNack,
    StimulatorProtocolError,
    StimulatorReset,
)
from protocols import sciencemode4 as sm4

_CHANNEL_FAULTS = (
    sm4.ChannelState.ELECTRODE_ERROR,
    sm4.ChannelState.TIMEOUT_ERROR,
    sm4.ChannelState.LOW_CURRENT_ERROR,
)
_RESULT_STATE = {
    sm4.Result.ELECTRODE_ERROR: sm4.ChannelState.ELECTRODE_ERROR,
    sm4.Result.PULSE_LOW_CURRENT_ERROR: sm4.ChannelState.LOW_CURRENT_ERROR,
    sm4.Result.PULSE_TIMEOUT_ERROR: sm4.ChannelState.TIMEOUT_ERROR,
}


class P24Answers:
    """Answer handling of the P24 driver (mixin)."""

    _state: Any
    _reporter: Any
    _estopped: bool
    _epoch: int
    _poll_epoch: dict[int, int]
    _stim_by_pkt: dict[int, Any]
    _reported: dict[int, int]
    initialised: bool

    def _on_other(self, message: object) -> None:
        """Unsolicited packets and late answers (of a packet already timed out)."""
        if isinstance(message, sm4.GeneralError):
            meaning = sm4.result_meaning(message.result)
            self._report(
                StimulatorProtocolError(f"device general error {message.result}: {meaning}")
            )

    def _on_answer(self, pkt: int, command: int, message: Any) -> None:
        """The answer to an update, poll or emergency stop that nobody waited for."""
        if isinstance(message, sm4.UnknownCmd):
            self._report(StimulatorProtocolError(f"device does not know command {command}"))
        elif not message.ok:
            with self._state:
                # "not initialised" is news only while the driver thinks it is initialised
                fresh = not (
                    message.result == sm4.Result.NOT_INITIALIZED_ERROR and not self.initialised
                )
            if fresh:
                self._report(self._refusal(command, pkt, message.result))
        elif isinstance(message, sm4.MlGetCurrentDataAck):
            with self._state:
                current = self._poll_epoch.pop(pkt, None) == self._epoch
            self._on_status(message, current)
        elif command == sm4.Command.ML_UPDATE:
            with self._state:
                stim = self._stim_by_pkt.pop(pkt, None)
                if stim is not None and not self._estopped and self.initialised:
                    self._acked = stim

    def _on_status(self, status: sm4.MlGetCurrentDataAck, current: bool) -> None:
        """`current`: no update or stop was sent since the poll, so the running flags
        describe what the driver asked for (channel errors count whenever they come)."""
        self.last_status = status
        faults = []
        with self._state:
            for ch, state in status.faults().items():
                if state in _CHANNEL_FAULTS and self._reported.get(ch) != state:
                    self._reported[ch] = state
                    faults.append(StimulationErrorFault(ch, state))
            stopped = current and self._running and not status.stimulating and not faults
            if faults or stopped:
                self._running, self.initialised, self._sent = False, False, None
                self._acked = None
        for fault in faults:
            self._report(fault)
        if stopped:
            self._report(StimulatorReset("the device stopped stimulating by itself"))

    def _refusal(self, command: int, pkt: int, result: int) -> P24Fault:
        if result == sm4.Result.NOT_INITIALIZED_ERROR:
            with self._state:
                self.initialised, self._running, self._sent = False, False, None
                self._acked = None
            return StimulatorReset(
                f"{sm4.Command(command).name} refused: the device is not initialised "
                "(it restarted, or stopped because it was not polled)"
            )
        if result in _RESULT_STATE:
            with self._state:
                self.initialised, self._running, self._acked = False, False, None
            return StimulationErrorFault(0, _RESULT_STATE[result])
        return StimulatorNack(command, pkt, result)

    def _report(self, fault: P24Fault, pending: bool = True) -> None:
        self._reporter.report(fault, pending)
