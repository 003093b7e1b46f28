"""What the real-time process answers besides running trials: its emulated devices' record
(tests and benchmarks in the application read the wire through it), the benchmark's figures
and loop probe, and the wire log a test process reads after the process ended.

Split from `rt_worker` along the line between the process's work (commands, trials, e-stop,
heartbeat, live table) and looking at it: nothing here runs inside a trial's loop except the
benchmark probe, which is off unless `fesapp bench realtime` asked for it.
"""

from __future__ import annotations

import json
import os
from typing import Any

PROBE_LIST_MAX = 100  # long periods listed one by one in the bench's JSON


class WorkerQueries:
    """Mixed into `rt_worker.Worker`: these read `self.rig` and the probe's state only."""

    rig: Any
    _probe_on: bool
    _long_periods: list[dict[str, Any]]
    _census: dict[str, Any]

    def wire(self, since: float = 0.0) -> list[tuple[float, int, tuple[int, ...]]] | None:
        """Mock rigs: the frames the emulated device received since `since` (time, command,
        pulse widths), for tests and benchmarks in the application process; None when the
        device is not emulated here. `since` goes to the emulator (or the mock world's), so
        only the new part of its record is copied or crosses the world's process boundary."""
        emulator = self.rig.emulator
        if emulator is None:
            return None
        return [
            (
                e.time,
                int(e.command),
                tuple(p.pulse_width_us for p in getattr(e.message, "pulses", ())),
            )
            for e in emulator.received(None, since)
        ]

    def stimulator_figures(self, updates_per_s: float) -> dict[str, Any]:
        """`fesapp bench realtime`: what the stimulator driver and its emulator saw."""
        from fesapp.session.rt_probe import stimulator_figures

        return stimulator_figures(self.rig.stimulator, self.rig.emulator, updates_per_s)

    def updates_sent(self) -> int:
        """`fesapp bench realtime`: the stimulator driver's count of updates sent so far."""
        return int(getattr(self.rig.stimulator, "updates_sent", 0))

    def device_identities(self) -> dict[str, Any]:
        """What the drivers here read at connect (`fesapp.session.devices.rig_identities`)."""
        from fesapp.session.devices import rig_identities

        return rig_identities(self.rig)

    def stimulating(self) -> bool | None:
        """Mock rigs: whether the emulated device is delivering pulses (None: real device)."""
        emulator = self.rig.emulator
        return None if emulator is None else bool(emulator.stimulating)

    # --- bench probe (off unless `fesapp bench realtime` asked for it) ---------------------
    def _install_probe(self, loop: Any, N: int) -> Any:
        if not self._probe_on:
            return None
        from fesapp.session.rt_probe import LoopProbe

        probe = LoopProbe(N)
        probe.install(loop)
        return probe

    def _probe_done(self, probe: Any, seq: int) -> None:
        try:
            probe.close()
            self._long_periods += probe.explain(seq)
            self._census = {"before_trial": probe.census_before, "after_trial": probe.threads()}
        except Exception as exc:  # a broken benchmark probe never breaks the trial
            self._long_periods.append({"trial": seq, "probe_error": repr(exc)})

    def probe_report(self) -> dict[str, Any] | None:
        """`fesapp bench realtime`: every period over 15 ms explained, and this process's
        threads with their scheduling (None when the probe is off)."""
        if not self._probe_on:
            return None
        from fesapp.session.rt_probe import summarize, thread_census

        return {
            "long_periods_total": len(self._long_periods),
            "long_periods": self._long_periods[:PROBE_LIST_MAX],  # the summary counts all
            "summary": summarize(self._long_periods),
            "threads": self._census or {"now": thread_census()},
        }


def probe_enabled() -> bool:
    from fesapp.session.rt_probe import PROBE_ENV

    return os.environ.get(PROBE_ENV) == "1"


def write_wire_log(path: str | None, rig: Any, stops: list[tuple[str, float]]) -> None:
    """Tests: what the emulated device received, for a test process that cannot see it."""
    if not path or rig.emulator is None:
        return
    frames = [
        {
            "time": e.time,
            "command": int(e.command),
            "pulses": [p.pulse_width_us for p in getattr(e.message, "pulses", ())],
        }
        for e in rig.emulator.received()
    ]
    with open(path + ".tmp", "w") as f:
        json.dump({"frames": frames, "stops": stops}, f)
    os.replace(path + ".tmp", path)
