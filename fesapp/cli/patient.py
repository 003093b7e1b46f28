"""`fesapp patient list|archive|restore|comfort-limit|limits`: the patient actions of the TUI's
patient screen from a shell, with the same rules and audit rows (they call the same repository
methods): any account archives a patient and sets the comfort limit of a patient it may open;
only an admin lists or restores archived patients and changes safety limits. Every command
needs a login (`FESAPP_USER`/`FESAPP_PASSWORD`, else a prompt).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from typing import Any

from fesapp.cli.db import add_db_option
from fesapp.errors import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "patient", help="list, archive or restore patients; comfort limit; safety limits"
    )
    sub = parser.add_subparsers(dest="patient_command", metavar="ACTION", required=True)

    listing = sub.add_parser("list", help="patients with their comfort limit and limits version")
    listing.add_argument(
        "--archived", action="store_true", help="the archived patients instead (admin only)"
    )
    add_db_option(listing)
    listing.set_defaults(func=run_list)

    archive = sub.add_parser(
        "archive", help="hide a patient from the lists; every record is kept (an admin restores)"
    )
    archive.add_argument("code", metavar="CODE")
    add_db_option(archive)
    archive.set_defaults(func=run_archive)

    restore = sub.add_parser("restore", help="restore an archived patient (admin only)")
    restore.add_argument("code", metavar="CODE")
    add_db_option(restore)
    restore.set_defaults(func=run_restore)

    comfort = sub.add_parser(
        "comfort-limit",
        help="show or set the comfort limit (0-10): a rating at or above it after a trial "
        "asks whether to continue",
    )
    comfort.add_argument("code", metavar="CODE")
    comfort.add_argument("value", metavar="VALUE", nargs="?", help="the new limit, 0-10")
    add_db_option(comfort)
    comfort.set_defaults(func=run_comfort_limit)

    limits = sub.add_parser(
        "limits",
        help="show the patient's safety limits (and what today's bounds refuse), or store a "
        "new version with --set (admin only)",
    )
    limits.add_argument("code", metavar="CODE")
    limits.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change one field, e.g. max_session_s=3600 or 'channel[1].max_current_ma=40' "
        "(repeatable; fields and units as `fesapp patient limits CODE` lists them); a "
        "channel's own joint-angle window in degrees: 'channel[3].angle_window=-30..70' (the "
        "joint that channel's muscle moves is held to it; none: the patient's window applies); "
        "the joint it is: 'channel[3].joint=wrist' (shoulder, elbow or wrist; a session puts "
        "that joint on this channel whatever order --joints gives; none: the joint at the "
        "channel's place in --joints)",
    )
    add_db_option(limits)
    limits.set_defaults(func=run_limits)


def _with_patient(args: argparse.Namespace, action: Callable[[Any, Any], Any]) -> Any:
    """`action(repo, patient)` in one unit of work as the logged-in account; store errors
    (unknown code, not allowed, read-only database) as one line."""
    from fesapp.cli.login import login
    from fesapp.store import StoreError, open_store

    try:
        with open_store(args.db, create=False, read_only=None) as store:  # reads a read-only copy
            actor = login(store, "a login")
            with store.unit_of_work(actor) as repo:
                patient = None
                if getattr(args, "code", None) is not None:
                    patient = repo.get_patient_by_code(args.code.strip())
                return action(repo, patient)
    except (StoreError, ValueError) as exc:
        raise UsageError(str(exc)) from exc


def run_list(args: argparse.Namespace) -> int:
    def collect(repo, _):
        patients = repo.archived_patients() if args.archived else repo.list_patients()
        rows = []
        for p in patients:
            current = repo.current_limits(p.id)
            version = "no limits" if current is None else f"limits v{current.version}"
            archived = "" if p.archived_at is None else f"  archived {p.archived_at:%Y-%m-%d}"
            rows.append(f"{p.code}  comfort limit {p.comfort_limit}  {version}{archived}")
        return rows

    rows = _with_patient(args, collect)
    print("\n".join(rows) if rows else ("no archived patients" if args.archived else "no patients"))
    return 0


def run_archive(args: argparse.Namespace) -> int:
    code = _with_patient(args, lambda repo, p: repo.archive_patient(p.id).code)
    print(f"patient {code} archived (every record kept; `fesapp patient restore {code}` by an "
          "admin brings it back)")  # fmt: skip
    return 0


def run_restore(args: argparse.Namespace) -> int:
    code = _with_patient(args, lambda repo, p: repo.restore_patient(p.id).code)
    print(f"patient {code} restored")
    return 0


def run_comfort_limit(args: argparse.Namespace) -> int:
    value = None
    if args.value is not None:
        try:
            value = int(args.value.strip())
        except ValueError:
            raise UsageError(
                f"the comfort limit is a whole number 0-10, got {args.value!r}"
            ) from None

    def act(repo, p):
        if value is None:
            return repo.open_patient(p.id).comfort_limit, False
        before = repo.open_patient(p.id).comfort_limit
        return repo.set_comfort_limit(p.id, value).comfort_limit, before != value

    limit, changed = _with_patient(args, act)
    code = args.code.strip()
    if value is None:
        print(f"patient {code}: comfort limit {limit} (0-10)")
    else:
        print(f"patient {code}: comfort limit {'set to' if changed else 'already'} {limit}")
    return 0


WINDOW_FIELD = re.compile(r"channel\[([1-8])\]\.angle_window")
JOINT_FIELD = re.compile(r"channel\[([1-8])\]\.joint")
WINDOW_SYNTAX = "MIN..MAX in degrees (e.g. -30..70), or none for the patient's window"


def _parse_window(field: str, text: str) -> tuple[float | None, float | None]:
    """'-30..70' (degrees) -> the window in radians; 'none' -> (None, None). The window's
    bounds are checked with the rest of the limits (`SafetyLimits`)."""
    text = text.strip()
    if text.lower() == "none":
        return None, None
    parts = text.split("..")
    if len(parts) != 2:
        raise UsageError(f"--set {field}: {text!r} is not {WINDOW_SYNTAX}")
    ends = []
    for part, end in zip(parts, ("minimum", "maximum"), strict=True):
        try:
            value = float(part)
        except ValueError:
            raise UsageError(
                f"--set {field}: the {end} {part.strip()!r} is not a number: give {WINDOW_SYNTAX}"
            ) from None
        if not math.isfinite(value):
            raise UsageError(f"--set {field}: the {end} {part.strip()!r} is not a finite number")
        ends.append(math.radians(value))
    return ends[0], ends[1]


def _parse_joint(field: str, text: str) -> str | None:
    """'wrist' -> the joint; 'none' (or nothing) -> None (the channel names no joint)."""
    from fesapp.store.limits import JOINT_NAMES

    value = text.strip().lower()
    if value in ("", "none"):
        return None
    if value not in JOINT_NAMES:
        raise UsageError(
            f"--set {field}: {text.strip()!r} is not a joint: give {', '.join(JOINT_NAMES)}, or "
            "none (the joint at the channel's place in --joints)"
        )
    return value


def _parse_set(items: list[str]) -> dict[str, float | str | None]:
    """The --set changes as `SafetyLimits.flat()` keys; None removes a key (a channel window or
    joint set to none)."""
    out: dict[str, float | str | None] = {}
    for item in items:
        field, sep, text = item.partition("=")
        field = field.strip()
        if not sep or not field:
            raise UsageError(f"--set needs FIELD=VALUE, got {item!r}")
        window = WINDOW_FIELD.fullmatch(field)
        if window:
            lo, hi = _parse_window(field, text)
            out[f"channel[{window[1]}].angle_min_rad"] = lo
            out[f"channel[{window[1]}].angle_max_rad"] = hi
            continue
        if JOINT_FIELD.fullmatch(field):
            out[field] = _parse_joint(field, text)
            continue
        if not re.fullmatch(r"channel\[[1-8]\]\.(max_current_ma|max_pulse_width_us)|\w+", field):
            hint = ""
            if re.fullmatch(r"channel\[\d\]\.angle_\w*", field):
                hint = f" (a channel's window: 'channel[N].angle_window={WINDOW_SYNTAX.split()[0]}'"
                hint += " in degrees, channel 1-8)"
            raise UsageError(f"--set: {field!r} is not a limits field{hint}")
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"--set {field}: {text.strip()!r} is not a number") from None
        if not math.isfinite(value):
            raise UsageError(f"--set {field}: {text.strip()!r} is not a finite number")
        out[field] = value
    return out


CHANNEL_FIELDS = (
    "max_current_ma",
    "max_pulse_width_us",
    "angle_min_rad",
    "angle_max_rad",
    "joint",
)


def _limits_from_flat(flat: dict[str, Any]):  # -> SafetyLimits (LimitsError, UsageError)
    from dataclasses import fields

    from fesapp.store import ChannelLimit, SafetyLimits

    scalar = [f.name for f in fields(SafetyLimits) if f.name != "channels"]
    channels: dict[int, dict[str, Any]] = {}
    for key, value in flat.items():
        m = re.fullmatch(r"channel\[(\d)\]\.(\w+)", key)
        if m and m[2] in CHANNEL_FIELDS:
            channels.setdefault(int(m[1]), {})[m[2]] = value
        elif key not in scalar:
            known = ", ".join(scalar)
            raise UsageError(
                f"--set: {key!r} is not a limits field (fields: {known}, "
                "channel[N].max_current_ma, channel[N].max_pulse_width_us, "
                "channel[N].angle_window, channel[N].joint)"
            )
    missing = [name for name in scalar if name not in flat]
    if missing:
        missing += [f"channel[{ch}].{n}" for ch, values in sorted(channels.items())
                    for n in CHANNEL_FIELDS[:2] if n not in values]  # fmt: skip
        raise UsageError(f"the patient has no limits yet: --set every field ({', '.join(missing)})")
    for ch, values in sorted(channels.items()):
        lacking = [f"channel[{ch}].{n}" for n in CHANNEL_FIELDS[:2] if n not in values]
        if lacking:
            raise UsageError(
                f"channel {ch} has no limits yet: --set {' and '.join(lacking)} too (a channel "
                "that may stimulate needs its max current and max pulse width)"
            )
    return SafetyLimits(
        channels=tuple(
            ChannelLimit(
                ch,
                v["max_current_ma"],
                v["max_pulse_width_us"],
                v.get("angle_min_rad"),
                v.get("angle_max_rad"),
                v.get("joint"),
            )
            for ch, v in sorted(channels.items())
        ),
        **{name: flat[name] for name in scalar},
    )


def _shown(field: str, value: float | str) -> str:
    if isinstance(value, str):
        return value
    if field.endswith("_rad"):
        return f"{value:g} ({math.degrees(value):.1f}°)"
    return f"{value:g}"


def _window_shown(lo: float | None, hi: float | None) -> str:
    """A channel's own joint-angle window in degrees (radians after it), or that it has none."""
    if lo is None and hi is None:
        return "none (angle_min_rad..angle_max_rad apply)"

    def one(value: float | None, fmt: str, unit: float) -> str:
        return "?" if value is None else format(value * unit, fmt)

    return (
        f"{one(lo, '.4g', 180 / math.pi)}..{one(hi, '.4g', 180 / math.pi)}° "
        f"({one(lo, '.4g', 1.0)}..{one(hi, '.4g', 1.0)} rad)"
    )


