import itertools

import numpy as np
import pytest

from fesapp.control.bank import CandidateBank
from fesapp.control.config import engine_config
from fesapp.control.engine import EmmilcEngine
from fesapp.control.noilc import lifted_learning_gain
from fesapp.control.patient import PatientPhase, SimulatedPatient
from fesapp.control.plant import CandidateParams, candidate_plant, lifted
from fesapp.control.reference import minimum_jerk
from fesapp.control.scenario import run_trial, simulate
from fesapp.scenarios import builtin as builtin_scenario

GRID = {"zeta": [0.7, 1.0], "omega": [5.0, 8.0], "k": [0.3, 0.5], "T": [60, 80]}
N, TS = 120, 0.01


def small_setup(truth=(1.0, 5.0, 0.5, 80), **options):
    bank = CandidateBank.from_grid(GRID)
    config = engine_config(N=N, Ts=TS, kernel=(2.0,), Q=10.0, **options)
    patient = SimulatedPatient([PatientPhase(1, CandidateParams(*truth))], N, TS, (2.0,))
    return bank, config, patient


def test_true_plant_in_the_bank_is_selected_and_learning_converges():
    bank, config, patient = small_setup()
    engine = EmmilcEngine(bank, config)
    errors = []
    for k in range(1, 9):
        u, y = run_trial(patient, engine, k)
        up = engine.update(u, y)
        errors.append(np.linalg.norm(patient.intention(k) - y))
    assert up.params == CandidateParams(1.0, 5.0, 0.5, 80)
    assert errors[-1] < 0.05 * errors[0]
    assert all(b < a for a, b in itertools.pairwise(errors[1:]))


def test_reset_semantics_after_switch_use_zero_memory():
    bank, config, patient = small_setup()
    engine = EmmilcEngine(bank, config)
    u1, y1 = run_trial(patient, engine, 1)
    up = engine.update(u1, y1)
    assert up.memory_reset and not up.switched
    c = up.params
    G = lifted(candidate_plant(c.zeta, c.omega, c.k, TS), N)
    e = minimum_jerk(2.0, c.T, N) - y1
    expected = lifted_learning_gain(G, config.paper.Q) @ e.ravel()
    np.testing.assert_allclose(up.next_input.ravel(), expected, atol=1e-9)
    np.testing.assert_allclose(up.reference, minimum_jerk(2.0, c.T, N))


def exact_output(c, u):
    G = lifted(candidate_plant(c.zeta, c.omega, c.k, TS), N)
    return (G @ (u + c.k * minimum_jerk(2.0, c.T, N)).ravel()).reshape(N, 1), G


@pytest.mark.parametrize("on_switch", ["reset", "carry"])
def test_switch_semantics_reset_and_carry(on_switch):
    bank = CandidateBank.from_grid({"zeta": [0.7, 1.0], "omega": [5.0], "k": [0.5], "T": [80]})
    config = engine_config(N=N, Ts=TS, kernel=(2.0,), Q=10.0, on_switch=on_switch)
    engine = EmmilcEngine(bank, config)
    y1, _ = exact_output(bank[0], np.zeros((N, 1)))
    assert engine.update(np.zeros((N, 1)), y1).index == 0
    u2 = 3.0 * np.sin(np.arange(N) / 9.0)[:, None]  # large, so trial 2 outweighs trial 1
    y2, G1 = exact_output(bank[1], u2)
    up = engine.update(u2, y2)
    assert up.switched and up.index == 1
    step = lifted_learning_gain(G1, config.paper.Q) @ (minimum_jerk(2.0, 80, N) - y2).ravel()
    start = np.zeros(N) if on_switch == "reset" else u2.ravel()
    assert up.memory_reset == (on_switch == "reset")
    np.testing.assert_allclose(up.next_input.ravel(), start + step, atol=1e-9)


def test_stepper_reproduces_nominal_next_input_with_zero_observer():
    bank, config, patient = small_setup(truth=(0.7, 8.0, 0.3, 60))
    engine = EmmilcEngine(bank, config)
    u, y = run_trial(patient, engine, 1)
    up = engine.update(u, y)
    # drive the stepper with the selected model's own outputs: it must give next_input
    c = up.params
    model = candidate_plant(c.zeta, c.omega, c.k, TS)
    st = engine.stepper()
    x = np.zeros(2)
    uu = np.zeros((N, 1))
    vol = c.k * minimum_jerk(2.0, c.T, N)
    for t in range(N):
        uu[t] = st.input(t)
        st.update(t, uu[t], model.C @ x)
        x = model.A @ x + model.B @ (vol[t] + uu[t])
    np.testing.assert_allclose(uu, up.next_input, atol=1e-9)


def test_forgetting_changes_residual_memory():
    bank, config, _ = small_setup(forgetting=0.5)
    engine = EmmilcEngine(bank, config)
    rng = np.random.default_rng(1)
    u, y = np.zeros((N, 1)), rng.normal(size=(N, 1))
    a = engine.update(u, y)
    b = engine.update(u, y)
    np.testing.assert_allclose(b.residuals, 0.5 * a.residuals + b.increments, rtol=1e-12)


@pytest.mark.parametrize(
    "bad",
    [
        dict(dwell=0),
        dict(on_switch="keep"),
        dict(forgetting=0.0),
        dict(Q=-1.0),
        dict(observer_gain=(1.0,)),
    ],
)
def test_bad_configuration_is_refused(bad):
    with pytest.raises(ValueError):
        engine_config(**bad)


def test_nan_data_is_refused_without_changing_state():
    bank, config, _ = small_setup()
    engine = EmmilcEngine(bank, config)
    y = np.zeros((N, 1))
    y[5] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        engine.update(np.zeros((N, 1)), y)
    assert engine.trial == 0 and engine.selection is None


def test_paper_scenario_end_to_end_is_reproducible():
    sc = builtin_scenario("paper")
    first = [r.summary() for r in simulate(sc)]
    again = [r.summary() for r in simulate(sc)]
    assert len(first) == 40 and first == again
    # before fatigue the selection is near the truth (omega 5, k 0.5) and the error falls
    assert first[13]["selected"]["omega"] == 5.0 and first[13]["selected"]["k"] == 0.5
    assert first[13]["error_intent"] < 0.2 * first[0]["error_intent"]
    # after fatigue (zeta 0.7, omega 8, k 0.3, T 200) the bank ends on the nearest candidate
    # with the closest duration in the grid
    assert first[-1]["selected"] == {"zeta": 0.7, "omega": 8.0, "k": 0.3, "T": 220}
    assert first[-1]["error_reference"] < 0.01 * first[28]["error_reference"] + 0.2
