"""The figures of a session report (the paper's Figs. 4-6 redrawn for a clinician: angles in
degrees, stimulation as pulse width in us, errors as RMS degrees, charge in uC), from the
report model only.

Figures are described first and drawn on demand (`FigureSpec.make`), so that a writer draws,
saves and drops one at a time and can report progress between them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from fesapp import figures
from fesapp.report.joints import JointInfo, JointTrialReport
from fesapp.report.model import INTENTION_SIGNAL, SessionReport, TrialReport
from fesapp.units import deg_array, uc
from fesapp.wording import abort_reason_sentence

TRIALS_PER_FIGURE = 8  # 4 columns x 2 rows: one A4 page, readable panels


@dataclass(frozen=True)
class FigureSpec:
    name: str  # a stable identifier, e.g. 'trials-1'
    title: str
    make: Callable[[], Figure]


def _panel(trial: TrialReport, intention_note: bool) -> dict[str, object]:
    s = trial.signals
    note = None
    if trial.status == "aborted":
        note = f"aborted: {abort_reason_sentence(trial.abort_reason)}"
    elif intention_note and INTENTION_SIGNAL not in s:
        note = "intended movement not stored"

    def degrees(name: str) -> np.ndarray | None:
        values = s.get(name)
        return None if values is None else deg_array(values)

    return {
        "label": trial.label,
        "time": s.get("time_s", np.zeros(0)),
        "angle": degrees("angle"),
        "reference": degrees("reference"),
        "intention": degrees(INTENTION_SIGNAL),
        "voluntary": degrees("voluntary_effort"),
        "pulse_width_us": s.get("pulse_width_us"),
        "note": note,
    }


def _trials_title(first: int, last: int) -> str:
    return f"Trial {first}" if first == last else f"Trials {first} to {last}"


def _chunks(items: Sequence[TrialReport], size: int) -> list[Sequence[TrialReport]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def _values(values: list[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


SWITCHING_TITLE = "Controller's selected model per trial (its k is not the patient's effort)"


def _switching(index: np.ndarray, selected: dict[str, np.ndarray]) -> Figure:
    fig = figures.switching_figure(index, selected, T_unit="s")
    fig.suptitle(SWITCHING_TITLE, fontsize=10)  # a bank value, not the patient's measured k
    return fig


def figure_specs(report: SessionReport) -> list[FigureSpec]:
    """The figures of `report`, in reading order."""
    specs: list[FigureSpec] = []
    missing = "" if report.intention_recorded else "; intended movement not stored"
    # the complete voluntary trial (an aborted attempt before it is in the tables, not here)
    voluntary = [t for t in report.trials if t.voluntary and t.status == "complete"]
    learning = [t for t in report.trials if not t.voluntary]
    if voluntary:
        specs.append(
            FigureSpec(
                "voluntary",
                f"Voluntary-only calibration trial (no stimulation){missing}",
                lambda: figures.trial_panels_figure(
                    [_panel(t, True) for t in voluntary], columns=1
                ),
            )
        )
    chunks = _chunks(learning, TRIALS_PER_FIGURE)
    angles = "joint angles" if report.joints else "elbow angle"
    for n, chunk in enumerate(chunks, start=1):
        first, last = chunk[0].index, chunk[-1].index
        specs.append(
            FigureSpec(
                f"trials-{n}",
                f"{_trials_title(first, last)}: {angles}, selected reference, estimated "
                f"voluntary effort, stimulation pulse width{missing}",
                lambda chunk=chunk: figures.trial_panels_figure(
                    [_panel(t, False) for t in chunk], columns=4
                ),
            )
        )
    if report.trials:
        index = np.array([t.index for t in report.trials])
        selected = {
            name: _values(
                [None if t.model is None else getattr(t.model, name) for t in report.trials]
            )
            for name in figures.PARAMS
        }
        selected["T"] = selected["T"] * report.period_s  # seconds, as everywhere else
        if not report.joints:  # a multi-joint session's models are its joints' (their table)
            specs.append(
                FigureSpec(
                    "switching",
                    f"{SWITCHING_TITLE}{' (fitted model)' if report.fitted else ''}: "
                    "zeta, omega, k, T",
                    lambda: _switching(index, selected),
                )
            )
        specs.append(_error_spec(report, index))
        stim = [t.stimulation for t in report.trials]
        delivered = [None if t.dose is None else t.dose.total_charge_uc for t in report.trials]
        known = report.dose is not None and report.dose.total_charge_uc is not None
        # the dose's delivered charge where the frequency is stored, else the per-sample sum
        charge = delivered if known else [uc(s.total_charge_nc) for s in stim]
        what = "delivered charge" if known else "charge at one pulse per control sample"
        specs.append(
            FigureSpec(
                "stimulation",
                f"Stimulation per trial: max pulse width, max current, {what}",
                lambda: figures.stimulation_figure(
                    index,
                    _values([s.max_pulse_width_us for s in stim]),
                    _values([s.max_current_ma for s in stim]),
                    _values(charge),
                    charge_unit="uC",
                ),
            )
        )
        if report.record.ratings:
            specs.append(
                FigureSpec(
                    "comfort",
                    "Comfort rating per trial (0-10 numeric rating scale) and the comfort limit",
                    lambda: comfort_figure(report),
                )
            )
    return specs


def _error_spec(report: SessionReport, index: np.ndarray) -> FigureSpec:
    """The RMS error per trial; a multi-joint session's per joint, against its reference."""
    if report.joints:
        by_joint = {
            joint.joint: _values(
                [None if (j := _of_joint(t, joint.index)) is None else j.rms_error_reference_deg
                 for t in report.trials]
            )
            for joint in report.joints
        }  # fmt: skip
        return FigureSpec(
            "error",
            "RMS tracking error per trial and joint, against its selected reference (aborted "
            "trials have none)",
            lambda: figures.error_figure(
                index, by_joint, title="Tracking error per trial and joint", ylabel="RMS error [°]"
            ),
        )
    series = {"vs selected reference": _values([t.rms_error_reference_deg for t in report.trials])}
    intent = _values([t.rms_error_intent_deg for t in report.trials])
    if not np.isnan(intent).all():
        series["vs intended movement"] = intent
    return FigureSpec(
        "error",
        "RMS tracking error per trial (aborted trials have none)",
        lambda: figures.error_figure(index, series, ylabel="RMS error [°]"),
    )


