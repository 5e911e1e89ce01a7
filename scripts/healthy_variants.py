"""Healthy runs under changed operating conditions: false-alarm material for the detector.

    python scripts/healthy_variants.py --out docs/measurements/healthy_variants_en50318_320.npz

en50318, no defect: uplift -6 % / +6 %, head mass 7.0 / 8.0 kg, 310 / 330 km/h. Each is analysed
against the nominal healthy run at 320 km/h (row 0 of the sweep file given with --reference).
"""
import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.analysis.detector import locate_defect  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reference", default="docs/measurements/sweep_en50318_320.npz")
    add_device_option(ap, None)
    ap.add_argument("--out", default="healthy_variants.npz")
    a = ap.parse_args()
    m = load_model("en50318")
    p = m.pantograph
    v = 320 / 3.6
    F0 = p.set_force_N(v)
    variants = {"set force -6 %": Scenario(v, (), 0.94 * F0), "set force +6 %": Scenario(v, (), 1.06 * F0),
                "head 7.0 kg": Scenario(v, (), None, dataclasses.replace(p, head_mass_kg=7.0)),
                "head 8.0 kg": Scenario(v, (), None, dataclasses.replace(p, head_mass_kg=8.0)),
                "310 km/h": Scenario(310 / 3.6), "330 km/h": Scenario(330 / 3.6)}
    r = simulate(m, list(variants.values()), device=a.device, section_m=(220.0, 330.0))
    z = np.load(a.reference)
    ref = (z["x_m"][0], z["contact_force_N"][0])
    rows = []
    for name, run in zip(variants, r.runs):
        d = locate_defect(run.x_m, run.contact_force_N, r.rate_hz, span_m=m.catenary.typical_span_m,
                          dropper_interval_m=m.catenary.dropper_interval_m, reference=ref)
        rows.append({"variant": name, "flagged": d.flagged, "location_m": d.location_m, "score": round(d.score, 2)})
    n = max(q.x_m.size for q in r.runs)
    pad = lambda a: np.pad(a, (0, n - a.size), constant_values=np.nan)  # noqa: E731
    np.savez(a.out, names=np.array(list(variants)), x_m=np.stack([pad(q.x_m) for q in r.runs]),
             contact_force_N=np.stack([pad(q.contact_force_N) for q in r.runs]))
    print(json.dumps({"false_alarms": sum(x["flagged"] for x in rows), "runs": rows}, indent=1))


if __name__ == "__main__":
    main()
