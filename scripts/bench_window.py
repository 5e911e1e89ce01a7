"""One run against real time: the window kernel (several steps between cluster barriers) against
the owned fused kernel (two cluster barriers a step), side by side in one process.

    python scripts/bench_window.py --device cuda:0 --out DIR [--rounds 3] [--meshes 0.22 0.5]

en50318 at 320 km/h, one instance, float32 (the kernels' own options: fast math on CUDA), and
float64 at the default mesh. Each round runs every row once, in the same order, so that every
row sees the machine's state of the moment; the window kernel's rows name their steps a window
(`engine.WINDOW_STEPS`, set before the run: the kernel does not depend on it, its block does)
and their block (`--block`: the block of the largest steps for all, one compilation a mesh;
else each its own). Each row's contact force is compared with the fused kernel's run of its
round. Rows are appended to DIR/bench_window.json as they are measured.
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from oclwarp import engine  # noqa: E402
from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.io import atomic_write_text  # noqa: E402
from oclwarp.layouts import fused_layouts  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import EngineOptions, Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cuda:0")
    ap.add_argument("--meshes", type=float, nargs="+", default=[0.22, 0.5])
    ap.add_argument("--steps", type=int, nargs="+", default=[4, 8, 16])
    ap.add_argument("--parts", type=int, nargs="+", default=[16])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--own-block", action="store_true", help="each steps a window its own block")
    ap.add_argument("--float64", action="store_true", help="float64 rows too, at the first mesh")
    ap.add_argument("--out", default=".")
    a = ap.parse_args()
    wp.config.enable_cpu_blocks = True  # the window kernel's blocks on the CPU (a check of the script there)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    cases = []
    for element_m in a.meshes:
        m = load_model("en50318").with_element_length(element_m)
        prep = Preparation(m)
        mesh = prep.mesh
        fused16 = [lay for lay in fused_layouts(mesh, 1, a.device, turns=1) if lay.parts == 16]
        precisions = [32, 64] if a.float64 and element_m == a.meshes[0] else [32]
        for prec in precisions:
            for lay in fused16:
                cases.append((m, prep, prec, "fused", lay.block_dim, lay.parts, None))
            for parts in a.parts:
                big = engine.window_shares(mesh, parts, max(a.steps))["block_dim"]
                for k in a.steps:
                    bd = engine.window_shares(mesh, parts, k)["block_dim"] if a.own_block else big
                    cases.append((m, prep, prec, "window", bd, parts, k))
    for case in cases:  # compile every kernel before any timing
        m, prep, prec, kernel, bd, parts, k = case
        engine.WINDOW_STEPS = k or engine.WINDOW_STEPS
        simulate(m, [Scenario(80.0)], device=a.device, duration_s=0.01, precision=prec, preparation=prep,
                 engine=EngineOptions(kernel=kernel, block_dim=bd, parts=parts))
    for rnd in range(a.rounds):
        base = {}
        for m, prep, prec, kernel, bd, parts, k in cases:
            engine.WINDOW_STEPS = k or engine.WINDOW_STEPS
            r = simulate(m, [Scenario(320 / 3.6)], device=a.device, precision=prec, preparation=prep,
                         engine=EngineOptions(kernel=kernel, block_dim=bd, parts=parts))
            run = r.runs[0]
            key = (m.catenary.max_element_length_m, prec)
            base.setdefault(key, run.contact_force_N)
            row = dict(round=rnd, element_m=m.catenary.max_element_length_m, precision=prec, kernel=r.kernel,
                       window_steps=k, steps=r.steps, engine_s=r.engine_wall_s,
                       us_per_step=1e6 * r.engine_wall_s / r.steps, realtime_factor=run.t_s[-1] / r.engine_wall_s,
                       max_force_diff_N=float(np.abs(run.contact_force_N - base[key]).max()),
                       mean_N=run.stats["mean_N"], std_N=run.stats["std_N"], diverged=run.diverged_at_s is not None)
            rows.append(row)
            print(json.dumps(row), flush=True)
            atomic_write_text(out / "bench_window.json", json.dumps(dict(device=a.device, rows=rows), indent=1))


if __name__ == "__main__":
    main()
