"""Norm-optimal ILC (emmilc.md section 3): the lifted definition and the along-the-trial form.

Each trial minimises `||B r~ - y_{k+1}||_Q^2 + ||u_{k+1} - u_k||^2`. The lifted form is the
definition (tests, small N); the Riccati form is what runs on the rig, one sample at a time, with
an observer gain `O` that adds feedback within the trial (`O = 0` reproduces the lifted update).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesapp.control.plant import Plant
from fesapp.control.recurrence import LinearRecurrence


def weight_matrix(Q: float | np.ndarray, o: int) -> np.ndarray:
    """The tracking weight as an (o, o) symmetric positive definite matrix."""
    Qm = np.asarray(Q, dtype=float)
    Qm = Qm * np.eye(o) if Qm.ndim == 0 else Qm
    if Qm.shape != (o, o) or not np.allclose(Qm, Qm.T):
        raise ValueError(f"Q must be a positive scalar or a symmetric {o}x{o} matrix")
    if np.any(np.linalg.eigvalsh(Qm) <= 0):
        raise ValueError("Q must be positive definite")
    return Qm


def lifted_learning_gain(G: np.ndarray, Q: float | np.ndarray) -> np.ndarray:
    """`L = (I + Q G^T G)^-1 Q G^T` for the lifted G (N o x N m) and a scalar Q or (o, o) Q."""
    Gm = np.asarray(G, dtype=float)
    No, Nm = Gm.shape
    Qm = np.asarray(Q, dtype=float)
    QG = float(Qm) * Gm if Qm.ndim == 0 else np.kron(np.eye(No // Qm.shape[0]), Qm) @ Gm
    return np.linalg.solve(np.eye(Nm) + Gm.T @ QG, QG.T)


def lifted_update(u: np.ndarray, e: np.ndarray, G: np.ndarray, Q: float | np.ndarray) -> np.ndarray:
    """`u_{k+1} = u_k + L e_k` on flat (time-major) vectors."""
    return np.ravel(u) + lifted_learning_gain(G, Q) @ np.ravel(e)


@dataclass(frozen=True)
class RiccatiGains:
    """Data-independent gains of the along-the-trial form for one plant and horizon N.

    K (N+1, n, n); Phi (N, m, n); and for the costate `xi(t) = P(t) e(t) + R(t) xi(t+1)`:
    P (N, n, o) = M(t) C^T Q, R (N, n, n) = M(t) A^T with M(t) = (I + K(t) B B^T)^-1."""

    plant: Plant
    Q: np.ndarray
    K: np.ndarray
    Phi: np.ndarray
    P: np.ndarray
    R: np.ndarray
    _costate: LinearRecurrence
    _closed_loop: LinearRecurrence

    @property
    def N(self) -> int:
        return self.Phi.shape[0]


def riccati_gains(plant: Plant, N: int, Q: float | np.ndarray) -> RiccatiGains:
    """`K(N) = 0`, `K(t) = C^T Q C + A^T K(t+1) (I + B B^T K(t+1))^-1 A`,
    `Phi(t) = (I + B^T K(t+1) B)^-1 B^T K(t+1) A`."""
    return riccati_gains_many([plant], N, Q)[0]


def riccati_gains_many(plants: list[Plant], N: int, Q: float | np.ndarray) -> list[RiccatiGains]:
    """`riccati_gains` for plants of equal sizes at once (vectorised over the plants)."""
    A = np.stack([p.A for p in plants])
    B = np.stack([p.B for p in plants])
    C = np.stack([p.C for p in plants])
    D, n, m = B.shape
    Qm = weight_matrix(Q, C.shape[1])
    At, Bt, Ct = (X.transpose(0, 2, 1) for X in (A, B, C))
    CQC = Ct @ Qm @ C
    BBt = B @ Bt
    K = np.zeros((D, N + 1, n, n))
    Phi = np.zeros((D, N, m, n))
    eye_n, eye_m = np.eye(n), np.eye(m)
    if m == 1:
        _riccati_single_input(A, B, CQC, K, Phi)
        # M(t) = (I + K b b^T)^-1 = I - K b b^T / (1 + b^T K b) (Sherman-Morrison).
        KB = K[:, :N] @ B[:, None]
        M = eye_n - (KB @ Bt[:, None]) / (1.0 + Bt[:, None] @ KB)
    else:
        M = np.zeros((D, N, n, n))
        for t in range(N - 1, -1, -1):
            Kn = K[:, t + 1]
            Phi[:, t] = np.linalg.solve(eye_m + Bt @ Kn @ B, Bt @ Kn @ A)
            Kt = CQC + At @ Kn @ np.linalg.solve(eye_n + BBt @ Kn, A)
            K[:, t] = 0.5 * (Kt + Kt.transpose(0, 2, 1))
            M[:, t] = np.linalg.inv(eye_n + K[:, t] @ BBt)
    P = M @ (Ct @ Qm)[:, None]
    R = M @ At[:, None]
    out = []
    for d, plant in enumerate(plants):
        # Costate backwards in time = a forward recurrence in reversed time s = N-1-t:
        # z(s+1) = R(N-1-s) z(s) + P(N-1-s) e(N-1-s), with z(s+1) = xi(N-1-s).
        costate = LinearRecurrence(R[d, ::-1][None])
        # Nominal closed loop of the increment: dx(t+1) = (A - B Phi(t)) dx(t) + B ff(t).
        closed = LinearRecurrence((A[d][None] - B[d][None] @ Phi[d])[None])
        out.append(RiccatiGains(plant, Qm, K[d], Phi[d], P[d], R[d], costate, closed))
    return out


def _riccati_single_input(
    A: np.ndarray, B: np.ndarray, CQC: np.ndarray, K: np.ndarray, Phi: np.ndarray
) -> None:
    """The backward Riccati sweep for one input (m = 1, the plants of one joint), filling K and
    Phi in place. With a scalar `s = 1 + b^T K b` the two solves of the general sweep become
    divisions: `Phi = b^T K A / s` and `(I + b b^T K)^-1 A = A - b Phi` (Sherman-Morrison), the
    same gains to round-off at a fraction of the cost (no LAPACK call per sample)."""
    N = Phi.shape[1]
    if A.shape[1] == 2 and len(A) <= _FLOAT_SWEEP_MAX:
        for d in range(len(A)):
            _riccati_joint(A[d], B[d, :, 0], CQC[d], K[d], Phi[d, :, 0])
        return
    At = A.transpose(0, 2, 1)
    for t in range(N - 1, -1, -1):
        Kn = K[:, t + 1]
        KB = Kn @ B  # (D, n, 1); K symmetric, so b^T K A = (K b)^T A
        ph = (KB.transpose(0, 2, 1) @ A) / (1.0 + B.transpose(0, 2, 1) @ KB)
        Phi[:, t] = ph
        Kt = CQC + At @ (Kn @ (A - B @ ph))
        K[:, t] = 0.5 * (Kt + Kt.transpose(0, 2, 1))


_FLOAT_SWEEP_MAX = 8  # up to this many plants, a sweep in Python floats beats numpy's overhead


def _riccati_joint(
    A: np.ndarray, b: np.ndarray, CQC: np.ndarray, K: np.ndarray, Phi: np.ndarray
) -> None:
    """`_riccati_single_input` for one plant of one joint (n = 2) in Python floats: numpy's call
    overhead on 2x2 matrices is ~20x the arithmetic, and N is 400 samples per trial."""
    (a00, a01), (a10, a11) = A.tolist()
    b0, b1 = b.tolist()
    (c00, c01), (c10, c11) = CQC.tolist()
    k00 = k01 = k11 = 0.0
    Ks, Ph = [], []
    for _ in range(Phi.shape[0]):
        p0, p1 = k00 * b0 + k01 * b1, k01 * b0 + k11 * b1  # K b
        s = 1.0 + (b0 * p0 + b1 * p1)
        f0, f1 = (p0 * a00 + p1 * a10) / s, (p0 * a01 + p1 * a11) / s  # Phi
        g00, g01, g10, g11 = a00 - b0 * f0, a01 - b0 * f1, a10 - b1 * f0, a11 - b1 * f1
        h00, h01 = k00 * g00 + k01 * g10, k00 * g01 + k01 * g11  # K (A - b Phi)
        h10, h11 = k01 * g00 + k11 * g10, k01 * g01 + k11 * g11
        t01 = c01 + (a00 * h01 + a10 * h11)
        t10 = c10 + (a01 * h00 + a11 * h10)
        k00 = c00 + (a00 * h00 + a10 * h10)
        k11 = c11 + (a01 * h01 + a11 * h11)
        k01 = 0.5 * (t01 + t10)
        Ph.append((f0, f1))
        Ks.append((k00, k01, k01, k11))
    Phi[:] = np.array(Ph[::-1])
    K[:-1] = np.array(Ks[::-1]).reshape(-1, 2, 2)


def costate(gains: RiccatiGains, e: np.ndarray) -> np.ndarray:
    """`xi(0..N)` (N+1, n) from the tracking error e (N, o): `xi(N) = 0`,
    `xi(t) = (I + K(t) B B^T)^-1 (C^T Q e(t) + A^T xi(t+1))`."""
    N = gains.N
    e = np.asarray(e, dtype=float).reshape(N, -1)
    h = np.einsum("tno,to->tn", gains.P, e)
    z = gains._costate.solve(h[::-1][None])[0]  # z(s), s = 0..N; xi(t) = z(N - t)
    return z[::-1]


def feedforward(gains: RiccatiGains, e: np.ndarray) -> np.ndarray:
    """`B^T xi(t+1)` for t = 0..N-1, shape (N, m): the input change if the state did not move."""
    xi = costate(gains, e)
    return xi[1:] @ gains.plant.B


def nominal_increment(gains: RiccatiGains, ff: np.ndarray) -> np.ndarray:
    """`u_{k+1} - u_k` (N, m) when the plant behaves as the model (O = 0): equals `L e_k`."""
    B = gains.plant.B
    dx = gains._closed_loop.solve((ff @ B.T)[None])[0]  # dx(0..N)
    return ff - np.einsum("tmn,tn->tm", gains.Phi, dx[:-1])


class Observer:
    """`xhat(t+1) = A xhat(t) + B v(t) + O (C xhat(t) - y(t))`, `xhat(0) = 0`, for one plant and
    horizon, solved in one banded call. `v` is the total plant input (voluntary effort plus FES);
    without `y` the trajectory is the open-loop model's."""

    def __init__(self, plant: Plant, N: int, O: np.ndarray | None = None) -> None:
        self.plant, self.N = plant, N
        self.O = None if O is None or not np.any(O) else np.asarray(O, dtype=float)
        A_obs = plant.A if self.O is None else plant.A + self.O @ plant.C
        self._open = LinearRecurrence(np.broadcast_to(plant.A, (1, N, plant.n, plant.n)))
        self._closed = (
            self._open
            if self.O is None
            else LinearRecurrence(np.broadcast_to(A_obs, (1, N, plant.n, plant.n)))
        )

    def states(self, v: np.ndarray, y: np.ndarray | None = None) -> np.ndarray:
        """xhat(0..N-1), shape (N, n)."""
        p = self.plant
        g = np.asarray(v, dtype=float).reshape(self.N, p.m) @ p.B.T
        if self.O is None or y is None:
            return self._open.solve(g[None])[0, :-1]
        g = g - np.asarray(y, dtype=float).reshape(self.N, p.o) @ self.O.T
        return self._closed.solve(g[None])[0, :-1]

    def states_pair(
        self, v_open: np.ndarray, v: np.ndarray, y: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """`(states(v_open), states(v, y))`, in one solve where both run the open model (no
        observer gain): two right-hand sides of the same recurrence, each column computed
        as alone (the recurrence's operations are elementwise), so the same numbers."""
        if self.O is not None and y is not None:
            return self.states(v_open), self.states(v, y)
        p = self.plant
        g = np.stack(
            [np.asarray(a, dtype=float).reshape(self.N, p.m) @ p.B.T for a in (v_open, v)],
            axis=-1,
        )
        x = self._open.solve(g[None])[0, :-1]
        return np.ascontiguousarray(x[..., 0]), np.ascontiguousarray(x[..., 1])


class TrialStepper:
    """The along-the-trial NOILC input, one sample at a time (what the rig runs at 100 Hz).

    At sample t: `input(t)` gives `u(t) = u_prev(t) - Phi(t) (xhat(t) - xhat_prev(t)) + ff(t)`;
    after the input was applied (possibly clamped), `update(t, u_applied, y_t)` advances
    `xhat(t+1) = A xhat + B (H r~(t) + u_applied) + O (C xhat - y_t)`. Learning sees the applied
    input, never the requested one."""

    def __init__(
        self,
        gains: RiccatiGains,
        u_prev: np.ndarray,
        xhat_prev: np.ndarray,
        ff: np.ndarray,
        voluntary: np.ndarray,
        O: np.ndarray | None = None,
        planned: np.ndarray | None = None,
    ) -> None:
        p = gains.plant
        self.gains = gains
        self._planned = planned
        self.u_prev = np.asarray(u_prev, dtype=float).reshape(gains.N, p.m)
        self.xhat_prev = np.asarray(xhat_prev, dtype=float)
        self.ff = np.asarray(ff, dtype=float)
        self.voluntary = np.asarray(voluntary, dtype=float).reshape(gains.N, p.m)
        self.O = None if O is None or not np.any(O) else np.asarray(O, dtype=float)
        self.xhat = np.zeros(p.n)
        self._t = 0

    @property
    def N(self) -> int:
        return self.gains.N

    def planned_input(self) -> np.ndarray | None:
        """The whole trial's input (N, m) when it does not depend on the measurements (O = 0)
        and every requested input is applied: `u_prev + L e`, what `input(t)` gives sample by
        sample (the model's state then moves as xhat_prev plus the nominal increment). None
        with an observer gain: the input then reacts to y within the trial."""
        if self.O is not None:
            return None
        if self._planned is None:
            self._planned = self.u_prev + nominal_increment(self.gains, self.ff)
        return self._planned.copy()

    def input(self, t: int) -> np.ndarray:
        if t != self._t:
            raise ValueError(f"samples must be stepped in order: expected t={self._t}, got {t}")
        dx = self.xhat - self.xhat_prev[t]
        return self.u_prev[t] - self.gains.Phi[t] @ dx + self.ff[t]

    def update(self, t: int, u_applied: np.ndarray, y: np.ndarray | None = None) -> None:
        if t != self._t:
            raise ValueError(f"samples must be stepped in order: expected t={self._t}, got {t}")
        p = self.gains.plant
        x = self.xhat
        nxt = p.A @ x + p.B @ (self.voluntary[t] + np.asarray(u_applied, dtype=float))
        if self.O is not None:
            if y is None:
                raise ValueError("an observer gain O needs the measured output y(t)")
            nxt = nxt + self.O @ (p.C @ x - np.asarray(y, dtype=float).reshape(p.o))
        self.xhat = nxt
        self._t += 1

    def missed(self, t: int, u_applied: np.ndarray) -> None:
        """Sample t was missed (no measurement; the input held at `u_applied`): the model's
        state advances without the observer's correction."""
        if t != self._t:
            raise ValueError(f"samples must be stepped in order: expected t={self._t}, got {t}")
        p = self.gains.plant
        self.xhat = p.A @ self.xhat + p.B @ (self.voluntary[t] + np.asarray(u_applied, float))
        self._t += 1


class CheckStepper:
    """A check trial's input (clinical mode, fesapp.control.clinical.checks): a fixed fraction
    of the learned input, open loop. With the learned input the arm follows the intended movement
    whatever the patient's k is (`y = F (u + k (B r~ - y))`: k only multiplies the tracking
    error), so k can only be measured on a trial that leaves some error for the patient's own
    effort to act on. No feedback within the trial: it would take the reduction back."""

    def __init__(self, planned: np.ndarray, assistance: float) -> None:
        if not 0.0 <= assistance < 1.0:
            raise ValueError(f"a check trial's assistance must be in [0, 1), got {assistance!r}")
        self.assistance = float(assistance)
        self._planned = assistance * np.asarray(planned, dtype=float)
        self._t = 0

    @property
    def N(self) -> int:
        return len(self._planned)

    def planned_input(self) -> np.ndarray:
        return self._planned.copy()

    def input(self, t: int) -> np.ndarray:
        if t != self._t:
            raise ValueError(f"samples must be stepped in order: expected t={self._t}, got {t}")
        return self._planned[t].copy()

    def update(self, t: int, u_applied: np.ndarray, y: np.ndarray | None = None) -> None:
        if t != self._t:
            raise ValueError(f"samples must be stepped in order: expected t={self._t}, got {t}")
        self._t += 1

    def missed(self, t: int, u_applied: np.ndarray) -> None:
        """Sample t was missed: open loop, nothing to observe."""
        self.update(t, u_applied)


def check_observer(plants: list[Plant], O: np.ndarray) -> None:
    """Refuse an observer gain that makes `A + O C` unstable for some candidate: within a trial
    the state estimate would diverge (overflow) instead of following the arm."""
    for p in plants:
        rho = float(np.max(np.abs(np.linalg.eigvals(p.A + O @ p.C))))
        if not rho < 1.0:
            raise ValueError(
                f"observer gain O = {O.ravel().tolist()} makes the observer unstable "
                f"(spectral radius {rho:.3g} >= 1) for some candidate; use a smaller gain"
            )


def delayed_plant(plant: Plant, d: int) -> Plant:
    """The plant with a pure input delay of d samples, `x(t+1) = A x(t) + B u(t - d)`, as an
    LTI plant of the state `[x; u(t-1); ...; u(t-d)]` (zero at the start of the trial: no input
    before it). Its lifted G is the plant's lifted G times the shift `S_d` (u(t) -> u(t-d)),
    so NOILC on it, `u_{k+1} = u_k + (I + Q G_d^T G_d)^-1 Q G_d^T e_k`, learns with the right
    phase; the last d + 1 inputs of a trial reach no output of it (their gains are 0)."""
    if d <= 0:
        return plant
    n, m, o = plant.n, plant.m, plant.o
    na = n + d * m
    A = np.zeros((na, na))
    A[:n, :n] = plant.A
    A[:n, n + (d - 1) * m :] = plant.B  # the oldest input in the chain reaches the muscle
    for j in range(1, d):  # u(t-j) -> u(t-j-1)
        A[n + j * m : n + (j + 1) * m, n + (j - 1) * m : n + j * m] = np.eye(m)
    B = np.zeros((na, m))
    B[n : n + m] = np.eye(m)
    C = np.zeros((o, na))
    C[:, :n] = plant.C
    return Plant(A=A, B=B, C=C)


def delayed_observer_gain(O: np.ndarray | None, plant: Plant, d: int) -> np.ndarray | None:
    """An observer gain for `delayed_plant(plant, d)`: O on the plant's own state, none on the
    delay chain (the inputs held there are known exactly)."""
    if O is None or d <= 0:
        return O
    return np.vstack([O, np.zeros((d * plant.m, O.shape[1]))])


def hold_tail(u: np.ndarray, d: int) -> np.ndarray:
    """With an input delay of d samples the last d + 1 inputs of a trial reach no output of it,
    so the learning never changes them (their gains are 0); they are held at the last input
    that does count, so a trial ends without a jump in the stimulation."""
    if d <= 0 or len(u) <= d + 1:
        return u
    out = np.array(u, dtype=float, copy=True)
    out[len(u) - d - 1 :] = out[len(u) - d - 2]
    return out
