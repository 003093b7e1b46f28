"""The multi-joint controller: one single-joint EMMILC engine per joint (decentralised).

Design (docs/control.md, "Several joints"): joint j has its own candidate bank (the
single-joint candidates (zeta, omega, k, T) of its own muscle), scored on its own joint's
Kalman residual, its own selection with dwell (paper mode) or the clinical estimator (its own
fit, change test, k shown with its standard error, check trials), and its own NOILC. The
coupling between joints is not modelled: to joint j it is a disturbance that the other joints'
motion produces. Once their motion repeats it repeats too, and ILC learns a repeating
disturbance out; the learning converges on the coupled arm where `||I - G_true L|| < 1` on the
reachable outputs (convergence.py checks it for the coupling range supported).

So the bank is the sum of the per-joint banks (linear in joints, not their product), and so
is the between-trial update: o single-joint updates, independent once the decoupling's input
is computed, so they may run on threads (`workers`).

Decoupling (optional, `coupling=`): with a calibrated model of the arm's coupling (arm.Coupling:
inertia mu, gravity gamma), joint j's row of the arm is exactly its single-joint plant driven by
its muscle plus a coupling input computed from the other joints' angles,

    theta_j = G_j (k_j B_j r~_j + g_j u_j(t - d_j) + w_j(t)),
    w_j = -sum_l (mu_jl theta_l'' / omega_j^2 + gamma_jl theta_l),

so engine j is given the virtual input `nu_j(t) = u_j(t) + w_j(t + d_j) / g_j` (its own model's
delay d_j, effectiveness g_j and omega_j), computed after the trial from the measured angles
(low-passed, differentiated twice for theta''), and the channel gets `u_j = nu_j - w_j / g_j`
with the previous trial's w_j as the prediction. With the coupling exact, engine j then sees its
single-joint plant up to the trial-to-trial change of w_j, which vanishes as the motion
converges: its k is the patient's, not one biased by the other joints' motion. What the
calibration gets wrong is left to the learning as before (a repeating disturbance).

The coupling comes from a scenario (`coupling=`, the simulator's exact or chosen model) or from
the session's stimulation ramps (`calibrate_coupling`, coupling_fit.py: the gravity coupling
per unit of each joint's stiffness, `gamma_jl = -c_jl (1 + k_j)` with joint j's current model
k). The trials learnt before the calibration (the voluntary trial) are learnt again with it,
so every joint's memory holds its single-joint plant from the first trial.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from fesapp.control.bank import CandidateBank
from fesapp.control.config import EngineConfig
from fesapp.control.engine import EmmilcEngine, TrialUpdate
from fesapp.control.multijoint.arm import Coupling
from fesapp.control.multijoint.coupling_fit import CouplingCalibration
from fesapp.control.qfilter import lowpass

SMOOTH_HZ = 4.0  # the low-pass on the measured angles before w is computed (reaches: < 1 Hz)
# the trials kept to be learnt again once the ramps calibrate the coupling (the voluntary trial
# comes before the ramps; a calibration later in the session applies from the next trial)
RELEARN_TRIALS = 3


@dataclass(frozen=True)
class MultiTrialUpdate:
    """What the engines decided after trial k: one single-joint TrialUpdate per joint."""

    trial: int
    joints: tuple[TrialUpdate, ...]

    @property
    def k_estimates(self) -> list[float | None]:
        return [u.k_estimate for u in self.joints]

    @property
    def reference(self) -> np.ndarray:
        """Every joint's selected reference `B_q r~`, (N, o): the next trial's."""
        return np.hstack([u.reference for u in self.joints])

    @property
    def voluntary_output(self) -> np.ndarray:
        """Every joint's model estimate of the patient's own motion, (N, o)."""
        return np.hstack([u.voluntary_output for u in self.joints])

    @property
    def error_reference(self) -> float:
        """`||B r~ - y||` over all joints (the 2-norm of the joints' errors)."""
        return float(np.hypot.reduce([u.error_reference for u in self.joints]))


@dataclass(frozen=True)
class JointsConfig:
    """What a session loop needs of the multi-joint controller: the trial's length N, the
    sample time Ts [s] and the channels (one per joint)."""

    N: int
    Ts: float
    channels: int


class MultiStepper:
    """The joints' sample-by-sample controllers side by side: input(t) (o,), update(t, u, y)."""

    def __init__(self, steppers: Sequence, N: int, offset: np.ndarray | None = None) -> None:
        self.steppers = list(steppers)
        self.N = N
        # the decoupling's predicted w_j / g_j (N, o): the channel gets nu_j - offset_j
        self.offset = np.zeros((N, len(self.steppers))) if offset is None else offset

    def planned_input(self) -> np.ndarray | None:
        cols = []
        for s in self.steppers:
            if s is None:
                cols.append(np.zeros((self.N, 1)))
                continue
            p = s.planned_input()
            if p is None:
                return None
            cols.append(np.asarray(p).reshape(self.N, 1))
        return np.hstack(cols) - self.offset

    def input(self, t: int) -> np.ndarray:
        nu = [0.0 if s is None else float(np.ravel(s.input(t))[0]) for s in self.steppers]
        return np.array(nu) - self.offset[t]

    def update(self, t: int, u_applied: np.ndarray, y: np.ndarray | None = None) -> None:
        nu = np.ravel(u_applied) + self.offset[t]  # what engine j's model sees as its input
        yy = None if y is None else np.ravel(y)
        for j, s in enumerate(self.steppers):
            if s is not None:
                s.update(t, nu[[j]], None if yy is None else yy[[j]])

    def missed(self, t: int, u_applied: np.ndarray) -> None:
        """Sample t was missed (no measurement): each joint's model advances on its own."""
        nu = np.ravel(u_applied) + self.offset[t]
        for j, s in enumerate(self.steppers):
            if s is not None:
                s.missed(t, nu[[j]])


class MultiJointEngine:
    """o single-joint engines, joint j seeing only channel j's input and joint j's angle."""

    def __init__(
        self,
        joints: Sequence[tuple[CandidateBank, EngineConfig]],
        coupling: Coupling | None = None,
        workers: int | None = 1,
        uncoupled_k_uncertain: bool = False,
    ) -> None:
        """`uncoupled_k_uncertain` (a session, whose arm is coupled): while there is no
        coupling model (no ramps yet, or `--no-ramp`), each joint's k is flagged uncertain: it
        holds the other joints' pull on the joint (on the reach3 mock arm, k 0.02-0.26 for
        0.3-0.5 with standard errors of 0.03). `workers`: threads the joints' updates run on
        (1: one after the other; None: one per joint, at most one per core). The joints'
        engines share nothing and their updates are mostly numpy and scipy, which release the
        GIL; the results do not depend on it. One by default: on the shared 2-core development
        machine threads did not measurably help (`fesapp bench control`,
        `multi_joint_update`, `threaded_*`); measure on the target."""
        if not joints:
            raise ValueError("a multi-joint engine needs at least one joint")
        for _, c in joints:
            if c.channels != 1:
                raise ValueError("each joint's engine has one channel (its own kernel entry)")
        N = {c.N for _, c in joints}
        Ts = {c.Ts for _, c in joints}
        if len(N) != 1 or len(Ts) != 1:
            raise ValueError("all joints must share the trial's N and Ts")
        self._joints = list(joints)
        if workers is None:
            workers = min(len(joints), os.cpu_count() or 1)
        self.workers = max(1, int(workers))
        self.N, self.Ts = N.pop(), Ts.pop()
        if coupling is not None and coupling.joints != len(joints):
            raise ValueError("the decoupling's coupling must have one row per joint")
        self._fixed = None if coupling is None or coupling.is_zero else coupling
        self.uncoupled_k_uncertain = uncoupled_k_uncertain
        self.calibration: CouplingCalibration | None = None  # the ramps' (calibrate_coupling)
        self._start()

    def _start(self) -> None:
        """Every joint's engine and the decoupling's state as before the first trial."""
        o = len(self._joints)
        self.engines = [EmmilcEngine(bank, config) for bank, config in self._joints]
        self.trial = 0
        # per joint: (omega_j, g_j, d_j, k_j) of its engine's current model, for the decoupling
        self._models = [
            (
                float(np.median([c.omega for c in bank.candidates])),
                1.0,
                0,
                float(np.median(bank.k)),
            )
            for bank, _ in self._joints
        ]
        self._offset = np.zeros((self.N, o))  # the predicted w_j(t + d_j) / g_j of the next trial
        self._w = np.zeros((self.N, o))  # the last trial's coupling input w (unshifted)
        self._learnt: list[tuple[np.ndarray, np.ndarray]] = []  # (u, y) before a calibration

    @property
    def coupling(self) -> Coupling | None:
        """The decoupling's model now: the scenario's, or the ramps' at each joint's current
        k, or None (decentralised only)."""
        if self.calibration is not None:
            return self.calibration.coupling([m[3] for m in self._models])
        return self._fixed

    def calibrate_coupling(self, calibration: CouplingCalibration) -> MultiTrialUpdate | None:
        """Decouple with the ramps' coupling from now on. The trials learnt so far (at most
        RELEARN_TRIALS: the voluntary trial) are learnt again with it, from a fresh start of
        every joint's engine; returns the last of those updates (None: nothing to learn again,
        or too much; the calibration then applies from the next trial on)."""
        if calibration.joints != self.joints:
            raise ValueError(
                f"a coupling calibration of {calibration.joints} joints for {self.joints}"
            )
        learnt = self._learnt
        self.calibration = calibration
        if not learnt or len(learnt) > RELEARN_TRIALS:
            self._learnt = []
            return None
        self._start()
        last = None
        for u, y in learnt:
            last = self.update(u, y)
        return last

    @property
    def joints(self) -> int:
        return len(self.engines)

    @property
    def config(self) -> JointsConfig:
        return JointsConfig(self.N, self.Ts, self.joints)

    @property
    def candidates(self) -> int:
        """The bank's size: the sum of the per-joint banks."""
        return sum(len(e.bank) for e in self.engines)

    def next_input(self) -> np.ndarray:
        return np.hstack([e.next_input() for e in self.engines]) - self._offset

    def next_checks(self) -> list[bool]:
        return [e.next_is_check for e in self.engines]

    def stepper(self) -> MultiStepper | None:
        steppers = [e.stepper() for e in self.engines]
        if all(s is None for s in steppers):
            return None
        return MultiStepper(steppers, self.N, self._offset)

    def coupling_input(self, y: np.ndarray, coupling: Coupling | None = None) -> np.ndarray:
        """`w_j(t) = -sum_l (mu_jl theta_l''(t) / omega_j^2 + gamma_jl theta_l(t))` from the
        measured angles (N, o), low-passed at SMOOTH_HZ (zero phase), theta'' by central
        differences; zero without a decoupling. `coupling`: the model (default: the current
        one, `coupling`)."""
        coupling = self.coupling if coupling is None else coupling
        if coupling is None:
            return np.zeros_like(y)
        ys = lowpass(y, SMOOTH_HZ, self.Ts)
        acc = np.gradient(np.gradient(ys, self.Ts, axis=0), self.Ts, axis=0)
        w2 = np.array([m[0] ** 2 for m in self._models])
        return -(acc @ coupling.inertia.T) / w2 - ys @ coupling.gravity.T

    def _shifted(self, w: np.ndarray) -> np.ndarray:
        """`w_j(t + d_j) / g_j` per joint with the current models (held after the trial)."""
        out = np.empty_like(w)
        for j, (_, g, d, _k) in enumerate(self._models):
            col = w[:, j]
            if d > 0:
                col = np.concatenate([col[d:], np.full(d, col[-1])])
            out[:, j] = col / g
        return out

    def update(self, u_applied: np.ndarray, y_measured: np.ndarray) -> MultiTrialUpdate:
        """Trial k's applied input and measured angles (N, o); every joint's engine updates on
        its own column. The data are checked before any joint updates, so that bad data leave
        every joint as it was (an engine refuses them too, but only its own column)."""
        o = self.joints
        u = np.asarray(u_applied, dtype=float).reshape(self.N, o)
        y = np.asarray(y_measured, dtype=float).reshape(self.N, o)
        if not (np.isfinite(u).all() and np.isfinite(y).all()):
            raise ValueError("the trial's input or output contains NaN or infinity")
        if self.calibration is None and len(self._learnt) <= RELEARN_TRIALS:
            self._learnt.append((u.copy(), y.copy()))  # learnt again once calibrated
        coupling = self.coupling
        nu = u
        if coupling is not None:
            w = self.coupling_input(y, coupling)
            nu = u + self._shifted(w)  # the input engine j's single-joint model sees

        def one(j: int) -> TrialUpdate:
            # stimulated: channel j's own input, not the virtual one (the coupling makes it
            # non-zero on a voluntary trial, which says nothing of the stimulation's g or delay)
            stimulated = bool(np.any(u[:, j]))
            return self.engines[j].update(nu[:, [j]], y[:, [j]], stimulated=stimulated)

        if self.workers > 1 and o > 1:
            with ThreadPoolExecutor(min(self.workers, o), thread_name_prefix="joint") as pool:
                ups = tuple(pool.map(one, range(o)))
        else:
            ups = tuple(one(j) for j in range(o))
        self.trial += 1
        if coupling is not None:
            self._models = [_decoupling_model(up, self.Ts) for up in ups]
            self._w = w
            self._offset = self._shifted(w)
        elif self.uncoupled_k_uncertain and o > 1:
            ups = tuple(_k_uncertain(up) for up in ups)
        return MultiTrialUpdate(self.trial, ups)


def _k_uncertain(up: TrialUpdate) -> TrialUpdate:
    """The update with its k shown flagged uncertain (the coupling is not modelled)."""
    c = up.clinical
    if c is None or c.k_shown is None:
        return up
    return replace(up, clinical=replace(c, k_uncertain=True))


def _decoupling_model(up: TrialUpdate, Ts: float) -> tuple[float, float, int, float]:
    """(omega, g, d, k) of the model engine j builds its next controller on."""
    c = up.clinical
    g = 1.0 if c is None or c.gain is None else float(c.gain)
    d = 0 if c is None or c.delay_s is None else round(c.delay_s / Ts)
    return float(up.model.omega), g, d, float(up.model.k)
