"""What the screens show, read from the store as plain values (no Textual here).

Each function opens its own unit of work on the calling thread, so a screen may call it from
the UI thread for quick reads or from a worker; nothing returned is bound to a database session.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np

from fesapp.missing_wording import INTERPOLATED, NOT_USED, missing_sentence
from fesapp.store import Actor, SafetyLimits, Store, limits_of
from fesapp.store.limit_check import current_limit_problems, unchecked_limits
from fesapp.store.limits import LimitsError
from fesapp.units import deg, period_of


def when(value: dt.datetime | None) -> str:
    """A timestamp as clinicians read it in a table: UTC, to the minute."""
    return "" if value is None else value.astimezone(dt.UTC).strftime("%Y-%m-%d %H:%M")


@dataclass(frozen=True)
class PatientRow:
    id: int
    code: str
    created: str
    limits_version: int | None
    sessions: int


@dataclass(frozen=True)
class LimitsVersionRow:
    version: int
    created: str
    by: str
    limits: SafetyLimits


@dataclass(frozen=True)
class SessionRow:
    id: int
    started: str
    ended: str
    status: str
    trials: int
    therapist: str
    end_reason: str


@dataclass(frozen=True)
class JointRow:
    """One joint of a stored multi-joint trial (migration 0009)."""

    joint: str
    error_intent: float | None
    k_shown: float | None
    k_se: float | None
    k_uncertain: bool | None
    learnt: bool  # a model was selected for it after the trial (the trial was learnt from)
    error_reference: float | None = None  # its error norm against its reference [rad]


@dataclass(frozen=True)
class TrialRow:
    index: int
    status: str
    samples: int
    error_reference: float | None
    error_intent: float | None
    switched: bool
    selected_candidate: int | None
    abort_reason: str
    selected: tuple[float, float, float, int] | None = None  # zeta, omega, k, T [samples]
    # clinical mode: the patient's own effort k after the trial (None before migration 0005)
    k_shown: float | None = None
    k_se: float | None = None
    k_uncertain: bool | None = None
    k_measured_trial: int | None = None
    check_trial: bool | None = None
    assistance: float | None = None
    stim_effect: float | None = None  # the stimulation's effectiveness g (migration 0006)
    # the control deadlines the loop missed and their longest run [ms] (migration 0007)
    missing_samples: int | None = None
    missing_gap_ms: float | None = None
    joints: tuple[JointRow, ...] = ()  # a multi-joint session's trial: each joint's (0009)

    @property
    def missing_note(self) -> str:
        """'12 samples missed (a 120 ms stall); not used for learning' ('' if none): a complete
        trial with missing samples was learnt from (interpolated) iff it has a selection (a
        multi-joint trial: its joints have)."""
        learnt = self.selected_candidate is not None or any(j.learnt for j in self.joints)
        use = None if self.status != "complete" else INTERPOLATED if learnt else NOT_USED
        return missing_sentence(self.missing_samples, self.missing_gap_ms, use)


@dataclass(frozen=True)
class PatientOverview:
    id: int
    code: str
    limits: SafetyLimits | None
    limits_version: int | None
    history: tuple[LimitsVersionRow, ...]
    sessions: tuple[SessionRow, ...]
    # the current limits' problems against today's bounds, each with its fix (`fesapp db check`)
    limit_problems: tuple[str, ...] = ()


def stored_limits(version) -> SafetyLimits:
    """A stored limits version for display: validated, or, when today's bounds refuse it (saved
    by an older fesapp), its stored values unvalidated, so a screen can show what is stored
    next to the problem. Never used to stimulate: a session validates its limits itself."""
    try:
        return limits_of(version)
    except LimitsError:
        return unchecked_limits(version)


def _problem_lines(repo, patient_id: int) -> tuple[str, ...]:
    return tuple(p.sentence() for p in current_limit_problems(repo.db, patient_id))


def limit_problems(store: Store, actor: Actor, patient_id: int) -> tuple[str, ...]:
    """What is wrong with the patient's current limits, with the fix; empty when valid."""
    with store.unit_of_work(actor) as repo:
        return _problem_lines(repo, patient_id)


def session_refusal(problems: tuple[str, ...]) -> str:
    """Why no session can start for a patient whose stored limits break today's bounds."""
    return (
        "Cannot start a session: the stored safety limits break today's bounds (an admin must "
        "fix them first): " + "; ".join(problems)
    )


def has_accounts(store: Store) -> bool:
    """Whether any account exists (a new clinical database has none until `fesapp user add`)."""
    with store.unit_of_work(Actor.system("login-screen")) as repo:
        return bool(repo.list_therapists())


def patient_rows(store: Store, actor: Actor, search: str = "") -> list[PatientRow]:
    """Patients by code (optionally those whose code contains `search`)."""
    with store.unit_of_work(actor) as repo:
        patients = repo.search_patients(search) if search.strip() else repo.list_patients()
        rows = []
        for p in patients:
            current = repo.current_limits(p.id)
            rows.append(
                PatientRow(
                    p.id,
                    p.code,
                    when(p.created_at),
                    None if current is None else current.version,
                    len(repo.list_sessions(p.id)),
                )
            )
    return rows


def create_patient(store: Store, actor: Actor, code: str) -> int:
    with store.unit_of_work(actor) as repo:
        return repo.create_patient(code).id


def _session_rows(repo, patient_id: int) -> tuple[SessionRow, ...]:
    names = {t.id: t.username for t in repo.list_therapists()}
    rows = [
        SessionRow(
            s.id,
            when(s.started_at),
            when(s.ended_at),
            s.status,
            len(repo.list_trials(s.id)),
            names.get(s.therapist_id, "?"),
            s.end_reason or "",
        )
        for s in repo.list_sessions(patient_id)
    ]
    return tuple(reversed(rows))  # newest first


