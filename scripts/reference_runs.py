"""Warp engine (CPU) against the implicit Newmark reference, same model and run, side by side.

    python scripts/reference_runs.py --model en50318 --speeds 250 320 --out docs/measurements/reference_en50318.json

For each speed: both solvers' statistics, the correlation of their 20 Hz traces, each wall time
and their ratio, measured one after the other in this one process. A train:

    python scripts/reference_runs.py --model en50318 --spans 3 --element-m 1.0 --speeds 300 \
        --pantographs 2 --spacing 20 --section 55 110 --out docs/measurements/reference_train.json

gives a row per pantograph (`pantograph`: 1 the leading one).
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option, add_element_option, add_model_options, model_of  # noqa: E402
from oclwarp.analysis import lowpass  # noqa: E402
from oclwarp.reference import simulate_reference  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    add_model_options(ap, defects=False, default="en50318")
    ap.add_argument("--speeds", type=float, nargs="+", default=[250.0, 320.0])
    ap.add_argument("--dt-ref", type=float, default=2.5e-4)
    add_device_option(ap, "cpu")
    add_element_option(ap)
    ap.add_argument("--pantographs", type=int, default=1)
    ap.add_argument("--spacing", type=float, default=200.0, help="m between neighbouring pantographs")
    ap.add_argument("--section", type=float, nargs=2, default=None, metavar=("X0_M", "X1_M"))
    ap.add_argument("--out", default="reference.json")
    a = ap.parse_args()
    m = model_of(a).with_train(a.pantographs, a.spacing)
    section = None if a.section is None else tuple(a.section)
    prep = Preparation(m)
    shape = prep.healthy
    simulate(m, [Scenario(80.0)], device=a.device, preparation=prep, duration_s=0.01)  # compile
    rows = []
    for v in a.speeds:
        sc = Scenario(v / 3.6)
        t = time.perf_counter()
        e = simulate(m, [sc], device=a.device, preparation=prep, section_m=section)
        te = time.perf_counter() - t
        t = time.perf_counter()
        r = simulate_reference(m, sc, dt_s=a.dt_ref, shape=shape, section_m=section)
        tr = time.perf_counter() - t
        for q, (pe, pr) in enumerate(zip(e.runs[0].pantographs, r.pantographs), start=1):
            fe, fr = lowpass(pe.contact_force_N, 1000.0), lowpass(pr.contact_force_N, 1000.0)
            sel = (pe.x_m >= e.section_m[0]) & (pe.x_m <= e.section_m[1])
            row = {"model": a.model, "speed_kmh": v, "element_m": m.catenary.max_element_length_m,
                   "pantograph": q, "distance_m": pe.distance_m, "section_m": list(e.section_m),
                   "engine": pe.stats, "reference": pr.stats,
                   "rel_diff": {k: (pr.stats[k] - x) / x for k, x in pe.stats.items() if x},
                   "corr_20Hz_section": float(np.corrcoef(fe[sel], fr[sel])[0, 1]),
                   "engine_dt_s": e.dt_s, "engine_steps": e.steps, "engine_wall_s": te, "engine_device": e.device,
                   "reference_dt_s": r.dt_s, "reference_newton_iterations": r.newton_iterations,
                   "reference_wall_s": tr, "wall_ratio_reference_over_engine": tr / te}
            rows.append(row)
            print(json.dumps(row), flush=True)
    Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
