"""Run a defect sweep through the batch engine and save the contact-force traces.

    python scripts/defect_sweep.py --model en50318 --speed 320 --span 5 --dz-mm -5 -10 --out sweep.npz

One batch: the healthy line plus every dropper 1-9 of one span at each dz. Designs that TCUD
finds infeasible (a dropper that would have to push) are listed and left out. The .npz holds
t_s, x_m (B, T), contact_force_N (B, T), dropper, dz_mm, dropper_x_m per row (row 0 healthy).
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option, add_model_options, add_precision_option, add_speed_option  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    add_model_options(ap, defects=False, default="en50318")
    add_speed_option(ap, 320.0)
    ap.add_argument("--span", type=int, default=5)
    ap.add_argument("--dz-mm", type=float, nargs="+", default=[-5.0, -10.0])
    add_device_option(ap, None)
    add_precision_option(ap, 64)
    ap.add_argument("--out", default="sweep.npz")
    a = ap.parse_args()
    m = load_model(a.model, a.spans)
    prep = Preparation(m)
    cases = [(d, dz) for dz in a.dz_mm for d in range(1, 10)]
    lines = prep.lines([()] + [(Defect(a.span, d, dz * 1e-3),) for d, dz in cases])
    rows = [(0, 0.0)] + [case for case, p in zip(cases, lines[1:]) if p.ok]
    infeasible = [{"dropper": d, "dz_mm": dz, "why": p.error} for (d, dz), p in zip(cases, lines[1:]) if not p.ok]
    sc = [Scenario(a.speed / 3.6, () if d == 0 else (Defect(a.span, d, dz * 1e-3),)) for d, dz in rows]
    t = time.perf_counter()
    r = simulate(m, sc, device=a.device, precision=a.precision, preparation=prep)
    wall = time.perf_counter() - t
    c = m.catenary
    np.savez(a.out, t_s=r.runs[0].t_s, x_m=np.stack([q.x_m for q in r.runs]),
             contact_force_N=np.stack([q.contact_force_N for q in r.runs]),
             dropper=np.array([d for d, _ in rows]), dz_mm=np.array([dz for _, dz in rows]),
             dropper_x_m=np.array([c.dropper_x(a.span, d) if d else np.nan for d, _ in rows]),
             speed_kmh=a.speed, section_m=np.array(r.section_m), rate_hz=r.rate_hz)
    print(json.dumps({"rows": len(rows), "infeasible": infeasible, "wall_s": wall, "device": r.device,
                      "diverged": [b for b, q in enumerate(r.runs) if q.diverged_at_s is not None]}, indent=1))


if __name__ == "__main__":
    main()
