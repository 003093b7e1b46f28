"""The clinical record of one session for its export: the therapist's comfort ratings and
notes, the session chart, and the stimulation dose, from stored data only.

- Ratings, notes and the chart come from the clinical-record tables (migration 0004), the
  comfort decisions from the session's events; nothing identifying is read.
- The dose is `fesapp.report.dose.session_dose` (the definition the TUI and the progress report
  use): stimulated trials and time, highest pulse width and current over stimulated samples,
  the delivered charge per channel in uC (pulse width x current x stimulation frequency x
  sample period) where the session recorded its stimulation frequency, else not known.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fesapp.report.dose import Dose, session_dose
from fesapp.report.progress import ChartInfo, RatingInfo
from fesapp.store.models import Event, SessionRecord, TrialRating
from fesapp.store.records import COMFORT_EVENT, RECORD_FIELDS

DOSE_NOTE = (
    "Dose: stimulated time and repetitions count every trial with stimulation (aborted ones "
    "too: it was delivered); delivered charge = sum of pulse width [us] x current [mA] x "
    "stimulation frequency [Hz] x sample period [s], in uC."
)


@dataclass(frozen=True)
class ComfortDecision:
    """The therapist's answer after a rating at or above the comfort limit."""

    trial_index: int | None
    decision: str  # 'continue' or 'end session'
    by: str | None


@dataclass(frozen=True)
class ClinicalRecord:
    comfort_limit: int | None  # the patient's limit now (None: not known)
    ratings: tuple[RatingInfo, ...]
    warnings: tuple[int, ...]  # trials whose rating reached the limit
    decisions: tuple[ComfortDecision, ...]
    chart: ChartInfo | None

    def rating_of(self, trial_index: int) -> RatingInfo | None:
        for r in self.ratings:
            if r.trial_index == trial_index:
                return r
        return None


EMPTY_RECORD = ClinicalRecord(None, (), (), (), None)


def clinical_record(
    events: Sequence[Event],
    ratings: Sequence[TrialRating],
    record: SessionRecord | None,
    comfort_limit: int | None,
) -> ClinicalRecord:
    warnings, decisions = [], []
    for e in events:
        detail = e.detail or {}
        if e.kind == "warning" and detail.get("what") == COMFORT_EVENT:
            warnings.append(e.trial_index)
        elif e.kind == "note" and detail.get("what") == "comfort limit decision":
            decisions.append(ComfortDecision(e.trial_index, str(detail.get("decision")),
                                             detail.get("by")))  # fmt: skip
    chart = None if record is None else ChartInfo(**{f: getattr(record, f) for f in RECORD_FIELDS})
    return ClinicalRecord(
        comfort_limit=comfort_limit,
        ratings=tuple(RatingInfo(r.trial_index, r.rating, r.note) for r in ratings),
        warnings=tuple(i for i in warnings if i is not None),
        decisions=tuple(decisions),
        chart=chart,
    )


def trial_doses(
    config: Mapping[str, object], trials: Sequence[Mapping[str, np.ndarray]]
) -> tuple[Dose, tuple[Dose, ...]]:
    """The session's dose and each trial's (the same definition, one trial at a time)."""
    return session_dose(config, trials), tuple(session_dose(config, [t]) for t in trials)
