"""After a trial: what the therapist sees of it (TrialSummary) and what the store keeps of it
(a TrialRecord with its events: role, clipping, the fault or e-stop)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fesapp.control.engine import TrialUpdate
from fesapp.session.loop import TrialResult
from fesapp.session.recording import utc
from fesapp.store.sessions import EventRecord, TrialRecord


@dataclass
class TrialSummary:
    """One trial as the therapist sees it."""

    index: int  # session trial index: 0 = voluntary-only calibration
    status: str
    abort_kind: str | None
    abort_detail: str | None
    samples: int
    update: TrialUpdate | None
    error_intent: float | None
    result: TrialResult = field(repr=False)
    voluntary: bool = False  # a voluntary-only calibration trial (the first, or its redo)

    @property
    def selected(self) -> dict[str, Any] | None:
        return None if self.update is None else self.update.params.as_dict()


def trial_events(result: TrialResult, voluntary: bool) -> list[EventRecord]:
    """The trial's events for the store: its role (a voluntary redo is not trial 0), each
    clipping episode, and the fault or e-stop that ended it."""
    events = (
        [EventRecord("note", {"role": "voluntary", "detail": "voluntary-only calibration trial"})]
        if voluntary
        else []
    )
    events += [
        EventRecord(
            "clipped",
            {
                "channel": c.channel,
                "kind": c.kind,
                "first_sample": c.first_sample,
                "count": c.count,
                "max_requested_us": c.max_requested,
                "limit_us": c.limit,
            },
        )
        for c in result.clips
    ]
    if not result.complete:
        kind = "estop" if result.abort_kind == "estop" else "fault"
        events.append(
            EventRecord(
                kind,
                {
                    "kind": result.abort_kind,
                    "detail": result.abort_detail,
                    "fault_at_s": _rel(result.fault_at, result.started_at),
                    "stop_written_at_s": _rel(result.stop_written_at, result.started_at),
                },
                trial_time_s=_rel(result.fault_at, result.started_at),
            )
        )
    return events


def trial_record(
    index: int,
    result: TrialResult,
    update: TrialUpdate | None,
    intention: np.ndarray | None,
    error_intent: float | None,
    voluntary: bool,
) -> TrialRecord:
    """The stored trial: its signals, the learning step's outcome (complete trials), events."""
    voluntary_effort = (
        np.zeros_like(result.angle) if update is None else update.voluntary_output[: result.samples]
    )
    return TrialRecord(
        trial_index=index,
        status=result.status,
        started_at=utc(time.time() - (result.ended_at - result.started_at)),
        ended_at=utc(),
        signals={
            "time_s": result.time,
            "reference": result.reference,
            "angle": result.angle,
            "applied_input": result.u_applied,
            "pulse_width_us": result.pulse_us.astype(np.int16),
            "current_ma": result.current_mA.astype(np.int16),
            "voluntary_effort": voluntary_effort,
        }
        | ({} if intention is None else {"intention": intention}),
        residual=None if update is None else update.residuals,
        selected_candidate=None if update is None else update.index,
        switched=False if update is None else update.switched,
        error_reference=None if update is None else update.error_reference,
        error_intent=error_intent,
        abort_reason=None if result.complete else f"{result.abort_kind}: {result.abort_detail}",
        events=trial_events(result, voluntary),
    )


def _rel(t: float | None, t0: float) -> float | None:
    return None if t is None else float(t - t0)
