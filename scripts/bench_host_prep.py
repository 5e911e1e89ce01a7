"""Host preparation benchmark: TCUD shapes and static starts of a Monte Carlo study's samples.

    python scripts/bench_host_prep.py --samples 200 --workers 2 --out host_prep.json

Side by side in one run, on the same distinct defects (`study.sample_defects`, the study's
default dz distribution): the full Newton from the design geometry with a full static solve
(a `prepare.LineSolver` that knows no healthy line), and the study's preparation
(`prepare.Preparation.submit`: shapes as corrections of the healthy line, starts as corrections
of the healthy start). Reports shapes a second for
`--workers` processes, each path's time per sample, and the agreement of the two paths' shapes
and starts (max |dX|, mm) over every sample.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_model_options, add_speed_option, add_workers_option  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.pool import map_in_pool  # noqa: E402
from oclwarp.prepare import Contact, LineSolver, Preparation  # noqa: E402
from oclwarp.results import run_plan  # noqa: E402
from oclwarp.study import DzDistribution, sample_defects  # noqa: E402

CONTEXT = {}


def full_path(key):
    """Every line solved from its design: TCUD by full Newton, the static start from the shape."""
    solver, contact = CONTEXT["args"]
    t0 = time.perf_counter()
    p = solver.line(key, contact)
    if not p.ok:
        return None, None, p.error, time.perf_counter() - t0
    return p.shape.X, p.start.U, None, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    add_model_options(ap, defects=False, default="en50318")
    add_speed_option(ap, 320.0)
    ap.add_argument("--samples", type=int, default=200)
    add_workers_option(ap, 2)
    ap.add_argument("--dz-mm", default="uniform:-10:5")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    model = load_model(a.model)
    v = a.speed / 3.6
    keys = list(dict.fromkeys(sample_defects(model, a.samples, a.seed, DzDistribution.parse(a.dz_mm))))
    t = time.perf_counter()
    _, x0, _ = run_plan(model.catenary, v)
    contact = Contact.of(x0, model.pantograph.set_force_N(v), model.pantographs)
    prep = Preparation(model, workers=a.workers)
    prep.basis_start(contact)
    healthy = prep.healthy
    setup_s = time.perf_counter() - t
    rep = {"model": a.model, "speed_kmh": a.speed, "samples": len(keys), "workers": a.workers,
           "nodes": healthy.mesh.n_nodes, "element_m": model.catenary.max_element_length_m, "setup_s": setup_s}

    CONTEXT["args"] = (LineSolver(model, prep.mesh), contact)  # the fork pool inherits it
    t = time.perf_counter()
    full = map_in_pool(full_path, keys, a.workers)
    wall_full = time.perf_counter() - t

    t = time.perf_counter()
    prep.submit(0, keys, contact)
    near = prep.take(0)
    prep.close()
    wall_near = time.perf_counter() - t

    dX, dU, mismatch = 0.0, 0.0, 0
    for key, (X, U, err, _) in zip(keys, full):
        r = near[key]
        if (err is None) != (r.error is None):
            mismatch += 1
        elif err is None:
            dX = max(dX, float(np.abs(r.shape.X - X).max()))
            dU = max(dU, float(np.abs(r.start.U - U).max()))
    ok = sum(1 for f in full if f[2] is None)
    rep.update(
        feasible=ok, feasibility_mismatches=mismatch,
        full=dict(wall_s=wall_full, shapes_per_s=len(keys) / wall_full,
                  per_sample_s=float(np.mean([f[3] for f in full]))),
        corrected=dict(wall_s=wall_near, shapes_per_s=len(keys) / wall_near,
                       tcud_per_sample_s=float(np.mean([r.tcud_s for r in near.values()])),
                       static_per_sample_s=float(np.mean([r.static_s for r in near.values()]))),
        speedup=wall_full / wall_near, max_shape_diff_mm=dX * 1e3, max_start_diff_mm=dU * 1e3)
    print(json.dumps(rep, indent=1))
    if a.out:
        Path(a.out).write_text(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
