"""Patients (pseudonym codes), their optional identity, and their versioned safety limits."""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import asdict

from sqlalchemy import func, or_, select

from fesapp.store.base import RepositoryBase
from fesapp.store.errors import AlreadyExists, InvalidData, NotFound
from fesapp.store.limit_check import channel_limit_of, unchecked_limits
from fesapp.store.limits import LimitsError, SafetyLimits
from fesapp.store.models import ChannelLimitRow, LimitsVersion, Patient, PatientIdentity

# The audit log records that identity fields changed, never their values: erasing an identity
# row then removes every copy of the identifying details.
IDENTITY_PLACEHOLDER = "(identifying detail not recorded)"
_UNSET = object()


# A pseudonym code: letters, digits and the separators - _ . (not first or last), at least one
# digit, 2-32 characters, e.g. P-017, DEMO-001, S2026.04. Free text ("John Smith") does not fit,
# and no code can start a spreadsheet formula (= + - @) in an export.
PATIENT_CODE_PATTERN = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9._-]{0,30}[A-Za-z0-9])?")
PATIENT_CODE_RULE = (
    "2-32 letters, digits and - _ . (starting and ending with a letter or digit), "
    "with at least one digit, e.g. P-017; never a name"
)


def check_patient_code(code: str) -> str:
    """The code stripped of surrounding spaces if it is a valid pseudonym code, else
    InvalidData whose message says the rule (for the TUI's new-patient dialog too)."""
    value = code.strip() if isinstance(code, str) else ""
    if (
        not PATIENT_CODE_PATTERN.fullmatch(value)
        or len(value) < 2
        or not any(c.isdigit() for c in value)
        or not value.isascii()
    ):
        shown = code if isinstance(code, str) and len(code) <= 40 else f"{str(code)[:40]}..."
        raise InvalidData(f"pseudonym code {shown!r} is not valid: use {PATIENT_CODE_RULE}")
    return value


check_code = check_patient_code  # the earlier name


def validate_patient_code(code: str) -> None:
    """The TUI dialog's check: `check_patient_code`, raising ValueError naming the problem."""
    check_patient_code(code)


def limits_of(version: LimitsVersion) -> SafetyLimits:
    """The value object of a stored limits version."""
    return SafetyLimits(
        channels=tuple(
            channel_limit_of(c) for c in version.channels
        ),
        max_frequency_hz=version.max_frequency_hz,
        max_pulse_width_step_us=version.max_pulse_width_step_us,
        angle_min_rad=version.angle_min_rad,
        angle_max_rad=version.angle_max_rad,
        max_trial_s=version.max_trial_s,
        max_session_s=version.max_session_s,
    )