def _joint_panel(trial: TrialReport, joint: JointTrialReport) -> dict[str, object]:
    s = joint.signals

    def degrees(name: str) -> np.ndarray | None:
        values = s.get(name)
        return None if values is None else deg_array(values)

    note = None
    if trial.status == "aborted":
        note = f"aborted: {abort_reason_sentence(trial.abort_reason)}"
    elif trial.missing_note:
        note = trial.missing_note
    return {
        "label": trial.label,
        "time": s.get("time_s", np.zeros(0)),
        "angle": degrees("angle"),
        "reference": degrees("reference"),
        "intention": degrees(INTENTION_SIGNAL),
        "pulse_width_us": s.get("pulse_width_us"),
        "note": note,
    }


def _of_joint(trial: TrialReport, index: int) -> JointTrialReport | None:
    return next((j for j in trial.joints if j.info.index == index), None)


def joint_figure_specs(report: SessionReport, joint: JointInfo) -> list[FigureSpec]:
    """A joint of a multi-joint session: its angle against its reference in the last trial
    that recorded both, and its RMS error per trial."""
    specs: list[FigureSpec] = []
    name = f"joint-{joint.index}"
    recorded = [
        (t, j)
        for t in report.trials
        if (j := _of_joint(t, joint.index)) is not None
        and "angle" in j.signals
        and "reference" in j.signals
    ]
    if recorded:
        last, lj = recorded[-1]
        specs.append(
            FigureSpec(
                f"{name}-last",
                f"{joint.title}: angle and reference in {last.label}, and the pulse width",
                lambda: figures.trial_panels_figure(
                    [_joint_panel(last, lj)],
                    columns=1,
                    angle_label=f"{joint.joint} angle [°]",
                ),
            )
        )
    rows = [(t, _of_joint(t, joint.index)) for t in report.trials]
    rows = [(t, j) for t, j in rows if j is not None]
    if rows:
        index = np.array([t.index for t, _ in rows])
        series = {"vs reference": _values([j.rms_error_reference_deg for _, j in rows])}
        intent = _values([j.rms_error_intent_deg for _, j in rows])
        if not np.isnan(intent).all():
            series["vs intended movement"] = intent
        specs.append(
            FigureSpec(
                f"{name}-error",
                f"{joint.title}: RMS error per trial (aborted trials have none)",
                lambda: figures.error_figure(
                    index,
                    series,
                    title=f"{joint.joint}: RMS error per trial",
                    ylabel="RMS error [°]",
                ),
            )
        )
    return specs


def all_joint_figure_specs(report: SessionReport) -> list[FigureSpec]:
    """Every joint's figures (multi-joint sessions; [] for single-joint ones)."""
    return [spec for joint in report.joints for spec in joint_figure_specs(report, joint)]


def comfort_figure(report: SessionReport) -> Figure:
    """The therapist's comfort rating after each rated trial, with the patient's limit;
    skipped ratings are left empty at their trial number."""
    rec = report.record
    trials = np.array([r.trial_index for r in rec.ratings])
    values = _values([r.rating for r in rec.ratings])
    fig = Figure(figsize=(7, 3), layout="constrained")
    ax = fig.add_subplot()
    at_limit = np.isin(trials, rec.warnings)
    ax.bar(trials[~at_limit], values[~at_limit], color="C0", width=0.7, label="rating")
    if at_limit.any():
        ax.bar(trials[at_limit], values[at_limit], color="C3", width=0.7, label="at the limit")
    if rec.comfort_limit is not None:
        ax.axhline(rec.comfort_limit, color="C3", ls="--", lw=1,
                   label=f"comfort limit {rec.comfort_limit}")  # fmt: skip
    ax.set_ylim(0, 10.5)
    ax.set_xlabel("trial")
    ax.set_ylabel("comfort (0-10)")
    if 0 < len(trials) <= 30:
        ax.set_xticks(trials)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return fig
