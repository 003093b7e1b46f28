"""The figures of `fesapp bench control` (imported only when that benchmark runs: it pulls in
the whole control core, which `fesapp --help` and `fesapp simulate` startup should not pay)."""

from __future__ import annotations

import argparse
import os
import statistics
import time
import tracemalloc
from typing import Any

import numpy as np
from scipy.linalg import cho_factor, solve_triangular

from fesapp.bench import time_calls
from fesapp.control.bank import CandidateBank
from fesapp.control.engine import EmmilcEngine
from fesapp.control.noilc import riccati_gains_many
from fesapp.control.plant import CandidateParams, candidate_plant, lifted
from fesapp.control.reference import minimum_jerk
from fesapp.control.residuals import ResidualBank
from fesapp.control.scenario import run_trial
from fesapp.scenarios import builtin


def _ms(seconds: list[float]) -> dict[str, float]:
    return {
        "median_ms": 1e3 * statistics.median(seconds),
        "min_ms": 1e3 * min(seconds),
        "max_ms": 1e3 * max(seconds),
        "n": len(seconds),
    }


def random_grid(size: int, rng: np.random.Generator) -> dict[str, list[float]]:
    """A product grid of about `size` candidates with random values inside the paper's box;
    T gets the most points, as a finer duration axis is what a larger bank mostly buys."""
    shapes = {10_000: (10, 10, 10, 10), 100_000: (10, 10, 20, 50)}
    nz, nw, nk, nT = shapes.get(size, (5, 4, 5, max(1, size // 100)))
    return {
        "zeta": sorted(rng.uniform(0.4, 1.6, nz).round(6).tolist()),
        "omega": sorted(rng.uniform(2.0, 11.0, nw).round(6).tolist()),
        "k": sorted(rng.uniform(0.1, 0.8, nk).round(6).tolist()),
        "T": sorted(rng.choice(np.arange(150, 400), nT, replace=False).tolist()),
    }


def _trial_data(scenario, bank) -> list[tuple[np.ndarray, np.ndarray]]:
    """Realistic (u, y) pairs: a short paper-mode run against the simulated patient."""
    engine = EmmilcEngine(bank, scenario.config)
    patient = scenario.simulated_patient()
    data = []
    for k in range(1, 4):
        u, y = run_trial(patient, engine, k)
        engine.update(u, y)
        data.append((u, y))
    return data


def _update_case(bank: CandidateBank, scenario, repeat: int, data) -> dict[str, Any]:
    c = scenario.config
    tracemalloc.start()
    t0 = time.perf_counter()
    rb = ResidualBank(bank, c.N, c.Ts, np.array(c.kernel))
    precompute = time.perf_counter() - t0
    engine = EmmilcEngine(bank, c, residual_bank=rb)
    engine.update(*data[0])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    i = iter(range(10**9))

    def one() -> None:
        engine.update(*data[1 + next(i) % (len(data) - 1)])

    times = time_calls(one, repeat, warmup=2)
    return {
        "candidates": len(bank),
        "distinct_dynamics": len(bank.dynamics),
        "precompute_s": precompute,
        "update": _ms(times),
        "peak_memory_MB": peak / 2**20,
    }


def dense_baseline(
    bank: CandidateBank, scenario, u: np.ndarray, y: np.ndarray, repeat: int
) -> dict[str, Any]:
    """The lifted definition per candidate with a Cholesky factor of I + G G^T per dynamics."""
    c = scenario.config
    N = c.N
    t0 = time.perf_counter()
    factors, Gs = [], []
    for dyn in bank.dynamics:
        G = lifted(candidate_plant(*dyn, c.Ts), N)
        factors.append(cho_factor(np.eye(N) + G @ G.T, lower=True)[0])
        Gs.append(G)
    factor_s = time.perf_counter() - t0
    refs = {T: minimum_jerk(np.array(c.kernel), T, N).ravel() for T in bank.durations}

    def residuals() -> np.ndarray:
        out = np.empty(len(bank))
        for i, cand in enumerate(bank.candidates):
            d = bank.dyn_index[i]
            e = y.ravel() - Gs[d] @ (u.ravel() + cand.k * refs[cand.T])
            w = solve_triangular(factors[d], e, lower=True)
            out[i] = np.sqrt(w @ w)
        return out

    times = time_calls(residuals, max(3, repeat // 5), warmup=1)
    return {"factorisation_s": factor_s, "residuals": _ms(times), "_values": residuals()}


def run_control(args: argparse.Namespace) -> dict[str, Any]:
    scenario = builtin("paper")
    repeat = max(args.repeat, 20) if not args.quick else 3
    paper = scenario.bank()
    c = scenario.config
    data = _trial_data(scenario, paper)
    # precompute: Kalman filters of every dynamics, and every controller's Riccati gains
    t_filters = time_calls(
        lambda: ResidualBank(paper, c.N, c.Ts, np.array(c.kernel)), 1 if args.quick else 5, warmup=0
    )
    plants = [candidate_plant(*d, c.Ts) for d in paper.dynamics]
    t_riccati = time_calls(lambda: riccati_gains_many(plants, c.N, c.paper.Q), 3, warmup=0)
    rb = ResidualBank(paper, c.N, c.Ts, np.array(c.kernel))
    engine = EmmilcEngine(paper, c, residual_bank=rb)
    engine.update(*data[0])
    k = iter(range(10**9))
    upd = time_calls(lambda: engine.update(*data[1 + next(k) % 2]), repeat, warmup=2)
    res = time_calls(lambda: rb.increments(*data[1]), repeat, warmup=2)
    base = dense_baseline(paper, scenario, *data[1], 1 if args.quick else repeat)
    agree = float(np.max(np.abs(base.pop("_values") / rb.increments(*data[1]) - 1)))
    out: dict[str, Any] = {
        "machine_note": "wall clock, one process; medians over repeats",
        "paper_bank": {
            "candidates": len(paper),
            "distinct_dynamics": len(paper.dynamics),
            "N": c.N,
            "precompute_filters_s": statistics.median(t_filters),
            "precompute_all_riccati_gains_s": statistics.median(t_riccati),
            "update": _ms(upd),
            "residuals_only": _ms(res),
        },
        "dense_lifted_baseline": base,
        "ratio_baseline_residuals_over_bank_residuals": base["residuals"]["median_ms"]
        / _ms(res)["median_ms"],
        "ratio_baseline_residuals_over_full_update": base["residuals"]["median_ms"]
        / _ms(upd)["median_ms"],
        "baseline_max_relative_disagreement": agree,
        "large_banks": [],
    }
    rng = np.random.default_rng(2026)
    sizes = [200, 500] if args.quick else [int(s) for s in args.sizes.split(",") if s]
    for size in sizes:
        bank = CandidateBank.from_grid(random_grid(size, rng))
        out["large_banks"].append(
            {"kind": "random product grid", **_update_case(bank, scenario, repeat, data)}
        )
    if not args.quick:
        # No shared structure at all: every candidate has its own dynamics.
        cands = tuple(
            CandidateParams(
                float(rng.uniform(0.4, 1.6)),
                float(rng.uniform(2, 11)),
                float(rng.uniform(0.1, 0.8)),
                int(rng.integers(150, 400)),
            )
            for _ in range(10_000)
        )
        out["large_banks"].append(
            {
                "kind": "10,000 unstructured random candidates",
                **_update_case(CandidateBank(cands), scenario, 20, data),
            }
        )
    out["clinical_update"] = clinical_update(scenario, 8 if args.quick else 40)
    out["multi_joint_update"] = multi_joint_update(6 if args.quick else 20)
    return out


UPDATE_TARGET_MS = 100.0  # issue 25: the between-trial update of 3 joints


def _p95(seconds: list[float]) -> float:
    return 1e3 * float(np.percentile(seconds, 95))


def multi_joint_update(trials: int) -> dict[str, Any]:
    """The between-trial update of the multi-joint controller (one engine per joint plus the
    decoupling) on the built-in reach3 scenario with its first 1, 2 and 3 joints, per trial,
    in both modes: the 1-joint figure is the single-joint engine (no coupling with one joint),
    measured in the same run, so the ratio says how the update grows with the joints.

    The joints' updates run one after the other (MultiJointEngine's default); with more than
    one joint the same run also times them on threads (`threaded_*`, one per joint up to the
    cores), the two engines trial by trial in turn so that a change of the machine's load hits
    both. `cpu_median_ms` is the process's CPU time (all threads): on a shared machine the
    wall clock also counts the time other processes had the cores."""
    from fesapp.control.config import CLINICAL_MODE, PAPER_MODE, with_options
    from fesapp.control.multijoint.engine import MultiJointEngine
    from fesapp.control.multijoint.scenario import load_multi_scenario, run_multi_trial
    from fesapp.scenarios import builtin_data

    data = builtin_data("reach3")
    load_start = os.getloadavg()[0]
    out: dict[str, Any] = {"scenario": "reach3", "trials": trials, "cores": os.cpu_count()}
    for mode, opts in (("clinical", CLINICAL_MODE), ("paper", PAPER_MODE)):
        rows = {}
        for o in (1, 2, 3):
            coupling = data["coupling"] if o > 1 else 0.0
            ms = load_multi_scenario({**data, "joints": data["joints"][:o], "coupling": coupling})
            banks = ms.banks()
            configs = [with_options(j.scenario.config, **opts) for j in ms.joints]
            runs = [(1, "")] + ([(None, "threaded_")] if o > 1 else [])
            engines = [
                MultiJointEngine(list(zip(banks, configs, strict=True)), ms.coupling_model, w)
                for w, _ in runs
            ]
            arms = [ms.arm() for _ in runs]
            wall: list[list[float]] = [[] for _ in runs]
            cpu: list[list[float]] = [[] for _ in runs]
            for k in range(1, trials + 1):
                for i, (engine, arm) in enumerate(zip(engines, arms, strict=True)):
                    u, y, _ = run_multi_trial(arm, engine, k)
                    t0, c0 = time.perf_counter(), time.process_time()
                    engine.update(u, y)
                    wall[i].append(time.perf_counter() - t0)
                    cpu[i].append(time.process_time() - c0)
            row: dict[str, Any] = {"candidates": sum(len(b) for b in banks)}
            if o > 1:
                row["threaded_workers"] = engines[1].workers
            for (_, prefix), w, c in zip(runs, wall, cpu, strict=True):
                row[f"{prefix}median_ms"] = 1e3 * statistics.median(w)
                row[f"{prefix}p95_ms"] = _p95(w)
                row[f"{prefix}max_ms"] = 1e3 * max(w)
                row[f"{prefix}cpu_median_ms"] = 1e3 * statistics.median(c)
            rows[f"{o}_joints"] = row
        one = rows["1_joints"]
        for o in (2, 3):
            r = rows[f"{o}_joints"]
            r["ratio_median_to_1_joint"] = r["median_ms"] / one["median_ms"]
            r["ratio_p95_to_1_joint"] = r["p95_ms"] / one["p95_ms"]
            r["ratio_cpu_median_to_1_joint"] = r["cpu_median_ms"] / one["cpu_median_ms"]
            r["ratio_threaded_median_to_1_joint"] = r["threaded_median_ms"] / one["median_ms"]
        out[mode] = rows
    # issue 25's target: the 3-joint update (one after the other, the default) in at most
    # UPDATE_TARGET_MS of wall clock, in every mode; CPU time alongside (a loaded machine's
    # wall clock also counts the time other processes had the cores)
    three = {m: out[m]["3_joints"] for m in ("clinical", "paper")}
    out["target_3_joints"] = {
        "max_ms": UPDATE_TARGET_MS,
        **{f"{m}_median_ms": r["median_ms"] for m, r in three.items()},
        **{f"{m}_cpu_median_ms": r["cpu_median_ms"] for m, r in three.items()},
        "load_1min_start_end": [load_start, os.getloadavg()[0]],
        "met": all(r["median_ms"] <= UPDATE_TARGET_MS for r in three.values()),
    }
    return out


def clinical_update(scenario, trials: int) -> dict[str, Any]:
    """Between-trial cost of the clinical mode (bank + local fit + change test) on the paper
    scenario, per trial: it runs between trials, never in the 10 ms loop."""
    from fesapp.control.config import CLINICAL_MODE, with_options

    engine = EmmilcEngine(scenario.bank(), with_options(scenario.config, **CLINICAL_MODE))
    patient = scenario.simulated_patient()
    times = []
    for k in range(1, trials + 1):
        u, y = run_trial(patient, engine, k)
        t0 = time.perf_counter()
        engine.update(u, y)
        times.append(time.perf_counter() - t0)
    return {"trials": trials, **_ms(times)}
