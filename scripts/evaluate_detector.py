"""Hit rate and false alarms of the defect detector on a sweep from scripts/defect_sweep.py.

    python scripts/evaluate_detector.py sweep.npz [--json]

Row 0 of the sweep is the healthy line. Each defect run is analysed twice: with the healthy run
as reference, and alone (span-periodic prediction). A hit: flagged and located within one dropper
interval (5.75 m) of the defective dropper. A false alarm: the healthy run flagged (without a
reference; with its own reference it would be trivially clean, so it is reported as such).
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_model_options  # noqa: E402
from oclwarp.analysis.detector import locate_defect  # noqa: E402
from oclwarp.model import load_model  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep")
    add_model_options(ap, defects=False, default="en50318")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    c = load_model(a.model).catenary
    z = np.load(a.sweep)
    x, F, rate = z["x_m"], z["contact_force_N"], float(z["rate_hz"])
    section = tuple(z["section_m"])
    # search the whole recorded line minus one span at each end (the defect need not lie in the
    # statistics section)
    rows = []
    for mode in ("reference", "alone"):
        ref = (x[0], F[0]) if mode == "reference" else None
        for b in range(len(F)):
            d = locate_defect(x[b], F[b], rate, span_m=c.typical_span_m, dropper_interval_m=c.dropper_interval_m,
                              reference=ref)
            true = float(z["dropper_x_m"][b])
            hit = bool(d.flagged and np.isfinite(true) and abs(d.location_m - true) <= c.dropper_interval_m)
            rows.append({"mode": mode, "dropper": int(z["dropper"][b]), "dz_mm": float(z["dz_mm"][b]),
                         "true_x_m": None if not np.isfinite(true) else true, "flagged": d.flagged,
                         "location_m": d.location_m, "score": round(d.score, 2), "hit": hit})
    summary = {}
    for mode in ("reference", "alone"):
        rs = [r for r in rows if r["mode"] == mode]
        defect = [r for r in rs if r["dropper"] > 0]
        healthy = [r for r in rs if r["dropper"] == 0]
        summary[mode] = {"defect_runs": len(defect), "hits": sum(r["hit"] for r in defect),
                         "flagged_elsewhere": sum(r["flagged"] and not r["hit"] for r in defect),
                         "healthy_runs": len(healthy), "false_alarms": sum(r["flagged"] for r in healthy),
                         "mean_offset_m": float(np.mean([r["location_m"] - r["true_x_m"] for r in defect if r["hit"]]))
                         if any(r["hit"] for r in defect) else None}
    out = {"sweep": a.sweep, "section_m": section, "summary": summary, "runs": rows}
    if a.json:
        print(json.dumps(out, indent=1))
    else:
        for r in rows:
            print(f"{r['mode']:9s} dropper {r['dropper']} dz {r['dz_mm']:+5.1f} mm  true {r['true_x_m']}  "
                  f"flagged {r['flagged']!s:5s} at {r['location_m']}  score {r['score']:6.2f}  hit {r['hit']}")
        print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
