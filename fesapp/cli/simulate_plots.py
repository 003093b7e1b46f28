"""PNG figures of a simulated run (paper Figs. 4-6) for `fesapp simulate --plot`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fesapp import figures


def pick_trials(total: int, count: int = 8) -> list[int]:
    """Trials to show in the per-trial figure: spread over the run, first and last included."""
    if total <= count:
        return list(range(1, total + 1))
    return sorted({round(v) for v in np.linspace(1, total, count)})


def write_figures(out: Path, scenario, config, records) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    t = np.arange(config.N) * config.Ts
    patient = scenario.simulated_patient()
    paths = []
    phases = sorted({p.from_trial for p in scenario.patient})
    fig = figures.voluntary_figure(
        t,
        patient.intention(1),
        patient.voluntary_only(1),
        title="Voluntary-only response (trial 1)",
    )
    paths.append(_save(fig, out / "fig4_voluntary.png"))
    if len(phases) > 1:
        k = phases[-1]
        fig = figures.voluntary_figure(
            t,
            patient.intention(k),
            patient.voluntary_only(k),
            title=f"Voluntary-only response (from trial {k})",
        )
        paths.append(_save(fig, out / "fig4_voluntary_after_change.png"))
    chosen = [records[k - 1] for k in pick_trials(len(records))]
    panels = [
        {
            "trial": r.trial,
            "angle": r.y,
            "reference": r.update.reference,
            "intention": r.intention,
            "voluntary": r.update.voluntary_output,
            "input": r.u,
        }
        for r in chosen
    ]
    paths.append(_save(figures.trials_figure(t, panels), out / "fig5_trials.png"))
    trial = np.array([r.trial for r in records])
    selected = {
        name: np.array([r.update.model.as_dict()[name] for r in records])  # clinical: the fit
        for name in figures.PARAMS
    }
    truth = {
        name: np.array([patient.params(k).as_dict()[name] for k in trial])
        for name in figures.PARAMS
    }
    paths.append(
        _save(figures.switching_figure(trial, selected, truth), out / "fig6_switching.png")
    )
    errors = {
        "‖B_q r~ - y‖ (selected reference)": np.array([r.update.error_reference for r in records]),
        "‖B* r~ - y‖ (true intention)": np.array([r.error_intent for r in records]),
    }
    paths.append(_save(figures.error_figure(trial, errors), out / "errors.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110, metadata={"Software": None})
    return path
