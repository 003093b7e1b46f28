"""The stimulation calibration ramp as one run of the ordinary trial loop (every limit, the
e-stop and every fault path apply): its plan (the RampStepper on a unit map, within the
patient's limits), its outcome and record, and the calibrated map when the fit succeeded. The
runner runs it (`SessionRunner.calibrate_ramp`) and owns the state transitions around it."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from fesapp.session.safety.calibration import RampResult, RampStepper
from fesapp.session.safety.stimmap import ChannelCalibration, StimulationMap
from fesapp.session.trial.loop import TrialResult
from fesapp.store.limits import SafetyLimits


class CalibrationRamp:
    """One ramp on the map's channel `channel`: rising at `rate_us_per_s` up to the patient's
    pulse-width limit (and the channel's saturation), for at most the longest trial allowed.

    On a multi-channel map (`channels`, a multi-joint session) the device keeps every channel
    of its list in each update (ScienceMode2 v1.24 4.3: the list is fixed by
    InitChannelListMode), so the ramp runs on all of them, the others held at 0 us
    (`loop_stepper`)."""

    def __init__(
        self,
        channel: ChannelCalibration,
        limits: SafetyLimits,
        period_s: float,
        kernel_first: float,
        k_nominal: float,
        rate_us_per_s: float,
        channels: tuple[ChannelCalibration, ...] | None = None,
    ) -> None:
        self.channel, self.rate_us_per_s, self.k_nominal = channel, rate_us_per_s, k_nominal
        channels = channels or (channel,)
        # The ramp commands pulse widths directly: a unit map, threshold 0, gain 1 us per unit.
        self.unit_map = StimulationMap(
            tuple(replace(c, threshold_us=0.0, gain_us=1.0) for c in channels)
        )
        limit = limits.channel(channel.channel).max_pulse_width_us
        self.stepper = RampStepper(
            rate_us_per_s,
            period_s,
            min(limit, channel.saturation_us),
            kernel_first,
            angle_max_rad=limits.angle_window(channel.channel)[1],  # its joint's own window
        )
        index = [c.channel for c in channels].index(channel.channel)
        self.loop_stepper: RampStepper | OneChannel = (
            self.stepper if len(channels) == 1 else OneChannel(self.stepper, index, len(channels))
        )
        self.N = int(limits.max_trial_s / period_s) - 1

    def reference(self) -> np.ndarray:
        return np.zeros((self.N, len(self.unit_map.channels)))

    def outcome(self, result: TrialResult) -> RampResult:
        """The ramp's findings after its run, with the run's status."""
        return replace(
            self.stepper.result(self.k_nominal, self.channel),
            status=result.status,
            abort_kind=result.abort_kind,
            abort_detail=result.abort_detail,
        )

    def record(self, outcome: RampResult, result: TrialResult) -> dict[str, Any]:
        """The session event's detail: the findings and the settled fit points, for whoever
        checks the fit later."""
        ramp = self.stepper
        return {
            "ramp": outcome.as_dict(),
            "status": result.status,
            "abort": result.abort_kind,
            "rate_us_per_s": self.rate_us_per_s,
            "k_nominal": self.k_nominal,
            "points": [
                {"fraction": f, "moved_rad": a, "pulse_width_us": p}
                for f, (a, p) in sorted(ramp.points.items())
            ],
            "rest_rad": ramp.rest,
            "stopped_near_window_max": ramp.stopped_by_ceiling,
        }

    def calibrated_map(self, outcome: RampResult) -> StimulationMap | None:
        """The map the fit gives (None: no target movement was found)."""
        if outcome.target_us is None:
            return None
        return StimulationMap(
            (replace(self.channel, threshold_us=outcome.threshold_us, gain_us=outcome.gain_us),)
        )


class OneChannel:
    """A ramp on channel `index` of `channels`: the others get 0 (no pulse on the unit map),
    and the ramp sees its own channel's applied pulse width and the angle it is given."""

    def __init__(self, ramp: RampStepper, index: int, channels: int) -> None:
        self.ramp, self.index, self.channels = ramp, index, channels

    @property
    def done(self) -> bool:
        return self.ramp.done

    def input(self, t: int) -> np.ndarray:
        u = np.zeros(self.channels)
        u[self.index] = float(np.ravel(self.ramp.input(t))[0])
        return u

    def update(self, t: int, u_applied: np.ndarray, y: np.ndarray) -> None:
        self.ramp.update(t, np.ravel(u_applied)[[self.index]], np.ravel(y)[[self.index]])
