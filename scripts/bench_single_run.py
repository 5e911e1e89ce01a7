"""One run against real time: the three-launch step against the fused sample kernel.

    python scripts/bench_single_run.py --device cuda:0 --out docs/measurements/single_run.json

en50318 at 320 km/h, one instance (B = 1, or --batches), float32 and float64; the fused kernel
at several block sizes (threads per instance). Every configuration runs in this one process on
the same device, so the ratios compare like with like; the contact forces of each are checked
against the three-launch run of the same precision.
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from oclwarp.model import load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--block-dims", type=int, nargs="+", default=[128, 256, 512, 1024])
    ap.add_argument("--batches", type=int, nargs="+", default=[1])
    ap.add_argument("--precisions", type=int, nargs="+", default=[32, 64])
    ap.add_argument("--out", default="single_run.json")
    a = ap.parse_args()
    m = load_model("en50318")
    rep = {"device": a.device, "name": wp.get_device(a.device).name, "rows": []}
    shapes = {}
    for prec in a.precisions:  # compile every variant before timing
        simulate(m, [Scenario(80.0)], device=a.device, duration_s=0.01, shapes=shapes, precision=prec, fused=False)
        for bd in a.block_dims:
            simulate(m, [Scenario(80.0)], device=a.device, duration_s=0.01, shapes=shapes, precision=prec,
                     block_dim=bd)
    for B in a.batches:
        for prec in a.precisions:
            sc = [Scenario(320 / 3.6)] * B
            base = None
            for bd in [None] + a.block_dims:
                r = simulate(m, sc, device=a.device, precision=prec, shapes=shapes, fused=bd is not None,
                             block_dim=bd)
                f = r.runs[0].contact_force_N
                base = f if base is None else base
                simulated = r.runs[0].t_s[-1]
                row = {"B": B, "precision": prec, "kernel": "three launches a step" if bd is None else "fused",
                       "block_dim": bd, "steps": r.steps, "engine_wall_s": r.engine_wall_s, "wall_s": r.wall_s,
                       "us_per_step": 1e6 * r.engine_wall_s / r.steps,
                       "realtime_factor": simulated / r.engine_wall_s,
                       "runs_per_hour_engine": 3600 * B / r.engine_wall_s,
                       "max_force_diff_N": float(np.abs(f - base).max()), "std_N": r.runs[0].stats["std_N"]}
                rep["rows"].append(row)
                print(json.dumps(row), flush=True)
    Path(a.out).write_text(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
