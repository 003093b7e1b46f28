"""Control core: precompute, between-trial update, large banks, dense lifted baseline."""

from __future__ import annotations

import argparse
from typing import Any


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeat", type=int, default=25, help="timed updates per case (>= 20)")
    p.add_argument("--sizes", default="10000,100000", help="large random-grid bank sizes")
    p.add_argument("--quick", action="store_true", help="small sizes, for tests of the bench")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from fesapp.bench.control_core import run_control

    return run_control(args)
