"""The live screen's plots: the elbow angle against the reference, and the pulse width."""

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


class LivePlots(Vertical):
    def __init__(
        self,
        angle_range_deg: tuple[float, float],
        max_pulse_width_us: float,
        *,
        id: str | None = None,
    ) -> None:
        super().__init__(id=id)
        self.angle_range_deg, self.max_pulse_width_us = angle_range_deg, max_pulse_width_us

    def compose(self) -> ComposeResult:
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
        ref, ang = first_column(reference), first_column(angle)
        self.query_one("#angle-plot", LinePlot).set_data([deg_array(ref), deg_array(ang)], length)
        self.query_one("#stim-plot", LinePlot).set_data([first_column(pulse)], length)
