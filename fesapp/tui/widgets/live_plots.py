"""The live screen's plots: the elbow angle against the reference, and the pulse width; in a
multi-joint session every joint's angle (its reference in grey) and every channel's pulse."""

from __future__ import annotations

import numpy as np
from textual.app import ComposeResult
from textual.containers import Vertical

from fesapp.tui.widgets.plot import LinePlot
from fesapp.units import deg_array


def first_column(values: np.ndarray) -> np.ndarray:
    """(N,) or (N, channels) samples -> the first channel's (N,)."""
    a = np.asarray(values)
    return a[:, 0] if a.ndim == 2 else a


JOINT_COLOURS = ("bright_green", "dodger_blue1", "orange1")


def joint_series(
    reference: np.ndarray, angle: np.ndarray, pulse: np.ndarray, joints: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """A multi-joint trial's plot series: (each joint's reference then each joint's angle, in
    degrees; each channel's pulse width). Each array is (n,) or (n, joints): a ramp's
    reference and live angle are (N, joints) too."""
    ref, ang, pw = (np.asarray(a).reshape(len(a), -1) for a in (reference, angle, pulse))
    refs = [deg_array(ref[:, j]) for j in range(min(joints, ref.shape[1]))]
    angles = [deg_array(ang[:, j]) for j in range(min(joints, ang.shape[1]))]
    return refs + angles, [pw[:, j] for j in range(min(joints, pw.shape[1]))]


def joint_legend(joints: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The angle plot's legend colours and its series' colours of a multi-joint trial: the
    references grey, each joint's angle in its colour."""
    colours = JOINT_COLOURS[: len(joints)]
    return ("grey62", *colours), ("grey62",) * len(joints) + colours


class LivePlots(Vertical):
    def __init__(
        self,
        angle_range_deg: tuple[float, float],
        max_pulse_width_us: float,
        *,
        joints: tuple[str, ...] = (),
        id: str | None = None,
    ) -> None:
        super().__init__(id=id)
        self.angle_range_deg, self.max_pulse_width_us = angle_range_deg, max_pulse_width_us
        self.joints = joints

    def compose(self) -> ComposeResult:
        if self.joints:
            colours = JOINT_COLOURS[: len(self.joints)]
            legend, series = joint_legend(self.joints)
            yield LinePlot(
                "Joint angles",
                ("reference", *self.joints),
                self.angle_range_deg,
                unit="°",
                colours=legend,
                series_colours=series,  # the references, then the angles
                id="angle-plot",
            )
            yield LinePlot(
                "Stimulation",
                tuple(f"{j}" for j in self.joints),
                (0.0, self.max_pulse_width_us),
                unit="us",
                colours=colours,
                id="stim-plot",
            )
            return
        yield LinePlot(
            "Elbow angle",
            ("reference", "angle"),
            self.angle_range_deg,
            unit="°",
            id="angle-plot",
        )
        yield LinePlot(
            "Stimulation",
            ("pulse width",),
            (0.0, self.max_pulse_width_us),
            unit="us",
            colours=("orange1",),
            id="stim-plot",
        )

    def show(self, reference, angle, pulse, length: int) -> None:
        """Radians and microseconds over `length` samples, drawn in degrees and us."""
        if self.joints:
            if not len(angle):  # no sample yet (a trial that has just begun)
                return
            angles, pulses = joint_series(reference, angle, pulse, len(self.joints))
            self.query_one("#angle-plot", LinePlot).set_data(angles, length)
            self.query_one("#stim-plot", LinePlot).set_data(pulses, length)
            return
        ref, ang = first_column(reference), first_column(angle)
        self.query_one("#angle-plot", LinePlot).set_data([deg_array(ref), deg_array(ang)], length)
        self.query_one("#stim-plot", LinePlot).set_data([first_column(pulse)], length)
