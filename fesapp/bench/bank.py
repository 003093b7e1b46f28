"""Cover radius check (`fesapp bank check`) on the paper's 800-candidate grid."""

from __future__ import annotations

import argparse
import json
import statistics
from importlib import resources

import numpy as np

from fesapp.bench import time_calls


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=int, default=4096, help="box samples (default 4096)")
    parser.add_argument("--starts", type=int, default=8, help="local searches (default 8)")
    parser.add_argument("--repeat", type=int, default=3, help="timed repeats (default 3)")


def run(args: argparse.Namespace) -> dict:
    from fesapp.control.bank import candidates_from_json
    from fesapp.control.candidate_gap import MetricSetup, features
    from fesapp.control.cover import Box, CandidateIndex, cover_radius, nearest, params_of

    scenario = json.loads(resources.files("fesapp.scenarios").joinpath("paper.json").read_text())
    cands = candidates_from_json(scenario)
    setup = MetricSetup(N=scenario["N"], Ts=scenario["Ts"])
    box = Box.hull(cands)
    reports = []

    def check() -> None:
        index = CandidateIndex(params_of(cands), setup)
        reports.append(
            cover_radius(cands, box, setup, samples=args.samples, starts=args.starts, index=index)
        )

    check_times = time_calls(check, repeat=args.repeat, warmup=0)
    # The sample stage with and without the coarse-grid pruning (the baseline: all candidates on
    # the full frequency grid), on the same sample.
    index = CandidateIndex(params_of(cands), setup)
    pf = features(box.sample(args.samples, 0), setup)
    out = {}

    def pruned() -> None:
        out["pruned"] = nearest(pf, index, prune=True)[0]

    def full() -> None:
        out["full"] = nearest(pf, index, prune=False)[0]

    t_pruned = time_calls(pruned, repeat=args.repeat)
    t_full = time_calls(full, repeat=args.repeat)
    rep = reports[-1]
    return {
        "grid": "paper (800 candidates, 160 dynamics)",
        "box": box.as_dict(),
        "samples": len(pf.params),
        "starts": args.starts,
        "cover_radius": rep.radius_exact,
        "worst_plant": list(rep.worst_plant),
        "nearest_candidate": rep.nearest.as_dict(),
        "check_seconds_median": statistics.median(check_times),
        "check_seconds": check_times,
        "plants_evaluated": rep.evaluations,
        "sample_stage_seconds_median": {
            "pruned": statistics.median(t_pruned),
            "baseline_full_grid": statistics.median(t_full),
            "speedup": statistics.median(t_full) / statistics.median(t_pruned),
        },
        "pruned_vs_full_max_abs_diff": float(np.max(np.abs(out["pruned"] - out["full"]))),
    }
