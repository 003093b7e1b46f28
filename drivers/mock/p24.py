"""A RehaStim P24 / RehaMove3 emulator speaking ScienceMode4 (mid level), opened through pyserial
as mock-p24://NAME (`drivers.mock.p24_serial`).

What it models, from the vendor's C library (smpt_ml_client.h, smpt_ml_definitions_data_types.h,
smpt_definitions_data_types.h):
- General level: Get_Device_Id (10 characters), Get_Version_Main (firmware, ScienceMode).
- Mid level state machine: uninitialised --Ml_Init--> initialised --Ml_Update--> running;
  Ml_Update on running is an update; Ml_Stop from any state back to uninitialised (high
  voltage off). Ml_Update and Ml_Get_Current_Data before Ml_Init: result 7, not initialised.
- Keep-alive: once running, Ml_Get_Current_Data at least every 2 s, else stimulation stops
  (the emulator then leaves the mid level, like Ml_Stop: `watchdog_expiries` counts it).
- Execution times: Ml_Init 2 x 40 ms, Ml_Stop 40 ms before their answers (pulses stop at once
  on Ml_Stop); other answers after `latency` (default 2 ms fixed; `answer_latency_s` or the
  URL's query set it; each answer keeps its own time, so a poll may be answered before a slow
  Ml_Init). These apply when `timed_answers` (the default on a real clock); with a ManualClock
  answers are in the buffer when the write returns, unless `timed_answers=True`, then they
  wait for `poll(now)` to reach their time.
- Per-channel states (Smpt_Ml_Channel_State) and stop_all_channels_on_error from Ml_Init.
- Bad CRC/length: the request's answer with result 1 (transfer error); unknown or
  device-to-PC command numbers: Unknown_Cmd (result 11, invalid command).
Project choices where the vendor is silent: a channel error stays latched (reported by every
Ml_Get_Current_Data, an Ml_Update answered with the error's result) until the next Ml_Init;
a device reset loses all state and sends nothing.

Fault injection: `inject_channel_error(channel, state)` (electrode error, low current, timeout),
`inject_stimulation_error()` (electrode error on the first active channel: the session's
`stim-error`), `inject_reset()`, `inject_general_error(result)`, `disconnect()`/`reconnect()`,
`drop_answers()`, `inject_bytes(raw)`. `pulses` records every pulse delivered (the newest
RECORD_LIMIT, each with the Ml_Update it used), `overwritten_updates` every channel config an
update, stop, init, timeout or reset replaced before a pulse used it (an update sent faster than
the period); the host side of the wire and the record are `emulator_base.SerialEmulator`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.base import Clock
from drivers.mock.emulator_base import (
    AnswerQueue,
    ChannelOutput,
    DeliveredPulse,
    Latency,
    PulseRecord,
    Registry,
    SerialEmulator,
)
from protocols import sciencemode4 as sm4
from protocols import sciencemode_framing as framing

KEEPALIVE_TIMEOUT_S = 2.0
INIT_EXECUTION_S = 0.08
STOP_EXECUTION_S = 0.04
LINE_SETTINGS = {"baudrate": 3_000_000, "bytesize": 8, "parity": "N", "stopbits": 2}
UNINITIALISED, INITIALISED, RUNNING = "uninitialised", "initialised", "running"
Pulse = DeliveredPulse  # one delivered pulse pattern: when, where, phase width, amplitude


@dataclass(frozen=True)
class OverwrittenConfig:
    """A channel's Ml_Update parameters replaced (or stopped) before any pulse used them: an
    update sent faster than the channel's period, whose values were never delivered."""

    time: float  # when it was replaced
    packet_number: int  # the Ml_Update that brought it
    channel: int
    config: sm4.ChannelConfig
    replaced_by: str  # "update <pkt>" | "Ml_Stop" | "Ml_Init" | "keep-alive timeout" | "reset"


