"""The coupling calibration from a multi-joint session's ramps (fesapp.control.multijoint.
coupling_fit): on the coupled mock arm, a slow ramp of each channel in turn (patient relaxed)
gives each relaxed joint's pull per unit of the others' angles, `c = -gamma / (1 + k)`; with
each joint's k the decoupling's gravity coupling; a joint that did not move refuses it."""

from __future__ import annotations

import numpy as np
import pytest

from fesapp.control.multijoint.arm import CoupledArm, Coupling
from fesapp.control.multijoint.coupling_fit import CouplingFitError, coupling_from_ramps
from fesapp.control.patient import PatientPhase
from fesapp.control.plant import CandidateParams

TS, N = 0.01, 600
K = (0.4, 0.3, 0.5)
GRAVITY = np.array([[0.0, 0.12, 0.04], [0.08, 0.0, 0.1], [0.05, 0.15, 0.0]])  # not symmetric
INERTIA = np.array([[0.0, 0.1, 0.05], [0.1, 0.0, 0.1], [0.05, 0.1, 0.0]])


def _arm(noise: float = 0.0) -> CoupledArm:
    phases = [
        [PatientPhase(1, CandidateParams(z, w, k, 300), delay_ms=d)]
        for z, w, k, d in ((1.0, 6.0, K[0], 30.0), (0.8, 8.0, K[1], 20.0), (1.2, 10.0, K[2], 40.0))
    ]
    return CoupledArm(phases, Coupling(INERTIA, GRAVITY), N, TS, [1.2, 1.0, 0.6], noise, seed=3)


def _ramps(arm: CoupledArm, moved: tuple[int, ...] = (0, 1, 2)) -> dict[int, np.ndarray]:
    """Each channel's slow ramp in turn, the patient relaxed, every joint's angle recorded."""
    out = {}
    for j in range(arm.channels):
        arm.begin_rest(1)
        u = np.zeros((N, arm.channels))
        if j in moved:
            u[50:, j] = np.linspace(0.0, 1.2, N - 50)  # ~0.25 rad/s: seconds, as a ramp is
        out[j] = np.array([arm.step(u[t]) for t in range(N)])
    return out


def test_the_ramps_give_the_gravity_coupling_per_unit_of_stiffness():
    cal = coupling_from_ramps(_ramps(_arm()), TS)
    truth = -GRAVITY / (1.0 + np.array(K))[:, None]
    off = ~np.eye(3, dtype=bool)
    assert np.allclose(cal.c[off], truth[off], rtol=0.08, atol=2e-3), cal.c
    # with each joint's k, the model's gravity coupling (inertia: not observable on a ramp)
    model = cal.coupling(K)
    assert np.allclose(model.gravity, GRAVITY, rtol=0.08, atol=3e-3), model.gravity
    assert not model.inertia.any()
    # the joint's own stiffness (1 + k) scales it: a wrong k scales the coupling with it
    assert np.allclose(cal.gravity([0.0, 0.0, 0.0]), -cal.c)


def test_measurement_noise_and_missed_samples_leave_it_within_a_tenth():
    ramps = _ramps(_arm(noise=np.radians(0.5)))
    ramps[1][200:212] = np.nan  # a host stall in the middle of the elbow's ramp
    cal = coupling_from_ramps(ramps, TS)
    off = ~np.eye(3, dtype=bool)
    assert np.allclose(cal.coupling(K).gravity[off], GRAVITY[off], rtol=0.1, atol=5e-3)
    assert np.all(cal.se[off] > 0) and np.all(cal.se[off] < 0.01)
    assert cal.samples == (2 * N, 2 * N, 2 * N)


def test_a_joint_that_did_not_move_is_refused_by_name():
    with pytest.raises(CouplingFitError, match="did not move enough"):
        coupling_from_ramps(_ramps(_arm(), moved=(0, 2)), TS)
    ramps = _ramps(_arm())
    del ramps[2]
    with pytest.raises(CouplingFitError, match=r"no ramp of joint\(s\) \[2\]"):
        coupling_from_ramps(ramps, TS)
    with pytest.raises(CouplingFitError, match="must be"):
        coupling_from_ramps({0: np.zeros((10, 3)), 1: np.zeros((10, 3)), 2: np.zeros((10, 3))}, TS)
