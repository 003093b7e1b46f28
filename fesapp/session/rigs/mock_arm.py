"""The mock rig's virtual patient as the virtual arm sees it: the muscle's settings and the
plant adapter. Its own module so that the single-joint rig (`local`) and the multi-joint mock
devices (`joint_devices`) share it without importing each other."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesapp.control.patient import SimulatedPatient


@dataclass(frozen=True)
class MockArmSettings:
    """The virtual patient's muscle: recruitment from pulse charge (pulse width x current)."""

    channels: tuple[int, ...] = (1,)
    threshold_nC: float = 1800.0  # 60 us at 30 mA
    gain_per_nC: float = 1.0 / 2400.0  # 80 us at 30 mA above threshold per unit of u
    saturation_nC: float = 12000.0
    encoder_noise_counts: float = 0.0
    node_id: int = 1
    # The muscle's electromechanical delay [ms]: what the stimulation asks for reaches the
    # muscle this much later (drivers.mock.arm.VirtualArm, 0-200 ms), on top of the rig's own
    # timing; ticked at `period_s`, the control period.
    delay_ms: float = 30.0
    period_s: float = 0.01


class _ArmPlant:
    """The simulated patient seen by the virtual arm (drivers never import fesapp)."""

    def __init__(self, patient: SimulatedPatient) -> None:
        self.patient = patient
        self.offset_rad = 0.0  # added to the angle the encoder reports (fault injection)

    def step(self, u: np.ndarray) -> np.ndarray:
        return self.patient.step(u) + self.offset_rad

    def reset(self) -> None:
        self.patient.reset()
