"""The single-input and single-output gain sweeps (issue 13: speed) against the general matrix
formulas they replace, and the per-plant float sweep against the batched one."""

import numpy as np

from fesapp.control.noilc import riccati_gains_many
from fesapp.control.plant import candidate_plant
from fesapp.control.residuals import kalman_gains

N = 120
PLANTS = [
    candidate_plant(z, w, k, 0.01)
    for z, w, k in [(1.0, 5.0, 0.5), (0.4, 11.0, 0.2), (1.6, 2.0, 0.8), (0.7, 8.0, 0.3)]
]


def general_riccati(plant, N, Q):
    """The general sweep (two solves and an inverse per sample), written out."""
    A, B, C = plant.A, plant.B, plant.C
    n, m = B.shape
    K = np.zeros((N + 1, n, n))
    Phi = np.zeros((N, m, n))
    M = np.zeros((N, n, n))
    for t in range(N - 1, -1, -1):
        Kn = K[t + 1]
        Phi[t] = np.linalg.solve(np.eye(m) + B.T @ Kn @ B, B.T @ Kn @ A)
        Kt = Q * C.T @ C + A.T @ Kn @ np.linalg.solve(np.eye(n) + B @ B.T @ Kn, A)
        K[t] = 0.5 * (Kt + Kt.T)
        M[t] = np.linalg.inv(np.eye(n) + K[t] @ B @ B.T)
    return K, Phi, M @ C.T * Q, M @ A.T


def test_single_input_riccati_equals_the_general_sweep():
    # 4 plants take the float sweep, 12 the batched one: both against the definition
    for plants in (PLANTS, PLANTS * 3):
        for plant, g in zip(plants, riccati_gains_many(plants, N, 10.0), strict=True):
            K, Phi, P, R = general_riccati(plant, N, 10.0)
            for got, want in ((g.K, K), (g.Phi, Phi), (g.P, P), (g.R, R)):
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13 * np.abs(want).max())


def test_single_output_kalman_gains_equal_the_general_filter():
    L, W = kalman_gains(PLANTS, N)
    for d, p in enumerate(PLANTS):
        Sigma = np.zeros((2, 2))
        for t in range(N):
            S = p.C @ Sigma @ p.C.T + np.eye(1)
            Lt = Sigma @ p.C.T @ np.linalg.inv(S)
            np.testing.assert_allclose(L[d, t], Lt, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(W[d, t], np.linalg.inv(np.linalg.cholesky(S)), rtol=1e-12)
            Sigma = p.A @ (Sigma - Lt @ p.C @ Sigma) @ p.A.T + p.B @ p.B.T
            Sigma = 0.5 * (Sigma + Sigma.T)
