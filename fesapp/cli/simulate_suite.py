"""`fesapp simulate --suite [DIR]`: every scenario of a directory in paper and clinical mode,
one table, and whether the clinical mode meets its targets (docs/control.md, docs/validation.md)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from fesapp.errors import UsageError

BUILTIN = "builtin"


def load_suite(directory: str) -> list:
    """The scenarios of `directory` (every *.json, sorted), or the built-in suite."""
    from fesapp.cli.files import read_json
    from fesapp.control.scenario import load_scenario

    if directory == BUILTIN:
        from fesapp.scenarios import builtin_suite

        return [load_scenario(d) for d in builtin_suite()]
    path = Path(directory)
    if not path.is_dir():
        raise UsageError(f"--suite {directory}: not a directory of scenario files")
    files = sorted(path.glob("*.json"))
    if not files:
        raise UsageError(f"--suite {directory}: the directory holds no *.json scenario files")
    out = []
    for f in files:
        try:
            sc = load_scenario(read_json(f, "scenario file"))
        except ValueError as exc:
            raise UsageError(f"scenario file {f}: {exc}") from None
        out.append(sc)
    return out


HEADER = (
    f"{'case':<20} {'trials':>6} {'changes':<9} {'mean after change':>17} {'ratio':>6} "
    f"{'worst':>11} {'vol':>6} {'>vol':>8} {'switches':>9} {'last10':>7} "
    f"{'final k / true':>17} {'k se':>6} {'k from':>6} {'checks':>6}"
)


def _row(r) -> str:
    p, c = r.modes["paper"], r.modes["clinical"]
    changes = ",".join(str(t) for t in r.changes[:3]) + ("…" if len(r.changes) > 3 else "")
    return (
        f"{r.name[:20]:<20} {r.trials:>6} {changes or '-':<9} "
        f"{p['mean_after_change']:>8.3f}/{c['mean_after_change']:<8.3f} {r.ratio:>6.3f} "
        f"{p['worst']:>5.2f}/{c['worst']:<5.2f} {c['voluntary']:>6.2f} "
        f"{p['above_voluntary']:>3}/{c['above_voluntary']:<4} "
        f"{p['switches']:>4}/{c['switches']:<4} "
        f"{p['switches_last10']:>3}/{c['switches_last10']:<3} "
        f"{p['final_k']:>4.2f}/{c['final_k']:<5.3f}/{c['true_k']:<5.2f} "
        f"{_k_se(c):>6} {_k_from(c):>6} {len(c.get('checks', [])):>6}" + _missed(r)
    )


def _k_se(c: dict) -> str:
    """The clinical k's standard error; `?` marks a k flagged uncertain (se > 0.05 or bound)."""
    se = c.get("final_k_se")
    if se is None:
        return "-"
    mark = "?" if c.get("final_k_uncertain") else ""
    return f"{se:.3f}{mark}" if se < 10 else f"inf{mark}"


def _k_from(c: dict) -> str:
    t = c.get("final_k_measured_trial")
    return "-" if t is None else f"t{t}"


def _missed(r) -> str:
    missed = [k for k, ok in r.targets().items() if not ok]
    return f"  MISSED {', '.join(missed)}" if missed else ""


def run_suite_command(directory: str, json_path: str | None, quiet: bool) -> int:
    from fesapp.control.suite import run_suite, summary

    scenarios = load_suite(directory)
    print(f"{len(scenarios)} scenarios; each figure paper/clinical, errors in rad vs the intended")
    print(HEADER)

    def show(r) -> None:
        print(_row(r), flush=True)

    results = run_suite(scenarios, on_case=None if quiet else show)
    s = summary(results)
    print("targets met: " + ", ".join(f"{k} {v}" for k, v in s["targets_met"].items()))
    print(
        f"final k within 0.1 of the truth in {100 * s['k_share']:.0f}% of the cases "
        f"({len(s['k_confident_misses'])} missed without the uncertain flag); "
        f"all targets {'met' if s['all_met'] else 'NOT met'}"
    )
    if json_path:
        out: dict[str, Any] = {"summary": s, "cases": [r.as_dict() for r in results]}
        Path(json_path).write_text(json.dumps(out, indent=2) + "\n")
    sys.stdout.flush()
    return 0
