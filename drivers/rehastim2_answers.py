"""How the RehaStim2 driver reads the device: every answer checked against Figure 4 in answer
order, timeouts, and the frames nobody waits for (Init, StimulationError, strays).

A mixin of `drivers.rehastim2.RehaStim2` (split out for size); it uses the driver's state.
"""

from __future__ import annotations

from typing import Any

from drivers.rehastim2_faults import (
    RehaStim2Fault,
    StimulationErrorFault,
    StimulatorNack,
    StimulatorProtocolError,
    StimulatorReset,
    StimulatorTimeout,
)
from drivers.rehastim2_link import InFlight
from protocols import sciencemode2 as sm2

MODE = sm2.StimulationMode
CMD = sm2.Command
WAITED = object()  # InFlight.info of a command a blocking call waits for
RETRY = object()  # the outcome of a command answered -1 (transfer error) that is sent again
MAX_TRANSFER_RETRIES = 3  # -1 answers in a row that are retried before it is a fault
# Commands a line error does not end: sent again (update, stop) or asked again (keep-alive).
RETRIED = (CMD.START_CHANNEL_LIST_MODE, CMD.STOP_CHANNEL_LIST_MODE, CMD.GET_STIMULATION_MODE)
# The handshake (2.3, 5.3). Nothing confirms an InitAck: a lost one shows only as the device's
# Init again after InitRepetitionTime. So an Init read within INIT_CONFIRM_S of the one last
# answered, before the device has executed any command, is that handshake repeated, not a
# reset; after it the handshake stands. (A reset sends Init after the 1.2 s watchdog, 5.2.)
INIT_REPETITION_S = 0.5  # 2.3 InitRepetitionTime
MAX_RESPONSE_S = 0.1  # 2.3 MaxResponseTime: the slack allowed on the device's timing
INIT_CONFIRM_S = INIT_REPETITION_S + MAX_RESPONSE_S
MAX_INIT_REPEATS = 3  # InitAcks lost in a row before the link is called broken


