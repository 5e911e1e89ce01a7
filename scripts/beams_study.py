"""The wires as beams and the stitched catenary, measured (docs/validation.md reads the result).

    python scripts/beams_study.py --device cpu --parts elasticity stats cost --out docs/measurements/beams_cpu.json
    python scripts/beams_study.py --device cuda:0 --out docs/measurements/beams_gpu.json

Parts (default all; each adds its key to the output, which is rewritten after each part):
- elasticity: span 5 of en50318 under 100 N with bending and without, against the benchmark's
  values; the uniformity (max - min)/(max + min) along span 5 of en50318 and of stitched.
- stats: the contact-force statistics of en50318 and seed18 at 250 and 320 km/h with bending
  (195 and 131.7 N m^2) and without (pure cables), and of stitched.
- paper: the paper study's baseline (seed18, span 10, 320 km/h, d = -10, -5, +5, +10 mm at
  droppers 1 and 9), the change of the 20 Hz local peak within one dropper interval of the
  defective dropper against the healthy line's, with bending and without.
- cost: the engine's seconds per step with bending and without on 3 spans, alternating, three
  times each, in this process.
- band: what the bending does to the band identify compares (6-span en50318, default mesh, 320
  km/h, the section 110-220 m): the change from pure cables at 0.5, 1 and 1.5 times the
  benchmark's EI, rms; how far it is from proportional to EI and how alike its shapes are (why
  a cable identifier cannot take the bending as one nuisance column).
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.analysis import filtered_at_stats_rate  # noqa: E402
from oclwarp.io import atomic_write_text  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402
from oclwarp.statics import BENCHMARK_ELASTICITY_MM_PER_N, elasticity  # noqa: E402
from oclwarp.study.metrics import peak_near  # noqa: E402
from oclwarp.tcud import solve_shape  # noqa: E402

EI = (195.0, 131.7)  # contact wire, messenger (N m^2)
PAPER_SPAN, PAPER_DZ_MM, PAPER_DROPPERS = 10, (-10.0, -5.0, 5.0, 10.0), (1, 9)


def variants(name):
    m = load_model(name)
    if name == "stitched":
        return {"bending": m}
    return {"bending": m.with_bending(*EI), "cables": m.with_bending(0.0, 0.0)}


def part_elasticity(a):
    out = {}
    for label, m in variants("en50318").items():
        pts = elasticity(solve_shape(m), 5)
        out[label] = [{"point": f"{p.kind} {p.index}", "x_m": p.x_m, "mm_per_N": p.elasticity_mm_per_N,
                       "benchmark_mm_per_N": b, "error": p.elasticity_mm_per_N / b - 1}
                      for p, b in zip(pts, BENCHMARK_ELASTICITY_MM_PER_N)]
    for name in ("en50318", "stitched"):
        v = np.array([p.elasticity_mm_per_N for p in elasticity(solve_shape(load_model(name)), 5)])
        out[f"uniformity_{name}"] = {"max_mm_per_N": v.max(), "min_mm_per_N": v.min(),
                                     "uniformity": (v.max() - v.min()) / (v.max() + v.min())}
    return out


def part_stats(a):
    rows = []
    for name in a.models:
        for label, m in variants(name).items():
            r = simulate(m, [Scenario(v / 3.6) for v in a.speeds], device=a.device)
            for v, q in zip(a.speeds, r.runs):
                rows.append({"model": name, "wires": label, "speed_kmh": v, "set_force_N": q.set_force_N,
                             "stats": q.stats, "section_m": list(r.section_m), "dt_s": r.dt_s, "steps": r.steps,
                             "engine_s": r.engine_wall_s, "device": r.device})
                print(json.dumps(rows[-1]), flush=True)
    return rows


def part_paper(a):
    out = {}
    cases = [()] + [(Defect(PAPER_SPAN, d, dz * 1e-3),) for d in PAPER_DROPPERS for dz in PAPER_DZ_MM]
    for label, m in variants("seed18").items():
        c = m.catenary
        r = simulate(m, [Scenario(320 / 3.6, key) for key in cases], device=a.device)
        filt = [filtered_at_stats_rate(q.t_s, q.x_m, q.contact_force_N, r.rate_hz, cutoff_hz=20.0) for q in r.runs]
        rows = []
        for key, (_, xs, fs) in zip(cases[1:], filt[1:]):
            d = key[0]
            xd = c.dropper_x(d.span, d.dropper)
            peak, at = peak_near(xs, fs, xd, c.dropper_interval_m)
            healthy = peak_near(filt[0][1], filt[0][2], xd, c.dropper_interval_m)[0]
            rows.append({"dropper": d.dropper, "dz_mm": d.dz_m * 1e3, "peak_change_N": peak - healthy,
                         "peak_offset_m": at - xd})
        out[label] = {"rows": rows, "healthy_stats": r.runs[0].stats, "device": r.device, "engine_s": r.engine_wall_s}
        print(json.dumps({label: rows}), flush=True)
    return out


def part_cost(a):
    runs = {label: m.with_spans(3) for label, m in variants("en50318").items()}
    for m in runs.values():  # compile and warm both
        simulate(m, [Scenario(80.0)], device=a.device, duration_s=0.02)
    per_step = {label: [] for label in runs}
    for _ in range(3):
        for label, m in runs.items():
            r = simulate(m, [Scenario(80.0)], device=a.device, duration_s=a.cost_s)
            per_step[label].append(r.engine_wall_s / r.steps)
    out = {label: {"s_per_step": v, "best_s_per_step": min(v)} for label, v in per_step.items()}
    out["ratio_best"] = out["bending"]["best_s_per_step"] / out["cables"]["best_s_per_step"]
    out["device"] = a.device
    print(json.dumps(out), flush=True)
    return out


def part_band(a):
    from oclwarp.identify import IdentifyOptions, _Band, comparison_window

    cables = load_model("en50318", spans=6).with_bending(0.0, 0.0)
    c, v, sec, o = cables.catenary, 320.0 / 3.6, (110.0, 220.0), IdentifyOptions()
    band = _Band(comparison_window(sec, c.dropper_interval_m)[0] - 3 * c.dropper_interval_m, sec[1] + 10.0,
                 comparison_window(sec, c.dropper_interval_m), o.grid_m, o.cutoff_hz / v)
    bands = {}
    for scale in (0.0, 0.5, 1.0, 1.5):
        r = simulate(cables.with_bending(scale * EI[0], scale * EI[1]), [Scenario(v)], device=a.device,
                     section_m=sec, workers=1).runs[0]
        bands[scale] = band(r.x_m, r.contact_force_N)
    d = {s: bands[s] - bands[0.0] for s in (0.5, 1.0, 1.5)}
    rms = lambda x: float(np.sqrt(np.mean(x ** 2)))  # noqa: E731
    out = {"change_rms_N": {str(s): rms(x) for s, x in d.items()},
           "ratio_to_half": {str(s): rms(d[s]) / rms(d[0.5]) for s in (1.0, 1.5)},
           "correlation": {f"{p}-{q}": float(d[p] @ d[q] / np.sqrt((d[p] @ d[p]) * (d[q] @ d[q])))
                           for p, q in ((0.5, 1.0), (0.5, 1.5), (1.0, 1.5))},
           "device": a.device}
    print(json.dumps(out), flush=True)
    return out


PARTS = {"elasticity": part_elasticity, "stats": part_stats, "paper": part_paper, "cost": part_cost,
         "band": part_band}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--parts", nargs="+", choices=list(PARTS), default=list(PARTS))
    ap.add_argument("--speeds", type=float, nargs="+", default=[250.0, 320.0])
    ap.add_argument("--models", nargs="+", default=["en50318", "seed18", "stitched"], help="of the stats part")
    ap.add_argument("--cost-s", type=float, default=0.5, help="simulated seconds of each cost run")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    path = Path(a.out)
    out = json.loads(path.read_text()) if path.exists() else {}
    for name in a.parts:
        t0 = time.perf_counter()
        out[name] = PARTS[name](a)
        out.setdefault("wall_s", {})[name] = time.perf_counter() - t0
        atomic_write_text(path, json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
