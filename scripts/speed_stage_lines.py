"""Whether identification's speed stage (A) could take fewer lines: the probe speed (the estimate
rounded to 1 km/h, where stage B's lines run) from the stage's 7 speeds against coarser grids,
every estimate from the same simulated lines.

    python scripts/speed_stage_lines.py --device cpu --element-m 1.0 --out speed_stage_lines.json

Three truths on 10-span `en50318` at 320 km/h (span 6 dropper 4 lowered 5 mm, span 5 dropper 2
raised 7 mm, healthy), 5 N white noise, each reported at 7 speed errors from -2.5 % to +2.1 %;
for each trace stage A's misfit (the force column fitted, as `identify` does) at p = -3 .. +3 %
of the reported speed in steps of 0.5 %. The estimators, each identify's own on its grid
(`identify.speed_estimate`: the parabola through the three points about its minimum): `current`
(the 1 % grid of `IdentifyOptions`: 7 lines), `five` (1.5 %: 5 lines), `three_15` and `three_10`
(+-1.5 % and +-1 %: 3 lines), `fine` (0.5 %: 13 lines). Written: each trace's misfit curve, every
estimate (p, probe speed in km/h), and per estimator the traces whose probe speed differs from
`current`'s.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.analysis.trace import Trace  # noqa: E402
from oclwarp.cli.common import add_device_option, add_element_option, model_of  # noqa: E402
from oclwarp.identify import (PROBE_SPEED_QUANTUM_M_S, SPEED_QUANTUM_M_S, IdentifyOptions, _key, _Lines,  # noqa: E402
                              _snap, _Target, speed_estimate, speed_misfits)
from oclwarp.io import atomic_write_text  # noqa: E402
from oclwarp.model import Defect  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402

GRID = np.round(np.arange(-0.03, 0.0301, 0.005), 4)
ESTIMATORS = {"current": np.round(np.arange(-0.03, 0.0301, 0.01), 4), "five": [-0.03, -0.015, 0.0, 0.015, 0.03],
              "three_15": [-0.015, 0.0, 0.015], "three_10": [-0.01, 0.0, 0.01], "fine": GRID}
ERRORS = [-0.025, -0.012, -0.004, 0.0, 0.006, 0.01, 0.021]
SECTION = (220.0, 330.0)


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cpu")
    add_element_option(ap)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None)
    ap.set_defaults(model="en50318")
    a = ap.parse_args()
    m = model_of(a)
    v, o = 320 / 3.6, IdentifyOptions()
    truths = [(Defect(6, 4, -0.005),), (Defect(5, 2, 0.007),), ()]
    runs = simulate(m, [Scenario(v, d) for d in truths], device=a.device, workers=a.workers).runs
    lines = _Lines(m, SECTION, a.device, 64, a.workers, None, o.lead_spans)
    i0 = int(np.argmin(np.abs(GRID)))
    try:
        targets = []
        for k, run in enumerate(runs):
            f = run.contact_force_N + np.random.default_rng(k).normal(0, 5.0, run.contact_force_N.shape)
            for e in ERRORS:
                vr = v * (1 + e)
                trace = Trace((run.x_m - run.x_m[0]) / vr, run.x_m, f, 1000.0, vr, SECTION)
                targets.append((k, e, _Target(trace, m, lines, o, SECTION, vr)))

        keys = []  # each trace's stage-A lines on the grid (as `_Target.steps` asks them), its force line
        for _, _, t in targets:
            vs = _snap(t.v_rep * (1 + GRID), SPEED_QUANTUM_M_S)
            keys.append(([_key(u, t.law(u)) for u in vs], _key(vs[i0], t.law(vs[i0]) * (1 + o.force_probe)), vs[i0]))
        lines.simulate([k for kA, kF, _ in keys for k in kA + [kF]])
        cases = []
        for (k, e, t), (kA, kF, v0) in zip(targets, keys):
            bA = t.bands(kA)
            SF = (t.bands([kF])[0] - bA[i0]) / (t.law(v0) * o.force_probe)
            mis = speed_misfits(t.measured, bA, SF)
            est = {}
            for name, grid in ESTIMATORS.items():
                sel = np.isin(GRID, np.round(grid, 4))
                p = speed_estimate(GRID[sel], mis[sel])
                est[name] = [round(p, 5), round(3.6 * float(_snap(t.v_rep * (1 + p), PROBE_SPEED_QUANTUM_M_S)))]
            cases.append(dict(truth=[[d.span, d.dropper, 1e3 * d.dz_m] for d in truths[k]], reported_error=e,
                              true_p=round(1 / (1 + e) - 1, 5), misfit_over_min=[round(x / mis.min(), 3) for x in mis],
                              estimates=est))
    finally:
        lines.close()
    differ = {name: [[c["truth"], c["reported_error"]] for c in cases if c["estimates"][name][1] != c["estimates"]["current"][1]]
              for name in ESTIMATORS if name != "current"}
    rep = dict(model="en50318", element_m=m.catenary.max_element_length_m, speed_kmh=320.0, device=a.device,
               grid_p=GRID.tolist(), lines_per_estimator={n: len(g) for n, g in ESTIMATORS.items()},
               traces=len(cases), probe_speed_differs_from_current={n: len(d) for n, d in differ.items()},
               differing=differ, cases=cases)
    print(json.dumps({k: rep[k] for k in ("traces", "lines_per_estimator", "probe_speed_differs_from_current")}))
    if a.out:
        atomic_write_text(a.out, json.dumps(rep, indent=1) + "\n")


if __name__ == "__main__":
    main()
