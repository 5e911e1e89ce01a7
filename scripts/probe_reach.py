"""What a dropper probe's lines tell beyond their own section: how far behind the dropper its effect
on the force reaches, whether one span's probe serves the next span shifted by a span length,
and how far from linear a dropper's effect is over the probes' +-4 mm (the three ways
identification could simulate fewer lines a section: probes of far-apart droppers sharing a line,
the probes of a span shared by its neighbours, one probe line a dropper instead of two).

    python scripts/probe_reach.py --device cpu --element-m 0.5 --out probe_reach.json

10-span `en50318` at 320 km/h, the healthy line and droppers --droppers of spans 2 .. 7 raised
and lowered by --dz-mm, one run over supports 1 .. 10; each probe's effect is its band (low-passed
at 20 Hz of the speed on a 0.1 m grid, as identify compares) less the healthy line's. Written:
- reach: the raised probe of span 2, the effect's rms in 55 m bins from 110 m before the dropper;
- shift: the effect of span s + k against span s's shifted by k spans (k = 1, 2), rms of the
  difference over one span before the dropper to two after it, beside the effect's own rms;
- quadratic: (E+ + E-) / 2 (the even, quadratic part) against (E+ - E-) / 2 (the linear part),
  rms over the same range.
"""
import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.analysis import lowpass  # noqa: E402
from oclwarp.cli.common import add_device_option, add_element_option  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402

SPANS = range(2, 8)


def rms(e):
    return float(np.sqrt(np.mean(e ** 2)))


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cpu")
    add_element_option(ap)
    ap.add_argument("--droppers", type=int, nargs="+", default=[1, 5])
    ap.add_argument("--dz-mm", type=float, default=4.0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    m = load_model("en50318")
    if a.element_m is not None:
        m = m.with_element_length(a.element_m)
    c = m.catenary
    v, dz, L = 320 / 3.6, a.dz_mm / 1e3, c.typical_span_m
    probes = [(d, s, sign) for d in a.droppers for s in SPANS for sign in (1, -1)]
    sec = (c.support_x(1), c.support_x(c.spans))
    res = simulate(m, [Scenario(v)] + [Scenario(v, (Defect(s, d, sign * dz),)) for d, s, sign in probes],
                   device=a.device, section_m=sec, workers=1)
    r0 = res.runs[0]
    grid = np.arange(r0.x_m[0] + 5.0, r0.x_m[-1] - 5.0, 0.1)
    band = lambda r: lowpass(np.interp(grid, r.x_m, r.contact_force_N), 10.0, 20.0 / v)  # noqa: E731
    b0 = band(r0)
    E = {p: band(run) - b0 for p, run in zip(probes, res.runs[1:])}
    near = lambda xd: (grid >= xd - L) & (grid <= xd + 2 * L)  # noqa: E731
    out = dict(model="en50318", element_m=c.max_element_length_m, speed_kmh=320.0, dz_mm=a.dz_mm, device=res.device,
               reach={}, shift={}, quadratic={})
    for d in a.droppers:
        xd = c.dropper_x(SPANS[0], d)
        bins = [(lo, (grid >= xd + lo) & (grid < xd + lo + 55.0)) for lo in np.arange(-110.0, grid[-1] - xd - 55.0, 55.0)]
        out["reach"][str(d)] = {f"{lo:g}..{lo + 55:g} m": round(rms(E[(d, SPANS[0], 1)][sel]), 3) for lo, sel in bins if sel.any()}
        for s in SPANS:
            xs = c.dropper_x(s, d)
            sel = near(xs)
            lin, quad = (E[(d, s, 1)] - E[(d, s, -1)]) / 2, (E[(d, s, 1)] + E[(d, s, -1)]) / 2
            out["quadratic"][f"d{d} span {s}"] = dict(linear_N=round(rms(lin[sel]), 3), quadratic_N=round(rms(quad[sel]), 3))
            for k in (1, 2):
                if s + k in SPANS:
                    sel = near(c.dropper_x(s + k, d))
                    shifted = np.interp(grid - k * L, grid, E[(d, s, 1)])
                    out["shift"][f"d{d} span {s} -> {s + k}"] = dict(
                        effect_N=round(rms(E[(d, s + k, 1)][sel]), 3), difference_N=round(rms((E[(d, s + k, 1)] - shifted)[sel]), 3))
    print(json.dumps(out, indent=1))
    if a.out:  # whole or not at all
        tmp = Path(a.out).with_suffix(".tmp")
        tmp.write_text(json.dumps(out, indent=1))
        os.replace(tmp, a.out)


if __name__ == "__main__":
    main()