class AnswerChecks:
    """Answer handling of the RehaStim2 driver (mixin)."""

    _state: Any
    _reporter: Any
    _link: Any
    _init_answered_at: float | None  # when the Init last answered was read; None: it stands

    # ---- answers and incoming frames -------------------------------------------------------
    def _on_answer(self, flight: InFlight, message: object) -> None:
        """An answer to a command in flight: check it against Figure 4, in answer order."""
        now = self.clock.now()
        fault: RehaStim2Fault | None = None
        with self._state:
            self.answer_latencies.append(now - flight.sent_at)
            result = getattr(message, "result", sm2.Result.OK)
            cmd = flight.command
            if isinstance(message, sm2.UnknownCommand):
                fault = StimulatorProtocolError(f"device does not know {message} (packet "
                                                f"{flight.pkt})")  # fmt: skip
            elif result == sm2.Result.BUSY and cmd in (
                CMD.START_CHANNEL_LIST_MODE,
                CMD.GET_STIMULATION_MODE,
            ):
                self.busy_answers += 1  # 5.1 -8: not executed; the newest value goes again,
                if self._sent == flight.info:  # the keep-alive asks again
                    self._sent = None
            elif self._retry_transfer_error(flight, result):
                message = RETRY  # 5.2/5.3: damaged on the line, not executed: sent again
            elif result != sm2.Result.OK:
                fault = StimulatorNack(cmd, flight.pkt, result)
                self._mode = self._planned = None
                self._armed = False
            elif cmd == CMD.GET_STIMULATION_MODE:
                self.transfer_errors_in_row = 0
                mode = message.mode  # type: ignore[attr-defined]
                if self._mode is not None and mode != self._mode:
                    fault = StimulatorProtocolError(
                        f"device reports stimulation mode {mode}, expected {self._mode}"
                    )
                    self._armed = False
                self._mode = mode
            else:
                self.transfer_errors_in_row = 0
                self._init_answered_at = None  # the device executes commands: it has our InitAck
                after = None if self._mode is None else sm2.next_stimulation_mode(self._mode, cmd)
                if self._mode is not None and after is None:
                    fault = StimulatorProtocolError(
                        f"device accepted {sm2.Command(cmd).name} in mode {self._mode}, which "
                        "Figure 4 does not allow"
                    )
                self._mode = (
                    after
                    if after is not None
                    else (MODE.START if cmd == CMD.STOP_CHANNEL_LIST_MODE else None)
                )
                if cmd == CMD.START_CHANNEL_LIST_MODE:
                    self._delivered = flight.info  # type: ignore[assignment]
                elif cmd == CMD.STOP_CHANNEL_LIST_MODE:
                    self._delivered = None
            blocking = flight.info is WAITED
            self._keep(flight, fault if fault is not None else message)
        if fault is not None:
            self._reporter.report(fault, pending=not blocking)

    def _retry_transfer_error(self, flight: InFlight, result: int) -> bool:
        """A -1 (transfer error) answer to an update or a stop: the device got a damaged frame
        and executed nothing (5.2), so the PC sends the command again (5.3), at most
        MAX_TRANSFER_RETRIES times in a row; after that it is a StimulatorNack. An update's
        newest value goes again at the next flush; a stop goes again from stop() (blocking)
        or the next keep-alive step (emergency_stop). Called under the state lock."""
        cmd = flight.command
        if result != sm2.Result.TRANSFER_ERROR or cmd not in RETRIED:
            return False
        if self.transfer_errors_in_row >= MAX_TRANSFER_RETRIES:
            return False
        self.transfer_errors_in_row += 1
        self.transfer_errors += 1
        if cmd == CMD.START_CHANNEL_LIST_MODE:
            if self._sent == flight.info:
                self._sent = None
        elif cmd == CMD.STOP_CHANNEL_LIST_MODE and flight.info is not WAITED:
            self._stop_again = True
        return True  # GetStimulationMode: the next keep-alive asks again

    def _on_damaged(self, flight: InFlight) -> bool:
        """The answer to `flight` came damaged (bad CRC or length, 5.2): whether the command
        was executed is unknown (5.3: "PC checks the current mode and if necessary sends the
        command again"). An update or a stop is valid in every mode it can have left the
        device in (Figure 4), so it is sent again; a keep-alive asks again. Same budget as a
        -1 answer; beyond it the command times out (a fault)."""
        with self._state:
            if not self._retry_transfer_error(flight, sm2.Result.TRANSFER_ERROR):
                return False
            self._keep(flight, RETRY)
        return True

    def _on_timeout(self, flight: InFlight) -> None:
        fault = StimulatorTimeout(flight.command, flight.pkt, self.answer_timeout)
        with self._state:
            self._mode = self._planned = None
            self._armed = False
            blocking = flight.info is WAITED
            self._keep(flight, fault)
        self._reporter.report(fault, pending=not blocking)

    def _keep(self, flight: InFlight, outcome: object) -> None:
        """File the outcome of a command someone may wait for (blocking calls; every stop,
        since stop() waits for an e-stop's frame rather than sending another)."""
        if flight.info is WAITED or flight.command == CMD.STOP_CHANNEL_LIST_MODE:
            self._done[flight.pkt] = outcome
            while len(self._done) > 32:
                del self._done[next(iter(self._done))]

    def _on_frame(self, frame: sm2.Frame, message: object) -> None:
        """Every frame that answers nothing in flight (called under the read lock)."""
        cmd, pkt = frame.command, frame.packet_number
        if isinstance(message, sm2.Init):
            self._on_init(pkt, message)
            return
        if isinstance(message, sm2.StimulationError):
            self._device_reset()
            self._reporter.report(StimulationErrorFault(message.code), pending=True)
            return
        with self._state:
            self.unexpected_answers += 1
        result = getattr(message, "result", 0)
        if result != sm2.Result.OK:
            self._reporter.report(StimulatorNack(sm2.COMMAND_FOR_ACK.get(cmd, cmd), pkt, result),
                                  True)  # fmt: skip
        elif isinstance(message, sm2.UnknownCommand):
            self._reporter.report(StimulatorProtocolError(f"unexpected {message} (packet {pkt})"),
                                  True)  # fmt: skip

    def _device_reset(self) -> None:
        """The device is back in start mode (StimulationError, watchdog, restart): stop
        sending, nothing in flight will be executed."""
        with self._state:
            self._mode = self._planned = MODE.START
            self._armed = False
            self._wanted, self._delivered = None, None
        if not self._handshaking:
            self._link.forget_all()

    def _init_unconfirmed(self, now: float) -> bool:
        """An Init was answered less than INIT_CONFIRM_S ago and the device has executed no
        command since: its InitAck may have been lost (5.3), a repeat may still come."""
        answered = self._init_answered_at
        return answered is not None and now - answered < INIT_CONFIRM_S

    def _on_init(self, pkt: int, init: sm2.Init) -> None:
        ok = init.version in self.supported_versions
        result = sm2.Result.OK if ok else sm2.Result.INCOMPATIBLE_VERSION
        self._link.send(sm2.InitAck(result), expect=None, echo=pkt)  # 4.1: echo packet number
        if not ok:
            fault = StimulatorProtocolError(
                f"device protocol version {init.version} not in {self.supported_versions}"
            )
            self._reporter.report(fault, pending=True)
            return
        now = self.clock.now()
        with self._state:
            previous = self._init_answered_at
            repeat = self._init_unconfirmed(now)
            self._init_answered_at = now
            # Inits read closer together than half the repetition time were queued before our
            # answer could arrive: they say nothing about it. One later says it was lost (5.3).
            lost = repeat and previous is not None and now - previous >= INIT_REPETITION_S / 2
            if lost:
                self.init_repeats += 1
                self.init_acks_lost_in_row += 1
            elif not repeat:
                self.init_acks_lost_in_row = 0
            in_row = self.init_acks_lost_in_row
        first = self.device_version is None or self._handshaking
        self.device_version = init.version
        if in_row > MAX_INIT_REPEATS:
            if in_row > MAX_INIT_REPEATS + 1:
                return  # said once; each later repeat is still answered
            self._reporter.report(
                StimulatorProtocolError(
                    f"device repeated Init {in_row} times after our InitAck: it does not "
                    "receive what the PC sends (ScienceMode2 5.3; check the cable and the "
                    "line settings)"
                ),
                pending=True,
            )
            return
        if first or repeat or not self._connected:
            return  # the handshake Init, a queued copy, or a repeat after a lost InitAck
        self._device_reset()
        self._reporter.report(
            StimulatorReset(
                "device sent Init again (watchdog expired or restart): stimulation has stopped"
            ),
            pending=True,
        )

    def _await_handshake(self) -> bool:
        """Wait (pumping input, answering repeats) until the last Init's handshake stands:
        INIT_CONFIRM_S without a repeat. False if it cannot (Init repeated more than
        MAX_INIT_REPEATS times, a fault then pending). Returns at once when it stands."""
        if not self._init_unconfirmed(self.clock.now()):
            return True
        failed = lambda: self.init_acks_lost_in_row > MAX_INIT_REPEATS  # noqa: E731
        standing = lambda: not self._init_unconfirmed(self.clock.now()) or failed()  # noqa: E731
        if not self._wait(standing, INIT_CONFIRM_S * (MAX_INIT_REPEATS + 2)):
            self._reporter.report(
                StimulatorProtocolError("the Init handshake did not settle (ScienceMode2 5.3)"),
                pending=True,
            )
            return False
        return not failed()
