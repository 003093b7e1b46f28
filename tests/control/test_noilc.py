"""NOILC: the Riccati (along-the-trial) form against the lifted definition, and convergence."""

import itertools

import numpy as np
import pytest

from fesapp.control.noilc import (
    Observer,
    TrialStepper,
    delayed_observer_gain,
    delayed_plant,
    feedforward,
    lifted_learning_gain,
    lifted_update,
    nominal_increment,
    riccati_gains,
    riccati_gains_many,
)
from fesapp.control.plant import candidate_plant, lifted, simulate
from fesapp.control.reference import minimum_jerk


def run_stepper_on_model(plant, gains, u_prev, ref, voluntary, O=None):
    """One trial of the Riccati form against the model itself (the patient = the model)."""
    N = gains.N
    obs = Observer(plant, N, O)
    y_prev = simulate(plant, voluntary + u_prev)
    xhat_prev = obs.states(voluntary + u_prev, y_prev)
    ff = feedforward(gains, ref - y_prev)
    stepper = TrialStepper(gains, u_prev, xhat_prev, ff, voluntary, O)
    x = np.zeros(plant.n)
    u = np.zeros_like(u_prev)
    for t in range(N):
        y_t = plant.C @ x
        u[t] = stepper.input(t)
        stepper.update(t, u[t], y_t)
        x = plant.A @ x + plant.B @ (voluntary[t] + u[t])
    return u, ff


@pytest.mark.parametrize("params", [(1.0, 5.0, 0.5), (0.4, 11.0, 0.1), (1.6, 2.0, 0.8)])
def test_riccati_with_zero_observer_equals_lifted_over_trials(params):
    N, Ts, Q = 120, 0.01, 10.0
    plant = candidate_plant(*params, Ts)
    gains = riccati_gains(plant, N, Q)
    G = lifted(plant, N)
    ref = minimum_jerk(2.0, 80, N)
    voluntary = params[2] * ref
    u_lift = np.zeros((N, 1))
    u_ric = np.zeros((N, 1))
    for _ in range(5):
        y = simulate(plant, voluntary + u_lift)
        u_lift = lifted_update(u_lift, ref - y, G, Q).reshape(N, 1)
        u_ric, _ = run_stepper_on_model(plant, gains, u_ric, ref, voluntary)
        scale = np.abs(u_lift).max()
        np.testing.assert_allclose(u_ric, u_lift, rtol=0, atol=1e-9 * scale)
    y = simulate(plant, voluntary + u_lift)
    inc = nominal_increment(gains, feedforward(gains, ref - y))
    L = lifted_learning_gain(G, Q)
    np.testing.assert_allclose(inc.ravel(), L @ (ref - y).ravel(), atol=1e-9 * np.abs(inc).max())


def test_riccati_two_channels_matches_lifted():
    N, Ts, Q = 50, 0.02, 4.0
    plant = candidate_plant(0.7, 8.0, 0.3, Ts, channels=2)
    gains = riccati_gains(plant, N, Q)
    G = lifted(plant, N)
    ref = minimum_jerk([1.0, 0.5], 30, N)
    y = simulate(plant, 0.3 * ref)
    inc = nominal_increment(gains, feedforward(gains, ref - y))
    np.testing.assert_allclose(
        inc.ravel(), lifted_learning_gain(G, Q) @ (ref - y).ravel(), atol=1e-10
    )


def test_exact_model_error_strictly_decreases_with_the_spec_contraction():
    N, Ts, Q = 150, 0.01, 10.0
    plant = candidate_plant(1.0, 5.0, 0.5, Ts)
    G = lifted(plant, N)
    ref = minimum_jerk(2.0, 100, N).ravel()
    voluntary = 0.5 * ref
    M = np.linalg.inv(np.eye(N) + Q * G @ G.T)
    u = np.zeros(N)
    e = ref - G @ (voluntary + u)
    norms = [np.linalg.norm(e)]
    for _ in range(12):
        u = lifted_update(u, e, G, Q)
        e_next = ref - G @ (voluntary + u)
        np.testing.assert_allclose(e_next, M @ e, atol=1e-10)
        norms.append(np.linalg.norm(e_next))
        e = e_next
    assert all(b < a for a, b in itertools.pairwise(norms))
    assert norms[-1] < 0.5 * norms[0]


def test_stepper_refuses_out_of_order_samples():
    plant = candidate_plant(1.0, 5.0, 0.5, 0.01)
    gains = riccati_gains(plant, 10, 1.0)
    st = TrialStepper(
        gains, np.zeros((10, 1)), np.zeros((10, 2)), np.zeros((10, 1)), np.zeros((10, 1))
    )
    st.input(0)
    with pytest.raises(ValueError, match="in order"):
        st.input(3)


def test_observer_gain_adds_feedback_that_helps_under_mismatch():
    # The model is slower than the plant; with O the within-trial feedback reduces the error.
    N, Ts, Q = 200, 0.01, 10.0
    model = candidate_plant(1.3, 5.0, 0.5, Ts)
    true = candidate_plant(0.7, 8.0, 0.3, Ts)
    gains = riccati_gains(model, N, Q)
    ref = minimum_jerk(2.0, 150, N)
    vol_model, vol_true = 0.5 * ref, 0.3 * ref
    errors = {}
    for name, O in {"open": None, "observer": np.array([[-0.5], [-5.0]])}.items():
        obs = Observer(model, N, O)
        u_prev = np.zeros((N, 1))
        y_prev = simulate(true, vol_true + u_prev)
        for _ in range(3):
            ff = feedforward(gains, ref - y_prev)
            st = TrialStepper(
                gains, u_prev, obs.states(vol_model + u_prev, y_prev), ff, vol_model, O
            )
            x = np.zeros(2)
            u = np.zeros((N, 1))
            y = np.zeros((N, 1))
            for t in range(N):
                y[t] = true.C @ x
                u[t] = st.input(t)
                st.update(t, u[t], y[t])
                x = true.A @ x + true.B @ (vol_true[t] + u[t])
            u_prev, y_prev = u, y
        errors[name] = np.linalg.norm(ref - y_prev)
    assert errors["observer"] < errors["open"]


def test_batched_riccati_equals_single():
    plants = [candidate_plant(z, w, k, 0.01) for z, w, k in [(1.0, 5.0, 0.5), (0.4, 11, 0.2)]]
    many = riccati_gains_many(plants, 40, 10.0)
    for plant, g in zip(plants, many, strict=True):
        one = riccati_gains(plant, 40, 10.0)
        np.testing.assert_allclose(g.K, one.K, rtol=1e-12)
        np.testing.assert_allclose(g.Phi, one.Phi, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("O", [None, np.array([[0.3], [1.0]])])
def test_the_observers_pair_of_states_is_two_calls(O):
    """The engine's model motion from the voluntary effort alone and the observed states of
    the last trial in one solve: each the numbers of its own call, bit for bit."""
    rng = np.random.default_rng(7)
    plant = candidate_plant(0.8, 6.0, 0.4, 0.01)
    for d in (0, 3):
        p = delayed_plant(plant, d)
        obs = Observer(p, 120, delayed_observer_gain(O, plant, d))
        v0, v, y = (rng.standard_normal((120, 1)) for _ in range(3))
        a, b = obs.states_pair(v0, v, y)
        assert np.array_equal(a, obs.states(v0)) and np.array_equal(b, obs.states(v, y))
        a, b = obs.states_pair(v0, v)
        assert np.array_equal(a, obs.states(v0)) and np.array_equal(b, obs.states(v))
