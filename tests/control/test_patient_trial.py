"""A whole trial at once (issue 13: speed) against the sample-by-sample loop it replaces."""

import numpy as np
import pytest

from fesapp.control.bank import CandidateBank
from fesapp.control.config import engine_config
from fesapp.control.engine import EmmilcEngine
from fesapp.control.patient import SimulatedPatient, parse_schedule
from fesapp.control.scenario import run_trial

N = 150
SCHEDULE = parse_schedule(
    [
        {"from_trial": 1, "zeta": 1.0, "omega": 5.0, "k": 0.5, "T": 120},
        {"from_trial": 3, "zeta": 0.4, "omega": 8.0, "k": 0.3, "T": 90},
    ]
)


def loop(patient, trial, u):
    """The sample-by-sample trial of the mock rig's virtual arm."""
    patient.begin_trial(trial)
    y_true, y = np.empty_like(u), np.empty_like(u)
    for t in range(len(u)):
        y_true[t] = patient.true_output()
        y[t] = patient.output()
        patient.step(u[t])
    return y_true, y


@pytest.mark.parametrize("kernel", [(2.0,), (1.5, -0.7)])
@pytest.mark.parametrize("noise", [0.0, 0.03])
def test_whole_trial_equals_the_sample_loop_noise_included(kernel, noise):
    a = SimulatedPatient(SCHEDULE, N, 0.01, kernel, noise_std=noise, seed=4)
    b = SimulatedPatient(SCHEDULE, N, 0.01, kernel, noise_std=noise, seed=4)
    rng = np.random.default_rng(1)
    for trial in (1, 2, 3, 4):
        u = rng.normal(0.0, 0.5, (N, len(kernel)))
        want_true, want = loop(a, trial, u)
        got_true, got = b.run_trial(trial, u)
        np.testing.assert_allclose(got_true, want_true, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b._x, a._x, rtol=0, atol=1e-12)  # left where the loop is
        assert b._t == a._t
    if noise:  # the same noise stream afterwards
        assert a.output()[0] == pytest.approx(b.output()[0], abs=1e-12)


def test_run_trial_without_observer_equals_the_stepper_loop():
    bank = CandidateBank.from_grid(
        {"zeta": [0.7, 1.0], "omega": [5.0, 8.0], "k": [0.3, 0.5], "T": [90, 120]}
    )
    config = engine_config(N=N)
    fast, slow = EmmilcEngine(bank, config), EmmilcEngine(bank, config)
    pa = SimulatedPatient(SCHEDULE, N, 0.01, (2.0,), noise_std=0.02, seed=2)
    pb = SimulatedPatient(SCHEDULE, N, 0.01, (2.0,), noise_std=0.02, seed=2)
    for trial in range(1, 6):
        u, y = run_trial(pa, fast, trial)
        stepper = slow.stepper()
        pb.begin_trial(trial)
        uu, yy = np.zeros((N, 1)), np.empty((N, 1))
        for t in range(N):
            yy[t] = pb.output()
            if stepper is not None:
                uu[t] = stepper.input(t)
                stepper.update(t, uu[t], yy[t])
            pb.step(uu[t])
        np.testing.assert_allclose(u, uu, rtol=0, atol=1e-12)
        np.testing.assert_allclose(y, yy, rtol=0, atol=1e-12)
        a, b = fast.update(u, y), slow.update(uu, yy)
        assert a.index == b.index