def _rows(flat: dict[str, Any]) -> list[tuple[str, str]]:
    """The limits as (field, value) lines: every `flat()` field, a channel's window as one
    `channel[N].angle_window` line after its pulse width (none when it has no window), then
    its `channel[N].joint` (none when it names none)."""
    rows = []
    for key, value in flat.items():
        m = re.fullmatch(r"channel\[(\d)\]\.(\w+)", key)
        if m and m[2] in CHANNEL_FIELDS[2:]:
            continue
        rows.append((key, _shown(key, value)))
        if m and m[2] == "max_pulse_width_us":
            window = [flat.get(f"channel[{m[1]}].{end}") for end in CHANNEL_FIELDS[2:4]]
            rows.append((f"channel[{m[1]}].angle_window", _window_shown(*window)))
            joint = flat.get(f"channel[{m[1]}].joint")
            unnamed = "none (the joint at the channel's place in --joints)"
            rows.append((f"channel[{m[1]}].joint", joint or unnamed))
    return rows


def run_limits(args: argparse.Namespace) -> int:
    from fesapp.store import LimitsError
    from fesapp.store.limit_check import unchecked_limits, version_problems

    changes = _parse_set(args.set)

    def act(repo, p):
        current = repo.current_limits(p.id)
        before = {} if current is None else unchecked_limits(current).flat()
        if not changes:
            problems = [] if current is None else version_problems(p.code, current)
            return p.code, current and current.version, before, problems, None
        merged = {k: v for k, v in {**before, **changes}.items() if v is not None}
        try:
            limits = _limits_from_flat(merged)
        except LimitsError as exc:
            raise UsageError(f"limits not saved: {exc}") from None
        version = repo.set_limits(p.id, limits)
        return p.code, version.version, limits.flat(), [], (current and current.version)

    code, version, flat, problems, previous = _with_patient(args, act)
    if changes:
        if previous == version:
            print(f"patient {code}: limits unchanged (v{version})")
        else:
            print(f"patient {code}: limits v{version} stored (audited)")
    elif version is None:
        print(f"patient {code}: no safety limits set (a session cannot start)")
        return 0
    else:
        print(f"patient {code}: limits v{version}")
    rows = _rows(flat)
    width = max(len(k) for k, _ in rows)
    for key, text in rows:
        print(f"  {key:<{width}}  {text}")
    for problem in problems:
        print(f"NOT ALLOWED: {problem.sentence()}")
    return 1 if problems else 0
