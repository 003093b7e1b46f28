"""The clinical record: comfort ratings per trial, the session chart, comfort limit, archive,
and the audit rows of exports.

Every change writes one audit row per changed field in the same transaction (entity names:
'trial_rating', 'session_record', 'patient', 'export'). Nothing here is ever hard-deleted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import select

from fesapp.store.base import RepositoryBase
from fesapp.store.errors import InvalidData, NotFound, PermissionDenied
from fesapp.store.models import (
    SIDES,
    SKIN_STATES,
    Event,
    Patient,
    SessionRecord,
    TherapySession,
    Trial,
    TrialRating,
)

NOTE_MAX = 500  # a short note per trial
TEXT_MAX = 4000  # session notes, positions, skin notes
RECORD_FIELDS = (
    "channel",
    "muscle",
    "side",
    "electrode_size",
    "positions",
    "skin_before",
    "skin_before_note",
    "skin_after",
    "skin_after_note",
    "notes",
)
_SHORT = {"muscle": 64, "electrode_size": 32}
EXPORT_KINDS = ("session", "patient")
COMFORT_EVENT = "comfort limit reached"


@dataclass(frozen=True)
class RatingOutcome:
    """A stored rating; `at_limit` when it is at or above the patient's comfort limit (a
    'warning' event was stored with it and the therapist must be asked whether to continue)."""

    rating: int | None
    note: str | None
    comfort_limit: int
    at_limit: bool


def _text(field: str, value: Any, limit: int) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise InvalidData(f"{field} must be text, got {type(value).__name__}")
    value = value.strip()
    if len(value) > limit:
        raise InvalidData(f"{field} is longer than {limit} characters ({len(value)})")
    return value or None


def check_rating(value: Any) -> int | None:
    """A 0-10 numeric-rating-scale value (None = skipped)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 10:
        raise InvalidData(f"a comfort rating is a whole number 0-10, got {value!r}")
    return value


def check_record_fields(fields: dict[str, Any]) -> dict[str, Any]:
    """Validated session-record fields (unknown names, bad sides or skin states refused)."""
    unknown = sorted(set(fields) - set(RECORD_FIELDS))
    if unknown:
        raise InvalidData(f"unknown session record fields {unknown}")
    out: dict[str, Any] = {}
    for name, value in fields.items():
        if name == "channel":
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 8
            ):
                raise InvalidData(f"electrode channel must be 1-8, got {value!r}")
            out[name] = value
            continue
        text = _text(name.replace("_", " "), value, _SHORT.get(name, TEXT_MAX))
        if name == "side" and text is not None and text not in SIDES:
            raise InvalidData(f"side must be {' or '.join(SIDES)}, got {text!r}")
        if name in ("skin_before", "skin_after") and text is not None and text not in SKIN_STATES:
            raise InvalidData(
                f"{name.replace('_', ' ')} must be one of {', '.join(SKIN_STATES)}, got {text!r}"
            )
        out[name] = text
    return out


