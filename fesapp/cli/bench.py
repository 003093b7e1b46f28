"""`fesapp bench NAME`: run a benchmark and print its figures as JSON."""

from __future__ import annotations

import argparse
import importlib
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    from fesapp.bench import BENCHMARKS

    parser = sub.add_parser("bench", help="benchmarks (JSON on stdout)")
    names = parser.add_subparsers(dest="benchmark", metavar="NAME", required=True)
    for name in BENCHMARKS:
        module = importlib.import_module(f"fesapp.bench.{name}")
        p = names.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        p.add_argument("--out", metavar="FILE", help="also write the JSON to FILE")
        module.add_arguments(p)
        p.set_defaults(func=_run, bench_module=module)


def _run(args: argparse.Namespace) -> int:
    result = args.bench_module.run(args)
    text = json.dumps(result, indent=2, sort_keys=False)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    sys.stdout.flush()
    return 0