class P24Emulator(SerialEmulator):
    SCHEME = "mock-p24"
    LINE_SETTINGS = LINE_SETTINGS
    LINE_TEXT = "3000000 8N2"
    DROP_REASONS = framing.DROP_REASONS
    DEFAULT_LATENCY = Latency.fixed(0.002)

    def __init__(
        self,
        name: str = "p24",
        clock: Clock | None = None,
        *,
        device_id: str = "P24EMU0001",
        firmware: tuple[int, int, int] = (1, 0, 9),
        sciencemode: tuple[int, int, int] = (4, 0, 5),
        realtime: bool | None = None,
        timed_answers: bool | None = None,
        answer_latency_s: float | None = None,
        latency: Latency | None = None,
    ) -> None:
        self._init_wire(name, clock, realtime, sm4.StreamDecoder(on_reject=self._on_reject))
        self.timed_answers = self.realtime if timed_answers is None else timed_answers
        if latency is None:  # answer_latency_s: a fixed latency, as before the URL query
            fixed = answer_latency_s is not None
            latency = Latency.fixed(answer_latency_s) if fixed else self.DEFAULT_LATENCY
        self.latency = latency
        self._rng = latency.sampler()
        self.identity = sm4.GetDeviceIdAck(0, device_id)
        self.version = sm4.GetVersionMainAck(0, firmware, sciencemode)
        # answers not yet out: (raw, packet, command, message), each at its own time
        self._due: AnswerQueue[tuple[bytes, int, int, object]] = AnswerQueue(in_order=False)
        self._pulses = PulseRecord()
        self.state = UNINITIALISED
        self.stop_all_on_error = True
        self._config: dict[int, sm4.ChannelConfig] = {}
        self._next_pulse: dict[int, float] = {}
        self._unused: dict[int, int] = {}  # channel -> packet of its config not pulsed yet
        self._config_pkt: int | None = None  # the Ml_Update whose configs are in force
        self.channel_state: dict[int, int] = dict.fromkeys(sm4.CHANNELS, sm4.ChannelState.OK)
        self._keepalive_from: float | None = None
        self.watchdog_expiries = 0
        self._start_thread(self._run, f"p24-{name}")

    # ---- time ---------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop_thread.wait(0.002):
            self.poll()

    def poll(self, now: float | None = None) -> None:
        """Deliver pulses, release due answers and run the keep-alive timeout up to `now`."""
        with self._cond:
            now = self.clock.now() if now is None else now
            self._now = max(self._now, now)
            t = self._now
            if (self.state == RUNNING and self._keepalive_from is not None
                    and t - self._keepalive_from > KEEPALIVE_TIMEOUT_S):  # fmt: skip
                self._deliver(self._keepalive_from + KEEPALIVE_TIMEOUT_S)
                self._event("keep-alive timeout: no Ml_Get_Current_Data for 2 s, stopped")
                self.watchdog_expiries += 1
                self._leave_mid_level("keep-alive timeout")
            self._deliver(t)
            for raw, pkt, cmd, message in self._due.pop_ready(t):
                self._put(raw, pkt, cmd, message)

    def _deliver(self, until: float) -> None:
        for ch, cfg in self._config.items():
            nxt, period = self._next_pulse[ch], cfg.period_ms / 1000
            point = cfg.points[0]
            while nxt <= until + 1e-12:
                pulse = DeliveredPulse(nxt, ch, point.time_us, abs(point.current_mA),
                                       packet_number=self._config_pkt)  # fmt: skip
                self._unused.pop(ch, None)
                self._pulses.delivered.append(pulse)
                nxt += period
            self._next_pulse[ch] = nxt

    # ---- protocol -----------------------------------------------------------------------
    def _handle(self, frame: sm4.Frame) -> None:
        try:
            message: object | None = sm4.decode_message(frame)
            problem = ""
        except sm4.ProtocolError as exc:
            message, problem = None, str(exc)
        self._log("rx", frame.packet_number, frame.command, message, frame.encode(), problem)
        cmd, pkt = frame.command, frame.packet_number
        if cmd not in sm4.ACK_FOR:  # unknown, or a device -> PC command
            self._answer(pkt, sm4.UnknownCmd(sm4.Result.INVALID_CMD_ERROR))
            return
        ack_type = sm4.MESSAGE_TYPES[sm4.ACK_FOR[cmd]]
        if message is None:
            self._answer(pkt, ack_type(sm4.Result.PARAMETER_ERROR))
            return
        delay = 0.0
        if isinstance(message, sm4.GetDeviceId):
            answer: object = self.identity
        elif isinstance(message, sm4.GetVersionMain):
            answer = self.version
        elif isinstance(message, sm4.MlInit):
            self._leave_mid_level("Ml_Init")
            self.stop_all_on_error = message.stop_all_channels_on_error
            self.channel_state = dict.fromkeys(sm4.CHANNELS, sm4.ChannelState.OK)
            self.state, delay = INITIALISED, INIT_EXECUTION_S
            self._event("mid level initialised (high voltage on)")
            answer = sm4.MlInitAck()
        elif isinstance(message, sm4.MlStop):
            if self.state != UNINITIALISED:
                self._event(f"Ml_Stop: stimulation stopped (was {self.state})")
            self._leave_mid_level()
            answer, delay = sm4.MlStopAck(), STOP_EXECUTION_S
        elif isinstance(message, sm4.MlUpdate):
            answer = sm4.MlUpdateAck(self._update(message, pkt))
        else:  # MlGetCurrentData
            answer = self._current_data(message)  # type: ignore[arg-type]
        self._answer(pkt, answer, delay)

    def _update(self, message: sm4.MlUpdate, pkt: int) -> int:
        if self.state == UNINITIALISED:
            return sm4.Result.NOT_INITIALIZED_ERROR
        latched = [s for s in self.channel_state.values() if s]
        if latched:
            state = latched[0]
            return {sm4.ChannelState.ELECTRODE_ERROR: sm4.Result.ELECTRODE_ERROR,
                    sm4.ChannelState.LOW_CURRENT_ERROR: sm4.Result.PULSE_LOW_CURRENT_ERROR,
                    }.get(state, sm4.Result.PULSE_TIMEOUT_ERROR)  # fmt: skip
        self._deliver(self._now)
        if self.state != RUNNING:
            self._keepalive_from = self._now
        self.state = RUNNING
        new = dict(message.channels)
        for ch, cfg in new.items():
            if ch not in self._config:
                self._next_pulse[ch] = self._now  # a channel starts with a pulse now
            else:  # the running pattern keeps its phase; the new period applies from the next
                last = self._next_pulse[ch] - self._config[ch].period_ms / 1000
                self._next_pulse[ch] = max(self._now, last + cfg.period_ms / 1000)
        for ch in set(self._config) - set(new):
            self._next_pulse.pop(ch, None)
        self._overwrite(f"update {pkt}")
        self._config = new
        self._unused, self._config_pkt = dict.fromkeys(new, pkt), pkt
        return sm4.Result.SUCCESSFUL

    def _overwrite(self, why: str) -> None:
        """Record the configs no pulse used (call after _deliver up to now)."""
        for ch, pkt in self._unused.items():
            cfg = self._config.get(ch)
            if cfg is not None:
                self._pulses.overwritten.append(OverwrittenConfig(self._now, pkt, ch, cfg, why))
        self._unused = {}

    def _current_data(self, request: sm4.MlGetCurrentData) -> sm4.MlGetCurrentDataAck:
        if self.state == UNINITIALISED:
            return sm4.MlGetCurrentDataAck(sm4.Result.NOT_INITIALIZED_ERROR)
        self._keepalive_from = self._now
        running = tuple(ch in self._config for ch in sm4.CHANNELS)
        states = tuple(self.channel_state[ch] for ch in sm4.CHANNELS)
        if request.data_selection == sm4.DataSelection.STIMULATION:
            errors = tuple(int(s == sm4.ChannelState.ELECTRODE_ERROR) for s in states[:4])
            return sm4.MlGetCurrentDataAck(0, 2, (any(running),) * 8, errors + (0,) * 4)
        return sm4.MlGetCurrentDataAck(0, sm4.DataSelection.CHANNELS, running, states)

    def _leave_mid_level(self, why: str = "Ml_Stop") -> None:
        self._deliver(self._now)
        self._overwrite(why)
        self._config.clear()
        self._next_pulse.clear()
        self.state, self._keepalive_from = UNINITIALISED, None

    def _on_reject(self, rejected: framing.Rejected) -> None:
        complete = rejected.reason in ("bad_crc", "bad_length")
        pkt, cmd = rejected.packet_number, rejected.command
        self._log("rx", pkt if complete else None, cmd if complete else None, None,
                  rejected.raw, rejected.reason)  # fmt: skip
        if complete and cmd in sm4.ACK_FOR and pkt is not None:
            self._answer(pkt, sm4.MESSAGE_TYPES[sm4.ACK_FOR[cmd]](sm4.Result.TRANSFER_ERROR))

    def _answer(self, pkt: int, message: object, delay: float = 0.0) -> None:
        raw = sm4.encode_message(pkt, message)  # type: ignore[arg-type]
        cmd = message.COMMAND  # type: ignore[attr-defined]
        if self._drop_answers:
            self._log("tx", pkt, cmd, message, raw, "dropped (drop_answers)")
            return
        if self.timed_answers:
            due = self._now + delay + self.latency.draw(self._rng)
            self._due.push(due, (raw, pkt, cmd, message))
        else:
            self._put(raw, pkt, cmd, message)

    def _put(self, raw: bytes, pkt: int, cmd: int, message: object) -> None:
        self._tx += raw
        self._log("tx", pkt, cmd, message, raw)
        self._cond.notify_all()

    # ---- fault injection ------------------------------------------------------------------
    def inject_channel_error(
        self, channel: int = 1, state: int = sm4.ChannelState.ELECTRODE_ERROR
    ) -> None:
        """The device detects an error on `channel`: that channel (or, with stop all channels
        on error, every channel) stops; the state is reported until the next Ml_Init."""
        with self._cond:
            self.poll()
            self._deliver(self._now)
            self.channel_state[channel] = int(state)
            self._event(f"injected channel {channel} {sm4.state_meaning(int(state))}")
            for ch in list(self._config) if self.stop_all_on_error else [channel]:
                self._config.pop(ch, None)
                self._next_pulse.pop(ch, None)

    def inject_stimulation_error(self, code: int = sm4.ChannelState.ELECTRODE_ERROR) -> None:
        """Session fault `stim-error`: an electrode error on the first active channel."""
        with self._cond:
            channel = min(self._config, default=1)
        self.inject_channel_error(channel, code)

    def inject_reset(self) -> None:
        """The device restarts: everything it was doing is lost; it sends nothing."""
        with self._cond:
            self.poll()
            self._event("injected device reset")
            self._leave_mid_level("reset")
            self.channel_state = dict.fromkeys(sm4.CHANNELS, sm4.ChannelState.OK)
            self._due.clear()
            self._decoder.reset()

    def inject_general_error(self, result: int = sm4.Result.HV_ERROR) -> None:
        with self._cond:
            self._answer(0, sm4.GeneralError(result))

    # ---- observation ------------------------------------------------------------------------
    @property
    def pulses(self) -> list[DeliveredPulse]:
        """Every pulse delivered, oldest first (the newest RECORD_LIMIT)."""
        with self._cond:
            return list(self._pulses.delivered)

    @property
    def overwritten_updates(self) -> list[OverwrittenConfig]:
        """Channel configs replaced before any pulse used them (updates faster than the
        period), oldest first."""
        with self._cond:
            return list(self._pulses.overwritten)

    @property
    def stimulating(self) -> bool:
        return bool(self._config)

    def output(self) -> dict[int, ChannelOutput]:
        with self._cond:
            out = {}
            for ch in sm4.CHANNELS:
                cfg = self._config.get(ch)
                if cfg is None:
                    out[ch] = ChannelOutput(ch, False, 0, 0)
                else:
                    p = cfg.points[0]
                    out[ch] = ChannelOutput(ch, True, p.time_us, abs(p.current_mA))
            return out


registry: Registry[P24Emulator] = Registry(P24Emulator, "a P24 emulator")


def create_emulator(name: str, clock: Clock | None = None, **kwargs: object) -> P24Emulator:
    """A new emulator reachable as mock-p24://NAME; ValueError if NAME is taken."""
    return registry.create(name, clock, **kwargs)


def get_or_create_emulator(name: str) -> P24Emulator:
    return registry.get_or_create(name)[0]


def remove_emulator(name: str) -> None:
    registry.remove(name)
