"""`fesapp bank check|design|dwell`: candidate bank design from an uncertainty box (Sec. V)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from fesapp.errors import UsageError

AXES = ("zeta", "omega", "k", "T")
PAPER_N, PAPER_TS = 400, 0.01  # the paper's trial (emmilc.md section 1), used without a scenario


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("bank", help="candidate bank: cover radius, design, dwell")
    cmds = parser.add_subparsers(dest="bank_command", metavar="COMMAND", required=True)

    check = cmds.add_parser("check", help="cover radius of a candidate set over a box")
    check.add_argument("grid", metavar="GRID.json", help="grid, scenario or candidate list")
    _box_args(check, required=False)
    _search_args(check, samples=4096, starts=8)
    check.set_defaults(func=_check)

    design = cmds.add_parser("design", help="a candidate list covering a box within a radius")
    _box_args(design, required=True)
    design.add_argument("--radius", type=float, required=True, help="cover radius in (0, 1)")
    design.add_argument("--out", metavar="GRID.json", help="write the candidate list here")
    design.add_argument(
        "--no-uniform", action="store_true", help="skip the search for the uniform grid"
    )
    _search_args(design, samples=1024, starts=8)
    design.set_defaults(func=_design)

    dwell = cmds.add_parser("dwell", help="smallest dwell from nominal NOILC convergence")
    dwell.add_argument("grid", metavar="GRID.json", help="grid, scenario or candidate list")
    dwell.add_argument("--Q", type=float, help="NOILC weight (default: scenario, else 10)")
    dwell.add_argument("--kernel", type=float, nargs="+", help="motion kernel [rad]")
    dwell.add_argument("--N", type=int, help="samples per trial")
    dwell.add_argument("--Ts", type=float, help="sample period [s]")
    dwell.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    _limit_arg(dwell)
    dwell.set_defaults(func=_dwell)


DEFAULT_MAX_CANDIDATES = 20_000  # cover checks and dwell grow with the bank (memory and time)


def _limit_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--max-candidates",
        type=int,
        default=DEFAULT_MAX_CANDIDATES,
        metavar="N",
        help=f"refuse candidate sets above N (default {DEFAULT_MAX_CANDIDATES:,})",
    )


def _check_numbers(args: argparse.Namespace) -> None:
    """One clear line for every number option out of range (never a silent default)."""
    N, Ts = getattr(args, "N", None), getattr(args, "Ts", None)
    if N is not None and not 2 <= N <= 100_000:
        raise UsageError(f"--N must be a whole number of samples in [2, 100000], got {N}")
    if Ts is not None and not (math.isfinite(Ts) and 1e-5 <= Ts <= 1.0):
        raise UsageError(f"--Ts must be a sample period in [1e-5, 1] s, got {Ts!r}")
    Q = getattr(args, "Q", None)
    if Q is not None and not (math.isfinite(Q) and 0 < Q <= 1e9):
        raise UsageError(f"--Q must be a number in (0, 1e9], got {Q!r}")
    kernel = getattr(args, "kernel", None)
    if kernel is not None and not all(math.isfinite(v) and abs(v) <= 10 for v in kernel):
        raise UsageError(f"--kernel must be angles within 10 rad, got {kernel!r}")
    if getattr(args, "max_candidates", 1) < 1:
        raise UsageError(f"--max-candidates must be >= 1, got {args.max_candidates}")
    for name in ("samples", "starts"):
        v = getattr(args, name, None)
        if v is not None and v > 10**6:
            raise UsageError(f"--{name} must be at most 1000000, got {v}")
    radius = getattr(args, "radius", None)
    if radius is not None and not (math.isfinite(radius) and 0 < radius < 1):
        raise UsageError(f"--radius must be in (0, 1), got {radius!r}")


def _box_args(p: argparse.ArgumentParser, required: bool) -> None:
    hint = "" if required else " (default: the candidates' hull)"
    for a in AXES:
        p.add_argument(f"--{a}", metavar="A:B", required=required, help=f"{a} range{hint}")


def _search_args(p: argparse.ArgumentParser, samples: int, starts: int) -> None:
    p.add_argument("--samples", type=int, default=samples, help=f"box samples (default {samples})")
    p.add_argument("--starts", type=int, default=starts, help="local searches from the worst")
    p.add_argument("--seed", type=int, default=0, help="sample seed")
    _limit_arg(p)
    p.add_argument("--N", type=int, help="samples per trial (default: scenario, else 400)")
    p.add_argument("--Ts", type=float, help="sample period [s] (default: scenario, else 0.01)")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")


def parse_range(name: str, text: str) -> tuple[float, float]:
    parts = text.split(":")
    try:
        vals = [float(x) for x in parts]
    except ValueError:
        raise UsageError(f"--{name} must be A:B (numbers), got {text!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise UsageError(f"--{name} must be finite numbers A:B, got {text!r}")
    if len(vals) == 1:
        vals = vals * 2
    if len(vals) != 2 or vals[0] > vals[1]:
        raise UsageError(f"--{name} must be A:B with A <= B, got {text!r}")
    return vals[0], vals[1]


def _read(path: str, max_candidates: int | None) -> tuple[list, dict]:
    """Candidates and the scenario fields (N, Ts, Q, kernel) the file holds, if any."""
    from fesapp.cli.files import read_json
    from fesapp.control.bank import GridError, candidates_from_json

    data = read_json(path, "file")
    try:
        cands = candidates_from_json(data, f"file {path}", max_candidates=max_candidates)
    except GridError as exc:
        raise UsageError(str(exc)) from None
    meta = {k: data[k] for k in ("N", "Ts", "Q", "kernel") if isinstance(data, dict) and k in data}
    return cands, meta


def _setup(args: argparse.Namespace, meta: dict):
    from fesapp.control.candidate_gap import MetricSetup

    try:
        return MetricSetup(
            N=args.N if args.N is not None else meta.get("N", PAPER_N),
            Ts=args.Ts if args.Ts is not None else meta.get("Ts", PAPER_TS),
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _box(args: argparse.Namespace, cands: list | None):
    from fesapp.control.cover import Box

    ranges = {}
    hull = Box.hull(cands) if cands else None
    for i, a in enumerate(AXES):
        text = getattr(args, a)
        ranges[a] = parse_range(a, text) if text else (hull.lo[i], hull.hi[i])
    try:
        return Box.from_ranges(ranges)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _check_output(args: argparse.Namespace) -> None:
    for option in ("json", "out"):
        path = getattr(args, option, None)
        if path is None:
            continue
        p = Path(path)
        if not p.parent.is_dir():
            raise UsageError(f"--{option} {path}: the folder {p.parent} does not exist")
        if p.is_dir():
            raise UsageError(f"--{option} {path}: is a directory, give a file name")


def _emit(result: dict, args: argparse.Namespace) -> None:
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


def _fmt(p: dict) -> str:
    return ", ".join(f"{a}={p[a]:.4g}" for a in AXES)


def _check(args: argparse.Namespace) -> int:
    from fesapp.control.cover import cover_radius

    if args.samples < 1 or args.starts < 0:
        raise UsageError("--samples must be >= 1 and --starts >= 0")
    _check_numbers(args)
    _check_output(args)
    cands, meta = _read(args.grid, args.max_candidates)
    setup, box = _setup(args, meta), _box(args, cands)
    t0 = time.perf_counter()
    rep = cover_radius(cands, box, setup, samples=args.samples, starts=args.starts, seed=args.seed)
    result = {"file": args.grid, "candidates": len(cands), "box": box.as_dict()}
    result.update(rep.as_dict())
    result["seconds"] = round(time.perf_counter() - t0, 3)
    d = rep.as_dict()
    print(f"{len(cands)} candidates, box {box.as_dict()}")
    print(f"cover radius {rep.radius_exact:.6f} (grid {rep.radius:.6f})")
    print(f"worst plant      {_fmt(d['worst_plant'])}")
    print(f"nearest candidate {_fmt(d['nearest_candidate'])} (index {rep.nearest_index})")
    print(f"  dynamics gap {rep.exact_gap:.6f}, voluntary gap {rep.voluntary:.6f}")
    print(f"{rep.evaluations} plants evaluated in {result['seconds']} s")
    _emit(result, args)
    return 0


def _design(args: argparse.Namespace) -> int:
    from fesapp.control.design import design_cover, smallest_uniform

    if args.samples < 1 or args.starts < 0:
        raise UsageError("--samples must be >= 1 and --starts >= 0")
    _check_numbers(args)
    _check_output(args)
    setup, box = _setup(args, {}), _box(args, None)
    t0 = time.perf_counter()
    try:
        res = design_cover(
            box, args.radius, setup, samples=args.samples, starts=args.starts, seed=args.seed
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    result = {"box": box.as_dict(), "design": res.as_dict()}
    result["design"]["seconds"] = round(time.perf_counter() - t0, 3)
    print(f"design: {len(res.candidates)} candidates, checked radius {res.check.radius_exact:.4f}")
    if not args.no_uniform:
        t0 = time.perf_counter()
        uni = smallest_uniform(box, args.radius, setup, samples=args.samples, seed=args.seed)
        result["uniform"] = {
            "counts": dict(zip(AXES, uni.counts, strict=True)),
            "count": uni.count,
            "equal_counts_per_axis": uni.equal_counts,
            "checked_radius": uni.check.radius_exact,
            "grids_checked": uni.evaluated,
            "seconds": round(time.perf_counter() - t0, 3),
        }
        print(
            f"uniform grid: {uni.count} candidates {uni.counts} "
            f"(equal counts: {uni.equal_counts}^dims), checked radius {uni.check.radius_exact:.4f}"
        )
    if args.out:
        Path(args.out).write_text(json.dumps([c.as_dict() for c in res.candidates], indent=1))
        print(f"wrote {args.out}")
    _emit(result, args)
    return 0


def _dwell(args: argparse.Namespace) -> int:
    from fesapp.control.bank import CandidateBank
    from fesapp.control.dwell import dwell_per_candidate

    _check_numbers(args)
    _check_output(args)
    cands, meta = _read(args.grid, args.max_candidates)
    Q = args.Q if args.Q is not None else meta.get("Q", 10.0)
    kernel = args.kernel if args.kernel is not None else meta.get("kernel", [2.0])
    N = args.N if args.N is not None else meta.get("N", PAPER_N)
    Ts = args.Ts if args.Ts is not None else meta.get("Ts", PAPER_TS)
    try:
        d = dwell_per_candidate(CandidateBank(tuple(cands)), N, Ts, Q, kernel)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    worst = int(d.argmax())
    result = {
        "dwell": int(d.max()),
        "slowest_candidate": cands[worst].as_dict(),
        "N": N,
        "Ts": Ts,
        "Q": Q,
        "kernel": list(kernel),
    }
    print(f"auto dwell {result['dwell']} (slowest candidate {_fmt(result['slowest_candidate'])})")
    _emit(result, args)
    sys.stdout.flush()
    return 0