def session_rows(store: Store, actor: Actor, patient_id: int) -> tuple[SessionRow, ...]:
    """The patient's sessions, newest first."""
    with store.unit_of_work(actor) as repo:
        return _session_rows(repo, patient_id)


def patient_overview(store: Store, actor: Actor, patient_id: int) -> PatientOverview:
    with store.unit_of_work(actor) as repo:
        patient = repo.get_patient(patient_id)
        current = repo.current_limits(patient_id)
        authors = {
            int(a.new_value): a.actor
            for a in repo.audit_entries("patient_limits", patient_id)
            if a.field == "version" and a.new_value is not None
        }
        history = tuple(
            LimitsVersionRow(
                v.version, when(v.created_at), authors.get(v.version, "?"), stored_limits(v)
            )
            for v in reversed(repo.limits_history(patient_id))
        )
        return PatientOverview(
            patient.id,
            patient.code,
            None if current is None else stored_limits(current),
            None if current is None else current.version,
            history,
            _session_rows(repo, patient_id),
            _problem_lines(repo, patient_id),
        )


def current_limits(store: Store, actor: Actor, patient_id: int) -> tuple[str, SafetyLimits | None]:
    """The patient's code and current limits (None when none were set yet; unvalidated when
    today's bounds refuse them, see `stored_limits` and `limit_problems`)."""
    with store.unit_of_work(actor) as repo:
        current = repo.current_limits(patient_id)
        code = repo.get_patient(patient_id).code
        return code, None if current is None else stored_limits(current)


def save_limits(store: Store, actor: Actor, patient_id: int, limits: SafetyLimits) -> int:
    """A new limits version (admin only: PermissionDenied otherwise); returns its number."""
    with store.unit_of_work(actor) as repo:
        return repo.set_limits(patient_id, limits).version


def session_trials(store: Store, actor: Actor, session_id: int) -> list[TrialRow]:
    """The session's trials, each with its selected model's parameters."""
    from fesapp.store.models import Candidate

    with store.unit_of_work(actor) as repo:
        rows = []
        for t in repo.list_trials(session_id):
            selected = None
            if t.selected_candidate is not None:
                c = repo.db.get(Candidate, (session_id, t.selected_candidate))
                if c is not None:
                    selected = (c.zeta, c.omega, c.k, c.T)
            rows.append(
                TrialRow(
                    t.trial_index,
                    t.status,
                    t.n_samples,
                    t.error_reference,
                    t.error_intent,
                    bool(t.switched),
                    t.selected_candidate,
                    t.abort_reason or "",
                    selected,
                    t.k_shown,
                    t.k_se,
                    t.k_uncertain,
                    t.k_measured_trial,
                    t.check_trial,
                    t.assistance,
                    t.stim_effect,
                    t.missing_samples,
                    t.missing_gap_ms,
                    tuple(
                        JointRow(
                            j.joint,
                            j.error_intent,
                            j.k_shown,
                            j.k_se,
                            j.k_uncertain,
                            j.selected_candidate is not None,
                            j.error_reference,
                        )
                        for j in t.joints
                    ),
                )
            )
        return rows


def limits_lines(limits: SafetyLimits | None) -> list[tuple[str, str]]:
    """(label, value) pairs of a patient's limits, for a read-only table."""
    if limits is None:
        return [("Limits", "none set: an admin must set them first")]  # fits 120 columns
    lines = []
    for c in limits.channels:
        text = f"≤ {c.max_current_ma:g} mA, ≤ {c.max_pulse_width_us:g} us"
        if c.joint is not None:  # the joint its muscle moves (and its window is for)
            text += f", {c.joint}"
        if c.angle_min_rad is not None and c.angle_max_rad is not None:  # else the patient's
            text += f"{' ' if c.joint else ', '}{deg(c.angle_min_rad):.0f}° .. "
            text += f"{deg(c.angle_max_rad):.0f}°"  # its window
        lines.append((f"Channel {c.channel}", text))
    lines += [
        ("Max frequency", f"{limits.max_frequency_hz:g} Hz"),
        ("Max pulse-width change", f"{limits.max_pulse_width_step_us:g} us per sample"),
        (
            "Joint-angle window",
            f"{deg(limits.angle_min_rad):.0f}° .. {deg(limits.angle_max_rad):.0f}°",
        ),
        ("Max trial", f"{limits.max_trial_s:g} s"),
        ("Max session", f"{limits.max_session_s:g} s"),
    ]
    return lines


@dataclass(frozen=True)
class SessionFigures:
    """What the history plots of one session need: its limits and each trial's signals."""

    angle_range: tuple[float, float]
    pulse_max_us: float
    samples_per_trial: int
    signals: dict[int, dict[str, np.ndarray]]  # trial index -> signal name -> samples
    period_s: float = 0.01  # the control sample period


def session_figures(store: Store, actor: Actor, session_id: int) -> SessionFigures:
    with store.unit_of_work(actor) as repo:
        session = repo.load_session(session_id)
        limits = stored_limits(session.limits)  # only the plots' ranges
        signals = {
            t.trial_index: {sig.name: sig.array() for sig in t.signals} for t in session.trials
        }
        N = (session.config.get("task") or {}).get("N")
        period = period_of(session.config)
    longest = max((len(s["angle"]) for s in signals.values() if "angle" in s), default=1)
    return SessionFigures(
        (limits.angle_min_rad, limits.angle_max_rad),
        max(c.max_pulse_width_us for c in limits.channels),
        int(N) if isinstance(N, int) and N > 0 else longest,
        signals,
        period,
    )
