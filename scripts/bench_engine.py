"""Engine benchmark and reference statistics: single runs and a batch, on one device.

    python scripts/bench_engine.py --device cuda:0 --batch 256 --out bench.json
    python scripts/bench_engine.py --device cpu --batch 0 --out bench_cpu.json

Reports dt, steps, wall time (whole call and time stepping alone) and the contact-force
statistics of en50318 and seed18 at 250 and 320 km/h; with --batch N, one call of N scenarios
(defects across spans 5-6 and eight speeds). Kernels are compiled by a warm-up run first.
Saves the raw contact force of every single run beside the JSON (for CPU/CUDA comparison).
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def batch_scenarios(n):
    defects = [(s, d, dz) for s in (5, 6) for d in range(1, 10) for dz in (-0.004, 0.005, 0.010)]
    speeds = np.linspace(250, 320, 8) / 3.6
    out = []
    for k in range(n):
        s, d, dz = defects[k % len(defects)]
        out.append(Scenario(float(speeds[(k // len(defects)) % 8]), (Defect(s, d, dz),)))
    return out


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cuda:0")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--batch-precision", type=int, default=32)
    ap.add_argument("--models", nargs="+", default=["en50318", "seed18"])
    ap.add_argument("--speeds", nargs="+", type=float, default=[250.0, 320.0])
    ap.add_argument("--out", default="bench.json")
    a = ap.parse_args()
    rep = {"device": a.device, "single": [], "batch": None}
    t = time.perf_counter()
    for prec in (64, 32):  # compile the kernels of both precisions outside the timings
        simulate(load_model("en50318", 2), [Scenario(80.0)], device=a.device, precision=prec, duration_s=0.01)
    rep["warmup_s"] = time.perf_counter() - t
    raw = {}
    for name in a.models:
        m = load_model(name)
        prep = Preparation(m)
        for v in a.speeds:
            for prec in (64, 32):
                r = simulate(m, [Scenario(v / 3.6)], device=a.device, precision=prec, preparation=prep)
                q = r.runs[0]
                rep["single"].append({"model": name, "speed_kmh": v, "precision": prec, "dt_s": r.dt_s,
                                      "steps": r.steps, "wall_s": r.wall_s, "engine_wall_s": r.engine_wall_s,
                                      "set_force_N": q.set_force_N, "stats": q.stats})
                raw[f"{name}_{int(v)}_{prec}"] = q.contact_force_N
                print(json.dumps(rep["single"][-1]), flush=True)
    if a.batch:
        m = load_model("en50318")
        sc = batch_scenarios(a.batch)
        r = simulate(m, sc, device=a.device, precision=a.batch_precision)
        div = [b for b, q in enumerate(r.runs) if q.diverged_at_s is not None]
        rep["batch"] = {"model": "en50318", "instances": a.batch, "precision": a.batch_precision, "dt_s": r.dt_s,
                        "steps": r.steps, "wall_s": r.wall_s, "engine_wall_s": r.engine_wall_s,
                        "diverged": div,
                        "mean_N_range": [min(q.stats["mean_N"] for q in r.runs if q.stats),
                                         max(q.stats["mean_N"] for q in r.runs if q.stats)]}
        print(json.dumps(rep["batch"]), flush=True)
    Path(a.out).write_text(json.dumps(rep, indent=2))
    np.savez(Path(a.out).with_suffix(".npz"), **raw)


if __name__ == "__main__":
    main()
