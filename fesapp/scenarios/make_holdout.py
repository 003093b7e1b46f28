"""A random hold-out set of scenarios (never tuned on).

python -m fesapp.scenarios.make_holdout DIR SEED COUNT [--v1]

A drift moves the patient linearly from its first plant towards a second one over 8-15 trials:
of k alone, of the dynamics alone (zeta, omega, T; k constant), or of both, each with or without
noise. The variant is drawn from a second generator (seeded from SEED and the case number), so
every other case of a seed is the same as before the variants existed; `--v1` makes every
drift one of both (the sets hold-out A and B of docs/validation.md were written that way).
"""

import json
import random
import sys
from pathlib import Path

if __name__ != "__main__":  # a command that writes files, not a module to import
    raise ImportError(f"run it: python -m {__name__} ...")

args = [a for a in sys.argv[1:] if a != "--v1"]
V1 = "--v1" in sys.argv[1:]
out = Path(args[0])
SEED = int(args[1])
rng = random.Random(SEED)
GRID = {
    "zeta": [0.4, 0.7, 1.0, 1.3, 1.6],
    "omega": [2, 5, 8, 11],
    "k": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8],
    "T": [220, 260, 300, 340, 380],
}


def rp():
    return dict(
        zeta=round(rng.uniform(0.45, 1.6), 3),
        omega=round(rng.uniform(2.5, 11.5), 2),
        k=round(rng.uniform(0.1, 0.8), 3),
        T=rng.randint(210, 390),
    )


for n in range(int(args[2])):
    trials = rng.choice([30, 40, 60])
    kind = rng.choice(["const", "step", "step", "two", "drift"])
    ph = [dict(from_trial=1, **rp())]
    if kind == "step":
        ph.append(dict(from_trial=rng.randint(4, trials - 16), **rp()))
    elif kind == "two":
        a = rng.randint(4, trials // 2 - 3)
        b = rng.randint(min(a + 4, trials - 16), trials - 16)  # 30 trials: a may be late
        ph += [dict(from_trial=a, **rp()), dict(from_trial=b, **rp())]
    elif kind == "drift":
        end = rp()
        variant = "both" if V1 else random.Random(SEED * 1000 + n).choice(["k", "dyn", "both"])
        if variant == "k":  # the effort fades, the arm's mechanics stay
            end.update({a: ph[0][a] for a in ("zeta", "omega", "T")})
        elif variant == "dyn":  # the mechanics and the timing change, the effort stays
            end["k"] = ph[0]["k"]
        s0 = rng.randint(3, 10)
        L = rng.randint(8, 15)
        for i in range(1, L + 1):
            f = i / L
            p0 = ph[0]
            ph.append(
                dict(
                    from_trial=s0 + i,
                    zeta=round(p0["zeta"] + f * (end["zeta"] - p0["zeta"]), 4),
                    omega=round(p0["omega"] + f * (end["omega"] - p0["omega"]), 4),
                    k=round(p0["k"] + f * (end["k"] - p0["k"]), 4),
                    T=int(p0["T"] + f * (end["T"] - p0["T"])),
                )
            )
        trials = max(trials, s0 + L + 16)
    d = {
        "name": f"h{n:02d}_{kind}" + ("" if kind != "drift" or V1 else f"_{variant}"),
        "N": 400,
        "Ts": 0.01,
        "kernel": [2.0],
        "Q": 10.0,
        "trials": trials,
        "grid": GRID,
        "patient": ph,
    }
    std = rng.choice([0, 0, 0.01, 0.03, 0.05])
    if std:
        d["noise"] = {"std": std, "seed": rng.randint(0, 999)}
    (out / f"{d['name']}.json").write_text(json.dumps(d, indent=1))
