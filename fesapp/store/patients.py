"""Patients (pseudonym codes), their optional identity, and their versioned safety limits."""

from __future__ import annotations

import datetime as dt
from dataclasses import asdict

from sqlalchemy import func, or_, select

from fesapp.store.base import RepositoryBase
from fesapp.store.errors import AlreadyExists, InvalidData, NotFound
from fesapp.store.limits import ChannelLimit, LimitsError, SafetyLimits
from fesapp.store.models import ChannelLimitRow, LimitsVersion, Patient, PatientIdentity

# The audit log records that identity fields changed, never their values: erasing an identity
# row then removes every copy of the identifying details.
IDENTITY_PLACEHOLDER = "(identifying detail not recorded)"
_UNSET = object()


def check_code(code: str) -> str:
    value = code.strip() if isinstance(code, str) else ""
    if not value or len(value) > 64 or not value.isprintable():
        raise InvalidData(f"pseudonym code {code!r} must be 1-64 printable characters")
    return value


_CODE_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_.")


def validate_patient_code(code: str) -> None:
    """A pseudonym code such as P-017: letters, digits, '-', '_' or '.', no spaces, at most 32
    characters, with at least one digit (so a name like 'John Smith' is refused).
    Raises ValueError naming the problem."""
    if not isinstance(code, str) or not code.strip():
        raise ValueError("Give a pseudonym code, e.g. P-017.")
    value = code.strip()
    if len(value) > 32:
        raise ValueError("A pseudonym code has at most 32 characters.")
    if " " in value or not set(value) <= _CODE_CHARS:
        raise ValueError(
            "A pseudonym code uses only letters, digits, '-', '_' and '.', without spaces "
            "(e.g. P-017): never the patient's name."
        )
    if not any(ch.isdigit() for ch in value):
        raise ValueError("A pseudonym code contains a number (e.g. P-017): never a name.")


def limits_of(version: LimitsVersion) -> SafetyLimits:
    """The value object of a stored limits version."""
    return SafetyLimits(
        channels=tuple(
            ChannelLimit(c.channel, c.max_current_ma, c.max_pulse_width_us)
            for c in version.channels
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

    def list_patients(self) -> list[Patient]:
        return list(self.db.scalars(select(Patient).order_by(Patient.code)))

    def search_patients(self, text: str, *, include_names: bool = False) -> list[Patient]:
        """Patients whose code (or, with include_names, identity name) contains `text`,
        case-insensitively."""
        needle = text.strip().lower()
        query = select(Patient).order_by(Patient.code)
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
        before = limits_of(current).flat() if current is not None else {}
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
