"""Figures a clinician reads, like the paper's Figs. 4-6, from plain arrays.

matplotlib's object API only (Figure, never pyplot state), so figures can be made in worker
threads and in tests. Used by `fesapp simulate --plot` and by the session reports.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

PARAMS = ("zeta", "omega", "k", "T")
LABELS = {"zeta": "ζ", "omega": "ω [rad/s]", "k": "k", "T": "T [samples]"}


def voluntary_figure(
    t: np.ndarray,
    intention: np.ndarray,
    voluntary_only: np.ndarray,
    title: str = "Voluntary-only response",
) -> Figure:
    """Paper Fig. 4: the intended movement against what the patient achieves alone."""
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(t, intention[:, 0], "k--", label="intended movement B* r~")
    ax.plot(t, voluntary_only[:, 0], label="voluntary only G* H* r~")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angle [rad]")
    ax.set_title(title)
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    return fig


def trials_figure(
    t: np.ndarray, trials: Sequence[Mapping[str, np.ndarray | int]], columns: int = 4
) -> Figure:
    """Paper Fig. 5: per trial the angle against the selected reference and the intention, the
    estimated voluntary effort, and the applied stimulation (second row of each trial)."""
    n = len(trials)
    cols = min(columns, max(n, 1))
    rows = -(-n // cols)
    fig = Figure(figsize=(3.2 * cols, 4.2 * rows), layout="constrained")
    grid = fig.add_gridspec(2 * rows, cols, height_ratios=[2, 1] * rows)
    for i, tr in enumerate(trials):
        r, c = divmod(i, cols)
        ax = fig.add_subplot(grid[2 * r, c])
        ax.plot(t, np.asarray(tr["intention"])[:, 0], "k--", lw=1, label="intended")
        ax.plot(t, np.asarray(tr["reference"])[:, 0], "C1", lw=1, label="selected reference")
        ax.plot(t, np.asarray(tr["voluntary"])[:, 0], "C2:", lw=1, label="est. voluntary")
        ax.plot(t, np.asarray(tr["angle"])[:, 0], "C0", lw=1.5, label="angle")
        ax.set_title(f"trial {tr['trial']}", fontsize=9)
        ax.tick_params(labelsize=7)
        if i == 0:
            ax.legend(fontsize=6, loc="lower right")
        ax2 = fig.add_subplot(grid[2 * r + 1, c], sharex=ax)
        ax2.plot(t, np.asarray(tr["input"])[:, 0], "C3", lw=1)
        ax2.set_ylabel("FES u", fontsize=7)
        ax2.tick_params(labelsize=7)
        ax2.set_xlabel("time [s]", fontsize=7)
    return fig


def switching_figure(
    trial: np.ndarray,
    selected: Mapping[str, np.ndarray],
    truth: Mapping[str, np.ndarray] | None = None,
) -> Figure:
    """Paper Fig. 6: the switching signal as the selected zeta, omega, k, T per trial."""
    fig = Figure(figsize=(7, 6), layout="constrained")
    axes = fig.subplots(len(PARAMS), 1, sharex=True)
    for ax, name in zip(axes, PARAMS, strict=True):
        ax.step(trial, selected[name], where="post", label="selected")
        if truth is not None:
            ax.step(trial, truth[name], "k--", where="post", lw=1, label="true")
        ax.set_ylabel(LABELS[name])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("trial")
    fig.suptitle("Selected model per trial")
    return fig


def error_figure(
    trial: np.ndarray, series: Mapping[str, np.ndarray], title: str = "Tracking error per trial"
) -> Figure:
    """Error norms per trial, one line per series (e.g. vs reference, vs intention)."""
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.add_subplot()
    for name, values in series.items():
        ax.plot(trial, values, marker="o", ms=3, label=name)
    ax.set_xlabel("trial")
    ax.set_ylabel("‖error‖₂ [rad]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def _columns(values: np.ndarray | None) -> np.ndarray | None:
    """A signal as (samples, columns), or None."""
    if values is None:
        return None
    arr = np.asarray(values, dtype=float)
    return arr.reshape(len(arr), -1)


def _plot(ax, t: np.ndarray, values: np.ndarray | None, style: str, label: str, **kw) -> None:
    cols = _columns(values)
    if cols is None:
        return
    for j in range(cols.shape[1]):
        name = label if cols.shape[1] == 1 else f"{label} [{j}]"
        ax.plot(t, cols[:, j], style, label=name, **kw)


def trial_panels_figure(
    panels: Sequence[Mapping[str, object]], columns: int = 4, title: str | None = None
) -> Figure:
    """Paper Fig. 5 from recorded trials of any length: per panel the angle against the selected
    reference (and the intended movement when it is given), the estimated voluntary effort, and
    below the applied stimulation input.

    Each panel maps 'label' and 'time' to values and may hold 'angle', 'reference', 'intention',
    'voluntary', 'input' arrays (missing ones are not drawn) and a 'note' shown in the panel.
    """
    n = len(panels)
    cols = min(columns, max(n, 1))
    rows = max(-(-n // cols), 1)
    fig = Figure(figsize=(3.2 * cols, 4.2 * rows), layout="constrained")
    grid = fig.add_gridspec(2 * rows, cols, height_ratios=[2, 1] * rows)
    for i, panel in enumerate(panels):
        r, c = divmod(i, cols)
        t = np.asarray(panel["time"], dtype=float)
        ax = fig.add_subplot(grid[2 * r, c])
        _plot(ax, t, panel.get("intention"), "k--", "intended", lw=1)
        _plot(ax, t, panel.get("reference"), "C1", "selected reference", lw=1)
        _plot(ax, t, panel.get("voluntary"), "C2:", "est. voluntary", lw=1)
        _plot(ax, t, panel.get("angle"), "C0", "angle", lw=1.5)
        ax.set_title(str(panel["label"]), fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if panel.get("note"):
            ax.text(
                0.02,
                0.95,
                str(panel["note"]),
                transform=ax.transAxes,
                fontsize=6,
                va="top",
                color="C3",
            )
        if i == 0:
            ax.set_ylabel("angle [rad]", fontsize=7)
            if ax.get_lines():
                ax.legend(fontsize=6, loc="lower right")
        ax2 = fig.add_subplot(grid[2 * r + 1, c], sharex=ax)
        _plot(ax2, t, panel.get("input"), "C3", "FES u", lw=1)
        if panel.get("input") is None:
            ax2.text(0.5, 0.5, "not recorded", transform=ax2.transAxes, ha="center", fontsize=7)
        ax2.set_ylabel("FES u", fontsize=7)
        ax2.tick_params(labelsize=7)
        ax2.set_xlabel("time [s]", fontsize=7)
        ax2.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig


def stimulation_figure(
    trial: np.ndarray,
    max_pulse_width_us: np.ndarray,
    max_current_ma: np.ndarray,
    total_charge_nc: np.ndarray,
    title: str = "Stimulation per trial",
) -> Figure:
    """Per trial: the largest pulse width and current sent, and the total charge (NaN = none
    recorded)."""
    fig = Figure(figsize=(7, 5.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    series = (
        (max_pulse_width_us, "max pulse\nwidth [us]"),
        (max_current_ma, "max current\n[mA]"),
        (total_charge_nc, "total charge\n[nC]"),
    )
    for ax, (values, label) in zip(axes, series, strict=True):
        ax.bar(trial, values, color="C3", width=0.7)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axes[-1].set_xlabel("trial")
    fig.suptitle(title)
    return fig
