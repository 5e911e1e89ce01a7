"""One run against real time: the three-launch step against the fused sample kernel's layouts.

    python scripts/bench_single_run.py --device cuda:0 --out docs/measurements/single_run.json

en50318 at 320 km/h, one instance (or --batches), float32 and float64. Layouts of the fused
kernel (kernels/fused.py): one block striding over elements and nodes; `parts` blocks of one
thread-block cluster; owned (a thread per element and node, its constants in registers) where
parts x block_dim covers them. Every
configuration runs in this one process on the same device, so the ratios compare like with
like; each one's contact force is checked against the three-launch run of its precision.
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import EngineOptions, Scenario, simulate  # noqa: E402

LAYOUTS = [  # (block_dim, parts); None: the three-launch step; (): the engine's default
    None, (), (1024, 1), (256, 8), (640, 4), (160, 16), (256, 16),
]


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cuda:0")
    ap.add_argument("--batches", type=int, nargs="+", default=[1])
    ap.add_argument("--precisions", type=int, nargs="+", default=[32, 64])
    ap.add_argument("--out", default="single_run.json")
    a = ap.parse_args()
    m = load_model("en50318")
    rep = {"device": a.device, "name": wp.get_device(a.device).name, "rows": []}
    prep = Preparation(m)

    def kw(layout):
        if layout is None:
            return {"engine": EngineOptions(kernel="steps")}
        if layout == ():
            return {}
        return {"engine": EngineOptions(kernel="fused", **dict(zip(("block_dim", "parts"), layout)))}

    for prec in a.precisions:  # compile every variant before timing
        for layout in LAYOUTS:
            try:
                simulate(m, [Scenario(80.0)], device=a.device, duration_s=0.01, preparation=prep, precision=prec,
                         **kw(layout))
            except Exception as exc:
                print(json.dumps({"compile": layout, "precision": prec, "error": str(exc)[:300]}), flush=True)
    for B in a.batches:
        for prec in a.precisions:
            sc = [Scenario(320 / 3.6)] * B
            base = None
            for layout in LAYOUTS:
                try:
                    r = simulate(m, sc, device=a.device, precision=prec, preparation=prep, **kw(layout))
                except Exception as exc:  # a layout this device cannot launch: say so, go on
                    print(json.dumps({"B": B, "precision": prec, "layout": layout, "error": str(exc)}), flush=True)
                    continue
                f = r.runs[0].contact_force_N
                base = f if base is None else base
                row = {"B": B, "precision": prec, "kernel": r.kernel, "steps": r.steps,
                       "engine_wall_s": r.engine_wall_s, "wall_s": r.wall_s,
                       "us_per_step": 1e6 * r.engine_wall_s / r.steps,
                       "realtime_factor": r.runs[0].t_s[-1] / r.engine_wall_s,
                       "runs_per_hour_engine": 3600 * B / r.engine_wall_s,
                       "max_force_diff_N": float(np.abs(f - base).max()), "std_N": r.runs[0].stats["std_N"]}
                rep["rows"].append(row)
                print(json.dumps(row), flush=True)
    Path(a.out).write_text(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
