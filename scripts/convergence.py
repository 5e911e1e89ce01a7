"""Mesh and time-step convergence of the contact-force statistics (en50318, one speed).

    python scripts/convergence.py --device cuda:0 --out docs/measurements/convergence.json

Element length 1.0, 0.5, 0.25, 0.125 m at the stability-limited step; then, at 0.5 m, the step
at the limit, half and a quarter of it. float64.
"""
import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.model import load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="en50318")
    ap.add_argument("--speed", type=float, default=320.0)
    ap.add_argument("--device", default=None)
    ap.add_argument("--lengths", type=float, nargs="+", default=[1.0, 0.5, 0.25, 0.125])
    ap.add_argument("--out", default="convergence.json")
    a = ap.parse_args()
    base = load_model(a.model)
    rows = []

    def run(h, dt=None, rate=1000.0):
        m = dataclasses.replace(base, catenary=dataclasses.replace(base.catenary, max_element_length_m=h))
        r = simulate(m, [Scenario(a.speed / 3.6)], device=a.device, dt_s=dt, rate_hz=rate)
        row = {"element_m": h, "dt_s": r.dt_s, "steps": r.steps, "wall_s": r.wall_s, "stats": r.runs[0].stats}
        rows.append(row)
        print(json.dumps(row), flush=True)
        return r

    for h in a.lengths:
        r = run(h)
        if h == 0.5:
            for k in (2, 4):
                run(h, dt=r.dt_s / k)
    Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