class PatientsMixin(RepositoryBase):
    # --- patients ---------------------------------------------------------------------------
    def create_patient(self, code: str) -> Patient:
        code = check_code(code)
        if self.db.scalar(select(Patient.id).where(Patient.code == code)) is not None:
            raise AlreadyExists(f"a patient with code {code!r} already exists")
        patient = Patient(code=code, created_at=self.now())
        self.db.add(patient)
        self.db.flush()
        self.audit("patient", patient.id, "code", None, code)
        return patient

    def get_patient(self, patient_id: int) -> Patient:
        return self.get_or_raise(Patient, patient_id, "patient")

    def get_patient_by_code(self, code: str) -> Patient:
        patient = self.db.scalar(select(Patient).where(Patient.code == code))
        if patient is None:
            raise NotFound(f"no patient with code {code!r}")
        return patient

    def list_patients(self, *, include_archived: bool = False) -> list[Patient]:
        """Patients by code; archived ones only with include_archived."""
        query = select(Patient).order_by(Patient.code)
        if not include_archived:
            query = query.where(Patient.archived_at.is_(None))
        return list(self.db.scalars(query))

    def search_patients(
        self, text: str, *, include_names: bool = False, include_archived: bool = False
    ) -> list[Patient]:
        """Patients whose code (or, with include_names, identity name) contains `text`,
        case-insensitively; archived ones only with include_archived."""
        needle = text.strip().lower()
        query = select(Patient).order_by(Patient.code)
        if not include_archived:
            query = query.where(Patient.archived_at.is_(None))
        match_code = func.lower(Patient.code).contains(needle, autoescape=True)  # % and _ literal
        if include_names:
            query = query.outerjoin(PatientIdentity, PatientIdentity.patient_id == Patient.id)
            match_name = func.lower(PatientIdentity.full_name).contains(needle, autoescape=True)
            query = query.where(or_(match_code, match_name))
        else:
            query = query.where(match_code)
        return list(self.db.scalars(query))

    def set_patient_code(self, patient_id: int, code: str) -> Patient:
        patient = self.get_patient(patient_id)
        code = check_code(code)
        if code == patient.code:
            return patient
        if self.db.scalar(select(Patient.id).where(Patient.code == code)) is not None:
            raise AlreadyExists(f"a patient with code {code!r} already exists")
        self.audit("patient", patient.id, "code", patient.code, code)
        patient.code = code
        return patient

    # --- identity (never read by exports) ---------------------------------------------------
    def get_identity(self, patient_id: int) -> PatientIdentity | None:
        self.get_patient(patient_id)
        return self.db.get(PatientIdentity, patient_id)

    def set_identity(
        self,
        patient_id: int,
        *,
        full_name: str | object | None = _UNSET,
        date_of_birth: dt.date | object | None = _UNSET,
    ) -> PatientIdentity:
        """Set (or with None clear) identity fields; fields not passed stay as they are."""
        self.get_patient(patient_id)
        identity = self.db.get(PatientIdentity, patient_id)
        if identity is None:
            identity = PatientIdentity(patient_id=patient_id, full_name=None, date_of_birth=None)
            self.db.add(identity)
        if full_name is not _UNSET:
            if full_name is not None and (not isinstance(full_name, str) or len(full_name) > 200):
                raise InvalidData("full name must be text of at most 200 characters")
            self._set_identity_field(identity, "full_name", full_name or None)
        if date_of_birth is not _UNSET:
            if date_of_birth is not None and (
                not isinstance(date_of_birth, dt.date) or isinstance(date_of_birth, dt.datetime)
            ):
                raise InvalidData(f"date of birth must be a date, got {date_of_birth!r}")
            self._set_identity_field(identity, "date_of_birth", date_of_birth)
        return identity

    def _set_identity_field(self, identity: PatientIdentity, field: str, value: object) -> None:
        old = getattr(identity, field)
        if old == value:
            return
        self.audit(
            "patient_identity",
            identity.patient_id,
            field,
            None if old is None else IDENTITY_PLACEHOLDER,
            None if value is None else IDENTITY_PLACEHOLDER,
        )
        setattr(identity, field, value)

    # --- limits -----------------------------------------------------------------------------
    def current_limits(self, patient_id: int) -> LimitsVersion | None:
        """The newest limits version of the patient, or None if none was set yet."""
        self.get_patient(patient_id)
        return self.db.scalar(
            select(LimitsVersion)
            .where(LimitsVersion.patient_id == patient_id)
            .order_by(LimitsVersion.version.desc())
            .limit(1)
        )

    def limits_history(self, patient_id: int) -> list[LimitsVersion]:
        """All limits versions of the patient, oldest first."""
        self.get_patient(patient_id)
        return list(
            self.db.scalars(
                select(LimitsVersion)
                .where(LimitsVersion.patient_id == patient_id)
                .order_by(LimitsVersion.version)
            )
        )

    def set_limits(self, patient_id: int, limits: SafetyLimits) -> LimitsVersion:
        """Store `limits` as a new version (admin only), one audit row per changed field.

        Unchanged limits do not make a new version; the current one is returned.
        """
        self.require_admin("change safety limits")
        if not isinstance(limits, SafetyLimits):
            raise InvalidData("limits must be a SafetyLimits")
        try:
            limits = SafetyLimits(**{**asdict(limits), "channels": limits.channels})
        except LimitsError as exc:  # re-validate: a dataclass can be altered after creation
            raise InvalidData(str(exc)) from exc
        current = self.current_limits(patient_id)
        # an older version may break today's bounds: read it unvalidated (limit_check)
        before = unchecked_limits(current).flat() if current is not None else {}
        if current is not None and before == limits.flat():
            return current
        version = LimitsVersion(
            patient_id=patient_id,
            version=1 if current is None else current.version + 1,
            created_at=self.now(),
            created_by_id=self.actor.therapist_id,
            max_frequency_hz=limits.max_frequency_hz,
            max_pulse_width_step_us=limits.max_pulse_width_step_us,
            angle_min_rad=limits.angle_min_rad,
            angle_max_rad=limits.angle_max_rad,
            max_trial_s=limits.max_trial_s,
            max_session_s=limits.max_session_s,
            channels=[
                ChannelLimitRow(
                    channel=c.channel,
                    max_current_ma=c.max_current_ma,
                    max_pulse_width_us=c.max_pulse_width_us,
                    angle_min_rad=c.angle_min_rad,
                    angle_max_rad=c.angle_max_rad,
                    joint=c.joint,
                )
                for c in limits.channels
            ],
        )
        self.db.add(version)
        self.db.flush()
        self.audit(
            "patient_limits",
            patient_id,
            "version",
            None if current is None else current.version,
            version.version,
        )
        self.audit_changes("patient_limits", patient_id, before, limits.flat())
        return version