class RecordsMixin(RepositoryBase):
    # --- patients: comfort limit, archive -------------------------------------------------
    def open_patient(self, patient_id: int) -> Patient:
        """The patient if the actor may open it: an archived patient only for an admin."""
        patient = self.get_or_raise(Patient, patient_id, "patient")
        if patient.archived_at is not None and not self.actor.is_admin:
            raise PermissionDenied(f"patient {patient.code} is archived; only an admin may open it")
        return patient

    def set_comfort_limit(self, patient_id: int, limit: int) -> Patient:
        patient = self.open_patient(patient_id)
        limit = check_rating(limit) if limit is not None else None
        if limit is None:
            raise InvalidData("the comfort limit is a whole number 0-10")
        if limit != patient.comfort_limit:
            self.audit("patient", patient.id, "comfort_limit", patient.comfort_limit, limit)
            patient.comfort_limit = limit
        return patient

    def archive_patient(self, patient_id: int) -> Patient:
        """Hide the patient from lists; everything stays stored (an admin may restore)."""
        if self.actor.therapist_id is None and not self.actor.is_admin:
            raise PermissionDenied("archiving needs an account")
        patient = self.open_patient(patient_id)
        if patient.archived_at is None:
            now = self.now()
            self.audit("patient", patient.id, "archived_at", None, now)
            patient.archived_at = now
        return patient

    def restore_patient(self, patient_id: int) -> Patient:
        self.require_admin("restore an archived patient")
        patient = self.get_or_raise(Patient, patient_id, "patient")
        if patient.archived_at is None:  # "restored" would claim a change that did not happen
            raise InvalidData(f"patient {patient.code} is not archived: nothing to restore")
        self.audit("patient", patient.id, "archived_at", patient.archived_at, None)
        patient.archived_at = None
        return patient

    def archived_patients(self) -> list[Patient]:
        self.require_admin("list archived patients")
        query = select(Patient).where(Patient.archived_at.is_not(None)).order_by(Patient.code)
        return list(self.db.scalars(query))

    # --- comfort ratings ------------------------------------------------------------------
    def _session_trial(self, session_id: int, trial_index: int) -> TherapySession:
        session = self.get_or_raise(TherapySession, session_id, "session")
        exists = select(Trial.id).where(
            Trial.session_id == session_id, Trial.trial_index == trial_index
        )
        if self.db.scalar(exists) is None:
            raise NotFound(f"session {session_id} has no trial {trial_index}")
        return session

    def rate_trial(
        self, session_id: int, trial_index: int, rating: int | None, note: str | None = None
    ) -> RatingOutcome:
        """Store (or change) the comfort rating and note of a stored trial. A rating at or
        above the patient's comfort limit also stores a 'warning' event."""
        session = self._session_trial(session_id, trial_index)
        rating = check_rating(rating)
        note = _text("note", note, NOTE_MAX)
        row = self.db.scalar(
            select(TrialRating).where(
                TrialRating.session_id == session_id, TrialRating.trial_index == trial_index
            )
        )
        before: dict[str, Any] = {}
        if row is None:
            row = TrialRating(session_id=session_id, trial_index=trial_index)
            self.db.add(row)
        else:
            before = {"rating": row.rating, "note": row.note}
        row.rating, row.note = rating, note
        row.rated_at, row.rated_by_id = self.now(), self.actor.therapist_id
        self.db.flush()
        after = {"rating": rating, "note": note}
        if not before:
            after |= {"session_id": session_id, "trial_index": trial_index}
        self.audit_changes("trial_rating", row.id, before, after)
        limit = self.db.get(Patient, session.patient_id).comfort_limit  # type: ignore[union-attr]
        at_limit = rating is not None and rating >= limit
        if at_limit:
            self.db.add(
                Event(
                    session_id=session_id,
                    trial_index=trial_index,
                    at=self.now(),
                    trial_time_s=None,
                    kind="warning",
                    detail={"what": COMFORT_EVENT, "rating": rating, "comfort_limit": limit},
                )
            )
        return RatingOutcome(rating, note, limit, at_limit)

    def record_comfort_decision(self, session_id: int, trial_index: int, go_on: bool) -> Event:
        """The therapist's answer after a rating at the limit: continue or end the session."""
        self._session_trial(session_id, trial_index)
        event = Event(
            session_id=session_id,
            trial_index=trial_index,
            at=self.now(),
            trial_time_s=None,
            kind="note",
            detail={
                "what": "comfort limit decision",
                "decision": "continue" if go_on else "end session",
                "by": self.actor.username,
            },
        )
        self.db.add(event)
        return event

    def list_ratings(self, session_id: int) -> list[TrialRating]:
        self.get_or_raise(TherapySession, session_id, "session")
        query = (
            select(TrialRating)
            .where(TrialRating.session_id == session_id)
            .order_by(TrialRating.trial_index)
        )
        return list(self.db.scalars(query))

    # --- the session chart ----------------------------------------------------------------
    def get_session_record(self, session_id: int) -> SessionRecord | None:
        self.get_or_raise(TherapySession, session_id, "session")
        return self.db.get(SessionRecord, session_id)

    def save_session_record(self, session_id: int, **fields: Any) -> SessionRecord:
        """Set fields of the session's chart (electrodes, skin checks, notes); fields not
        given stay as they are, None clears one. One audit row per changed field."""
        session = self.get_or_raise(TherapySession, session_id, "session")
        if self.actor.therapist_id is None:
            raise PermissionDenied("the session chart is written by a logged-in account")
        self.open_patient(session.patient_id)
        values = check_record_fields(fields)
        row = self.db.get(SessionRecord, session_id)
        if row is None:
            row = SessionRecord(session_id=session_id, **{f: None for f in RECORD_FIELDS})
            self.db.add(row)
        before = {f: getattr(row, f) for f in values}
        for name, value in values.items():
            setattr(row, name, value)
        changed = self.audit_changes("session_record", session_id, before, values)
        if changed or row.updated_at is None:
            row.updated_at = self.now()
        self.db.flush()
        return row

    # --- exports --------------------------------------------------------------------------
    def record_export(
        self, kind: str, entity_id: int, fmt: str, out_dir: Path | str, files: Sequence[Path]
    ) -> None:
        """The audit row of one export: who (the actor), what (kind, id, format), where."""
        if kind not in EXPORT_KINDS:
            raise InvalidData(f"export kind must be one of {', '.join(EXPORT_KINDS)}")
        self.audit(
            "export",
            entity_id,
            f"{kind}_report",
            None,
            {
                "format": fmt,
                "out_dir": str(Path(out_dir).resolve()),
                "files": sorted(Path(f).name for f in files),
            },
        )
