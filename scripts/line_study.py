"""Kilometres in one run: the line3km preset's statistics per tension section and overlap, and
the cost of one run against the line's length (docs/validation.md reads the results).

    python scripts/line_study.py line3km --speed 320 --device cpu --out docs/measurements/line3km_320_cpu.json
    python scripts/line_study.py length --device cpu --out docs/measurements/line_length_cpu.json
    python scripts/line_study.py figure --inputs docs/measurements/line3km_*_cpu.npz --out docs/figures/line3km.png

line3km: one run over the whole line (from the first span to the last: the analysis section
from 1.5 spans after the first support to 60 m before the last), the statistics of the whole,
of each section's plain part and of each overlap (`Run.zone_stats`), and the 20 Hz force with
its share on each section's contact wire every 0.1 m beside the JSON (.npz, for the figure).
length: en50318 lines of 0.5, 1 and 3 km (--km; 9, 18 and 55 spans of 55 m), one run each over
the whole line at 320 km/h, one after the other in this process: nodes, steps, engine seconds.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.analysis import lowpass  # noqa: E402
from oclwarp.io import atomic_savez, atomic_write_text  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def whole_line(c):
    return (1.5 * c.span_length(1), c.length_m - 60.0)


def cmd_line3km(a):
    m = load_model(a.model)
    c = m.catenary
    section = whole_line(c)
    t0 = time.perf_counter()
    r = simulate(m, [Scenario(a.speed / 3.6)], device=a.device, section_m=section)
    q = r.runs[0]
    out = {"model": a.model, "speed_kmh": a.speed, "device": r.device, "section_m": list(section),
           "length_m": c.length_m, "sections": [[s.first, s.last] for s in c.sections],
           "overlaps_m": [[c.support_x(i), c.support_x(j)] for i, j in c.overlaps], "stats": q.stats,
           "zones": list(q.zone_stats), "dt_s": r.dt_s, "steps": r.steps, "engine_s": r.engine_wall_s,
           "wall_s": time.perf_counter() - t0, "nodes": int(r.shapes[0].X.shape[0])}
    atomic_write_text(Path(a.out), json.dumps(out, indent=1, default=float))
    f20 = lowpass(q.contact_force_N, r.rate_hz, 20.0)
    keep = slice(None, None, max(1, int(round(0.1 / (a.speed / 3.6 / r.rate_hz)))))
    atomic_savez(Path(a.out).with_suffix(".npz"), x_m=q.x_m[keep], force_20Hz_N=f20[keep],
                 wire_force_N=q.wire_force_N[:, keep], support_x_m=np.asarray(c.line.support_x),
                 overlaps_m=np.asarray(out["overlaps_m"]), section_m=np.asarray(section))
    print(json.dumps({k: v for k, v in out.items() if k != "zones"}, default=float))
    for z in q.zone_stats:
        print(z["zone"], z["x_m"], {k: round(v, 2) for k, v in z["stats"].items()})


def cmd_length(a):
    rows = []
    simulate(load_model("en50318", 3), [Scenario(80.0)], device=a.device, duration_s=0.02)  # compile
    for km in a.km:
        spans = int(round(1000.0 * km / 55.0))
        m = load_model("en50318", spans)
        r = simulate(m, [Scenario(320 / 3.6)], device=a.device, section_m=whole_line(m.catenary))
        rows.append({"km": km, "spans": spans, "nodes": int(r.shapes[0].X.shape[0]), "steps": r.steps,
                     "engine_s": r.engine_wall_s, "s_per_step": r.engine_wall_s / r.steps,
                     "us_per_node_step": 1e6 * r.engine_wall_s / r.steps / r.shapes[0].X.shape[0],
                     "device": r.device})
        print(json.dumps(rows[-1]), flush=True)
        atomic_write_text(Path(a.out), json.dumps({"runs": rows}, indent=1))


def cmd_figure(a):
    """The figure of the line3km runs (their .npz files, --inputs): docs/figures/line3km.png."""
    from oclwarp.viz.plots import line_force_png

    runs = []
    for path in a.inputs:
        z = np.load(path)
        meta = json.loads(Path(path).with_suffix(".json").read_text())
        runs.append({"label": f"{meta['model']}, {meta['speed_kmh']:g} km/h ({meta['device']})",
                     **{k: z[k] for k in z.files}})
    print(line_force_png(runs, a.out))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=("line3km", "length", "figure"))
    ap.add_argument("--inputs", nargs="*", default=[], help="the line3km runs' .npz files (figure)")
    ap.add_argument("--speed", type=float, default=320.0, help="km/h (line3km)")
    ap.add_argument("--model", default="line3km", help="the line of the line3km part (a preset or a file)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--km", type=float, nargs="+", default=[0.5, 1.0, 3.0], help="the lines' lengths (length)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    {"line3km": cmd_line3km, "length": cmd_length, "figure": cmd_figure}[a.part](a)


if __name__ == "__main__":
    main()
