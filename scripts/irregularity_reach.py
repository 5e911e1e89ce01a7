"""What an irregular line's droppers beyond the fitted ones leave in identify's comparison.

    python scripts/irregularity_reach.py --device cpu [--element-m 0.5] [--seeds 0 1 2] --out reach.json

identify fits the dz of every dropper whose effect reaches its window (the window and one
dropper interval either side) and takes every other dropper at the design. On a line irregular
at every dropper (evaluate_identify's: 1.5 mm rms, correlated over 20 m, the healthy traces'
seeds) the others' irregularity is then model error. 6-span `en50318`, the reported section of
evaluate_identify, 320 km/h: for each seed the line irregular everywhere, irregular only at the
fitted droppers, and at those and one interval further either side; each band (identify's own:
low-passed at 20 Hz of the speed on its 0.1 m grid, over its window) against the healthy line's.
Written: the irregularity's effect (rms), what the droppers beyond the fitted ones leave (rms, and
in 5 m bins along the window) and what is still left with one interval more fitted.
"""
import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from evaluate_identify import cases, irregularity  # noqa: E402
from oclwarp.cli.common import add_device_option, add_element_option  # noqa: E402
from oclwarp.identify import IdentifyOptions, _Band, comparison_window  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_device_option(ap, "cpu")
    add_element_option(ap)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    model = load_model("en50318", 6)
    if a.element_m is not None:
        model = model.with_element_length(a.element_m)
    c = model.catenary
    sec, _ = cases(model, "reported", [1], [5.0], 0)
    interval = c.dropper_interval_m
    window = comparison_window(sec, interval)
    within = lambda d, k: window[0] - k * interval <= c.dropper_x(d.span, d.dropper) <= window[1] + k * interval  # noqa: E731
    v = 320 / 3.6
    force = model.pantograph.set_force_N(v)
    names, scenarios = ["healthy"], [Scenario(v, (), force)]
    for seed in a.seeds:
        line = irregularity(c, {"seed": seed})
        for name, k in (("everywhere", None), ("fitted", 1), ("one interval more", 2)):
            names.append((seed, name))
            scenarios.append(Scenario(v, line if k is None else tuple(d for d in line if within(d, k)), force))
    res = simulate(model, scenarios, device=a.device, section_m=sec)
    o = IdentifyOptions()
    r0 = res.runs[0]
    band = _Band(r0.x_m[0] + 1.0, r0.x_m[-1] - 1.0, window, o.grid_m, o.cutoff_hz / v)
    b = {n: band(r.x_m, r.contact_force_N) for n, r in zip(names, res.runs)}
    x = band.x[band.inside]
    bins = np.arange(window[0], window[1], 5.0)
    at = np.digitize(x, bins)
    rows = []
    for seed in a.seeds:
        left = b[(seed, "everywhere")] - b[(seed, "fitted")]
        rows.append(dict(seed=seed, effect_N=round(rms(b[(seed, "everywhere")] - b["healthy"]), 3),
                         beyond_fitted_N=round(rms(left), 3),
                         beyond_fitted_by_5m_N=[round(rms(left[at == i]), 2) for i in range(1, len(bins) + 1)],
                         beyond_one_more_N=round(rms(b[(seed, "everywhere")] - b[(seed, "one interval more")]), 3)))
    rep = dict(model="en50318", spans=6, element_m=c.max_element_length_m, section_m=list(sec), window_m=list(window),
               speed_kmh=320.0, device=res.device, rows=rows)
    print(json.dumps(rep, indent=1))
    if a.out:
        tmp = Path(a.out).with_suffix(".tmp")
        tmp.write_text(json.dumps(rep, indent=1))
        os.replace(tmp, a.out)


if __name__ == "__main__":
    main()
