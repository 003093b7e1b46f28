"""HASOMED RehaStim2 driver (ScienceMode2 over serial), behind `drivers.base.Stimulator`.

Follows the vendor's "ScienceMode2 - Description and Protocol" v1.24 (docs/spec/vendor/):
- Modes (3.6, Figure 4; `sm2.FIGURE_4`): the driver tracks the device's stimulation mode from
  the answers, in order, and checks every answer against it (an accepted command the figure does
  not allow, or a GetStimulationMode that reports another mode, is a protocol fault). Stop leads
  back to *start mode*, so the trial cycle is: `configure()` (InitChannelListMode) at connect,
  `arm()` at each trial start (InitChannelListMode again if the device is in start mode), updates
  (StartChannelListMode), `stop()` at the trial's end (start mode again).
- InitAck echoes the packet number of the device's Init (4.1). Nothing confirms an InitAck;
  a lost one shows only as the device's Init again after InitRepetitionTime (2.3, 5.3). An
  Init within INIT_CONFIRM_S of the last one answered, before the device has executed any
  command, is that handshake repeated, answered again; any other Init after connect is a
  reset (StimulatorReset). connect() and configure() wait for the handshake to stand.
- Pacing (1.3): an update sent faster than the main interval t1 would be overwritten before it
  is executed, so `update()` sends at most one StartChannelListMode per t1, only when the value
  changed (the newest value is kept and sent when t1 has passed); the keep-alive
  (GetStimulationMode after 0.25 s without a packet) feeds the 1.2 s watchdog and checks the mode.
- Latency (2.3: answers within 100 ms, on average < 20 ms): `update()` never waits. Commands
  are pipelined, answers matched by packet number, at most `max_in_flight` unanswered, and each
  must be answered within `answer_timeout` (0.15 s: the 100 ms maximum plus margin) or it is a
  StimulatorTimeout. `delivered()` is the stimulation the device has acknowledged (used from
  its next t1 tick unless overwritten within that window, which the driver cannot see; see
  its docstring), which is what the learning and a virtual arm must use.
- Defence in depth: after `stop()` / `emergency_stop()` the driver refuses `update()`
  (StimulatorDisarmed) until `configure()` or `arm()`; the check and the stop frame's write are
  under one lock, so no update can follow a stop frame on the wire.
- Faults: every fault goes to `on_fault` (run outside the driver's I/O locks, so it may call
  stop()). A fault found in a caller's own blocking command is raised there; one found elsewhere
  (an answer, the keep-alive, an unsolicited frame) is raised by the caller's next call. A lost
  port is persistent: every later call raises StimulatorLinkLost.

Blocking calls (connect, configure, stop) wait on the driver's clock: with a `ManualClock` the
driver lets simulated time pass while it waits (it is then the only one waiting), so simulated
sessions stay deterministic with the emulator's latency on. Real rigs run the keep-alive on a
background thread every 20 ms (`background`, default unless the clock is a ManualClock); a
simulated session calls `service(now)` every control period.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Sequence

from drivers.base import (
    ChannelStimulation,
    Clock,
    FaultCallback,
)
from drivers.rehastim2_answers import INIT_CONFIRM_S, RETRY, WAITED, AnswerChecks
from drivers.rehastim2_faults import (
    RehaStim2Fault,
    StimulationErrorFault,
    StimulatorDisarmed,
    StimulatorLinkLost,
    StimulatorNack,
    StimulatorProtocolError,
    StimulatorReset,
    StimulatorTimeout,
    StimulatorUsageError,
)
from drivers.rehastim2_link import SERIAL_SETTINGS, Link
from drivers.rehastim2_sending import Sending
from drivers.serial_stimulator import SerialStimulator
from protocols import sciencemode2 as sm2

log = logging.getLogger(__name__)

MODE = sm2.StimulationMode
CMD = sm2.Command
__all__ = [  # the faults are re-exported so callers need one import
    "INIT_CONFIRM_S",
    "SERIAL_SETTINGS",
    "RehaStim2",
    "RehaStim2Fault",
    "StimulationErrorFault",
    "StimulatorDisarmed",
    "StimulatorLinkLost",
    "StimulatorNack",
    "StimulatorProtocolError",
    "StimulatorReset",
    "StimulatorTimeout",
    "StimulatorUsageError",
]


class RehaStim2(Sending, AnswerChecks, SerialStimulator):
    DEVICE = "RehaStim2"
    FAULT = RehaStim2Fault
    PROTOCOL_ERROR = StimulatorProtocolError
    USAGE_ERROR = StimulatorUsageError
    SERVICE_PERIOD_S = 0.02  # background keep-alive thread

    def __init__(
        self,
        url: str,
        clock: Clock | None = None,
        *,
        on_fault: FaultCallback | None = None,
        answer_timeout: float = 0.15,
        keepalive_interval: float = 0.25,
        background: bool | None = None,
        supported_versions: Sequence[int] = (1,),
        max_in_flight: int = 4,
    ) -> None:
        if not 0 < keepalive_interval <= 0.5:
            raise ValueError(f"keepalive_interval must be in (0, 0.5] s, got {keepalive_interval}")
        if not 0 < answer_timeout <= 1.0:
            raise ValueError(f"answer_timeout must be in (0, 1] s, got {answer_timeout}")
        if not 1 <= max_in_flight <= 16:
            raise ValueError(f"max_in_flight must be in 1..16, got {max_in_flight}")
        self._init_serial(url, clock, on_fault, background, log)
        self.answer_timeout = answer_timeout
        self.keepalive_interval = keepalive_interval
        self.max_in_flight = max_in_flight
        self.supported_versions = tuple(supported_versions)
        self._state = threading.RLock()  # modes, values, counters
        self._service_lock = threading.RLock()
        self._link = Link(url, self.clock, self._reporter)
        self._link.on_frame = self._on_frame
        self._link.on_answer = self._on_answer
        self._link.on_damaged = self._on_damaged
        self._handshaking = False
        self._mode: int | None = None  # the device's mode as of the last answer (Figure 4)
        self._planned: int | None = None  # its mode once everything in flight is accepted
        self._armed = False
        self._wanted: tuple[sm2.ChannelPulse, ...] | None = None  # newest update asked for
        self._sent: tuple[sm2.ChannelPulse, ...] | None = None  # newest update on the wire
        self._last_update_at: float | None = None
        self._delivered: tuple[sm2.ChannelPulse, ...] | None = None  # acknowledged
        self._done: dict[int, object] = {}  # answers (or faults) of blocking commands
        self.channels: tuple[int, ...] = ()
        self.main_time_code = 0
        self.group_time_code = sm2.GROUP_TIME_CODE_MIN
        self._init: sm2.InitChannelListMode | None = None
        self.device_version: int | None = None
        self._init_answered_at: float | None = None  # see rehastim2_answers.INIT_CONFIRM_S
        self.init_repeats = 0  # Inits the device repeated because our InitAck was lost (5.3)
        self.init_acks_lost_in_row = 0
        self.unexpected_answers = 0
        self.updates_sent = 0
        self.updates_skipped = 0  # values superseded before pacing allowed sending them
        self.busy_answers = 0
        self.transfer_errors = 0  # -1 answers to updates and stops, each sent again
        self.transfer_errors_in_row = 0
        self._stop_again = False  # an e-stop answered -1: the keep-alive sends it again
        self.max_outstanding = 0
        self.answer_latencies: deque[float] = deque(maxlen=20_000)  # seconds, driver clock

    # ---- public API -----------------------------------------------------------------------
    def connect(self, timeout: float = 2.0) -> None:
        """Open the port and answer the device's Init (it repeats every 0.5 s; a device still
        acknowledged by a previous connection sends it after its 1.2 s watchdog). Returns once
        the handshake stands: INIT_CONFIRM_S (InitRepetitionTime + MaxResponseTime, 2.3)
        without a repeated Init, which is how a lost InitAck shows (5.3); so about 0.6 s after
        the Init, `timeout` being the wait for the Init itself."""
        if self._closed:
            raise StimulatorUsageError("this RehaStim2 was closed; make a new one")
        if self._link.port is not None:
            raise StimulatorUsageError("already connected")
        self._link.open()
        self._handshaking = True
        try:
            answered = lambda: self.device_version is not None or self._reporter.has_pending  # noqa: E731
            if not self._wait(answered, timeout):
                fault = StimulatorTimeout(CMD.INIT, -1, timeout)
                self._reporter.report(fault, pending=False)
                raise fault
            self._reporter.raise_pending()
            while self._link.pump(block=False):  # answer Init frames already queued, quietly
                pass
            self._await_handshake()  # a lost InitAck shows only as a repeated Init (5.3)
            self._reporter.raise_pending()
        except BaseException:
            self._link.close()
            self._link.closed = False  # a failed connect may be retried
            raise
        finally:
            self._handshaking = False
        self._connected = True
        self._mode = self._planned = MODE.START
        self._start_keepalive("rehastim2-keepalive")

    def configure(
        self,
        channels: Sequence[int],
        frequency_hz: float,
        *,
        low_frequency_factor: int = 0,
        low_frequency_channels: Sequence[int] = (),
        group_time_code: int = sm2.GROUP_TIME_CODE_MIN,
    ) -> None:
        """InitChannelListMode for `channels` (1-8) at `frequency_hz` (1-50 Hz, rounded to the
        0.5 ms main-time grid; the delivered value is `frequency_hz` afterwards). From any mode:
        a device not in start mode is stopped first (Figure 4). Arms the driver."""
        message = sm2.InitChannelListMode(
            tuple(channels),
            sm2.main_time_code_for_frequency(frequency_hz),
            low_frequency_factor,
            tuple(low_frequency_channels),
            group_time_code,
        )
        self._check_usable()
        if not self._await_handshake():  # just after a reset's Init its InitAck may be lost
            self._reporter.raise_pending()
        if self._planned != MODE.START:
            self._command(sm2.StopChannelListMode())
        with self._state:
            self._init = message
            self.channels, self.main_time_code = message.channels, message.main_time_code
            self.group_time_code = message.group_time_code
        self._command(message)
        self._arm_values()
        self._reporter.raise_pending()

    def arm(self) -> None:
        """A trial starts: allow updates again. After a stop the device is in start mode, so
        InitChannelListMode (the configured list) goes out first, pipelined: nothing waits."""
        self._check_usable()
        self._reporter.raise_pending()
        if self._init is None:
            raise StimulatorUsageError("arm() before configure()")
        with self._sending():
            if self._planned not in (MODE.INITIALISED, MODE.STARTED):
                if self._planned != MODE.START:  # unknown after a fault: stop first
                    self._send(sm2.StopChannelListMode())
                self._send(self._init)
            self._arm_values()

    def update(self, stimulation: Sequence[ChannelStimulation]) -> None:
        """Start or change stimulation: exactly the configured channels (any order), validated
        before anything is sent. Never waits: the value goes out now if t1 has passed since the
        last update and fewer than `max_in_flight` commands are unanswered, else as soon as
        both allow (on a later update() or service()); an unchanged value is not sent again."""
        entries = list(stimulation)
        for entry in entries:
            if not isinstance(entry, ChannelStimulation):
                raise sm2.ParameterError("stimulation", entry, "ChannelStimulation entries")
        given = sm2.check_channels([e.channel for e in entries], "stimulation channels")
        if self.channels and given != self.channels:
            raise sm2.ParameterError(
                "stimulation channels", given, f"exactly the configured channels {self.channels}"
            )
        ordered = sorted(entries, key=lambda e: e.channel)
        pulses = tuple(sm2.ChannelPulse(e.pulse_width_us, e.current_mA, e.mode) for e in ordered)
        sm2.check_group_timing(self.main_time_code, self.group_time_code, [p.mode for p in pulses])
        self._check_usable()
        now = self.clock.now()
        self._io(now)
        self._reporter.raise_pending()
        with self._sending():
            if not self._armed:
                raise StimulatorDisarmed(
                    "update refused: stimulation was stopped; re-arm (configure, or arm at the "
                    "start of a trial) first"
                )
            with self._state:
                if self._wanted is not None and self._wanted != self._sent:
                    self.updates_skipped += 1
                self._wanted = pulses
            self._flush(now)
        self._io(now)  # an answer already there (no waiting) is checked now
        self._reporter.raise_pending()

    def delivered(self) -> list[ChannelStimulation] | None:
        """The parameters of the newest StartChannelListMode the device acknowledged: zeros
        before the first update and after a stop; None before configure().

        What that means, and what it cannot mean (vendor 1.3, 4.2): the ack's result 0 says
        the device "sent new parameters to stimulation units"; every t1 tick from then on
        uses them until the next update is acknowledged. It does not say a pulse used them.
        The ack carries no tick or pulse count and no command reports the t1 phase, so the
        driver cannot tell whether an update was overwritten: two updates sent t1 apart can
        still execute less than t1 apart (10-24 ms execution latency, up to 100 ms), and
        then the first may fall in the same t1 window as the second and never be delivered.
        For the samples between its ack and the next one, delivered() then reports a value
        no pulse had (the last pulse had the update before it). The error is confined to one
        t1 window and to values the loop asked for in that window; an update that is not
        replaced within t1 of its execution is delivered at the next tick. The emulator's
        `overwritten_updates` shows how often it happens (tests/drivers/test_delivered.py)."""
        with self._state:
            if not self.channels:
                return None
            pulses = self._delivered
            if pulses is None or self._mode != MODE.STARTED:
                return [ChannelStimulation(ch, 0, 0) for ch in self.channels]
            return [
                ChannelStimulation(ch, p.pulse_width_us, p.current_mA, p.mode)
                for ch, p in zip(self.channels, pulses, strict=True)
            ]

    def emergency_stop(self) -> int:
        """Write StopChannelListMode now without waiting for its ack; its packet number (-1
        before connect). Refuses updates from here on. A stop already unanswered is not sent
        twice; its late or negative answer is reported as a fault."""
        self._link.raise_if_dead()
        if not self._connected or self._closed:
            return -1
        with self._sending():
            self._disarm()
            pending = self._stop_in_flight()
            return pending if pending is not None else self._send(sm2.StopChannelListMode())

    def stop(self) -> None:
        """Stop now and wait for the ack (a stop already on the wire is waited for; if its
        answer never comes the stop is sent once more). Any thread, any time; a no-op before
        connect and after close. Raises on NACK, timeout or a lost port."""
        if not self._connected or self._closed:
            return
        self._link.raise_if_dead()
        with self._sending():
            self._disarm()
            pkt = self._stop_in_flight()
            if pkt is None:
                pkt = self._send(sm2.StopChannelListMode(), WAITED)
        timed_out = False
        while True:
            try:
                answer = self._await(pkt, CMD.STOP_CHANNEL_LIST_MODE)
            except StimulatorTimeout:
                if timed_out:
                    raise
                timed_out = True  # 5.3: no answer -> sent once more
            else:
                if answer is not RETRY:  # RETRY: answered -1 (5.2), sent again, bounded
                    self._stop_again = False
                    return
            with self._sending():
                pkt = self._send(sm2.StopChannelListMode(), WAITED)

    def _stop_for_close(self) -> None:
        self.stop()

    @property
    def frequency_hz(self) -> float | None:
        return (
            sm2.frequency_for_main_time_code(self.main_time_code) if self.main_time_code else None
        )

    @property
    def expected_mode(self) -> int | None:
        """The device's stimulation mode as of the last answer (0 start, 1 initialised,
        2 started); None when unknown (after a refused or unanswered command)."""
        return self._mode

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def outstanding(self) -> int:
        """Commands on the wire without an answer yet."""
        return len(self._link.in_flight)
