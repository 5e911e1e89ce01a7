"""How far a run's start reaches into a section's force, and what that does to identification:
the lines `identify` simulates start `lead_spans` (3) spans before the section, as the synthetic
traces of scripts/evaluate_identify.py do; a measured trace's pantograph has run on from far
before it.

    python scripts/start_reach.py --device cpu --out start_reach.json [--parts lead longlead damping band identify]

The band is identify's comparison (the healthy line's force on a 0.1 m grid, low-passed at 20 Hz
of 320 km/h, over the section's comparison window); every figure is an rms over that window.
- lead: 20-span `en50318` (0.5 m elements), the section over supports 10-12, the run started 2, 3,
  4, 6, 8 and 10 spans before it (10: at the line's first support); each against the longest, and
  a 10-span line's section over supports 4-6 against it, started as far before (its line 6 spans
  shorter behind the start and 4 spans shorter past the section);
- longlead: 30-span `en50318` (0.5 m), the section over supports 24-26, the run started 4, 8, 12,
  16, 20 and 24 spans before it, each against the next and the longest: whether the band settles;
  in the same runs the section a span earlier against it (whether the line answers each span
  alike), and a dropper's 4 mm probe against the same dropper's a span earlier, started 4 and 24
  spans before: whether one span's probes could serve the next;
- damping: the same line started 2, 4 and 10 spans before the section under the model's Rayleigh
  damping and heavier (alpha 0.5 and 2.0 /s; beta 1e-3 s): what decays the start's vibration;
- band: the start's difference (2 and 4 spans against 10) and two droppers' 4 mm probes (span 11's
  dropper 1 and 5, the run started 10 spans before) with the band's low frequencies taken out
  (high-passed at 2-10 Hz besides the 20 Hz low-pass): whether another band would tell them apart;
- identify: the lone section of scripts/time_identify.py (10-span `en50318`, elements of
  --identify-element-m, 1.0 m by default; span 6 dropper 4 lowered 5 mm, 5 N noise, the speed
  reported 1 % high), its trace's run started 3 spans before the section (where the identifier's
  lines start) and 4 (at the line's first support).
"""
import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.analysis import lowpass  # noqa: E402
from oclwarp.analysis.trace import Trace  # noqa: E402
from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.identify import IdentifyOptions, _Band, comparison_window, identify  # noqa: E402
from oclwarp.io import atomic_write_text  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402

V = 320 / 3.6


def rms(e) -> float:
    return round(float(np.sqrt(np.mean(np.square(e)))), 3)


def section_band(model, first_support):
    """identify's band of a run over the section from support first_support to the one 2 spans
    on, on a grid relative to the section's window, so that lines of other lengths, and sections
    of one line a span apart, compare."""
    c, o = model.catenary, IdentifyOptions()
    sec = (c.support_x(first_support), c.support_x(first_support + 2))
    win = comparison_window(sec, c.dropper_interval_m)
    band = _Band(win[0] - 20.0, win[1] + 20.0, win, o.grid_m, o.cutoff_hz / V)
    band.x = win[0] + np.round(np.arange(-200, round(10 * (win[1] - win[0])) + 200) * 0.1, 6)
    band.inside = (band.x >= win[0]) & (band.x <= win[1])
    return band


def bands(model, first_support, leads, device):
    """The healthy line's band over the section from support first_support to the one 2 spans on
    (`section_band`), run from each lead."""
    c = model.catenary
    sec, band = (c.support_x(first_support), c.support_x(first_support + 2)), section_band(model, first_support)
    out = {}
    for lead in leads:
        run = simulate(model, [Scenario(V)], device=device, section_m=sec, lead_spans=lead, workers=2).runs[0]
        out[lead] = band(run.x_m, run.contact_force_N)
    return out


def damped(model, alpha, beta):
    return dataclasses.replace(model, catenary=dataclasses.replace(model.catenary, rayleigh_alpha_per_s=alpha,
                                                                   rayleigh_beta_s=beta))


def part_lead(device):
    m20, m10 = (load_model("en50318", n).with_element_length(0.5) for n in (20, 10))
    leads = [2.0, 3.0, 4.0, 6.0, 8.0, 10.0]
    B = bands(m20, 10, leads, device)
    short = bands(m10, 4, [2.0, 4.0], device)  # x0 at 110 m and at the line's first support
    return {"against_10_spans_lead_N": {f"{lead:g}": rms(B[lead] - B[10.0]) for lead in leads[:-1]},
            "next_lead_N": {f"{a:g} -> {b:g}": rms(B[a] - B[b]) for a, b in zip(leads, leads[1:])},
            "band_std_N": rms(B[10.0] - B[10.0].mean()),
            "line_behind_the_start_N": {f"lead {lead:g}: 10 against 20 spans": rms(short[lead] - B[lead])
                                        for lead in (2.0, 4.0)}}


def part_longlead(device):
    """Whether the band settles as the run starts further back, and whether the line then answers
    each span alike: 30-span `en50318` (0.5 m), the section over supports 24-26, the run started 4
    to 24 spans before it (24: the first support), each against the next and the longest; in the
    same runs the band over the section a span earlier (supports 23-25, on a grid relative to its
    own window) against it: the line's periodicity; and 4 mm probes of dropper 4 of spans 24 and
    25, started 4 and 24 spans before the section, each probe's effect against the one a span
    earlier: whether a span's probes could serve the next, shifted by a span."""
    m = load_model("en50318", 30).with_element_length(0.5)
    leads = [4.0, 8.0, 12.0, 16.0, 20.0, 24.0]
    here, before = section_band(m, 24), section_band(m, 23)
    sec = (m.catenary.support_x(24), m.catenary.support_x(26))
    probes = (Defect(25, 4, 0.004), Defect(24, 4, 0.004))
    B, period, shift = {}, {}, {}
    for lead in leads:
        probed = lead in (leads[0], leads[-1])
        runs = simulate(m, [Scenario(V)] + ([Scenario(V, (d,)) for d in probes] if probed else []), device=device,
                        section_m=sec, lead_spans=lead, workers=2).runs
        h = runs[0]
        B[lead] = here(h.x_m, h.contact_force_N)
        period[f"{lead:g}"] = rms(B[lead] - before(h.x_m, h.contact_force_N))
        if probed:
            e_here = here(runs[1].x_m, runs[1].contact_force_N) - B[lead]
            e_before = before(runs[2].x_m, runs[2].contact_force_N) - before(h.x_m, h.contact_force_N)
            shift[f"{lead:g}"] = {"probe_N": rms(e_here), "shifted_difference_N": rms(e_here - e_before),
                                  "ratio": round(rms(e_here - e_before) / rms(e_here), 3)}
    return {"against_24_spans_lead_N": {f"{lead:g}": rms(B[lead] - B[24.0]) for lead in leads[:-1]},
            "next_lead_N": {f"{a:g} -> {b:g}": rms(B[a] - B[b]) for a, b in zip(leads, leads[1:])},
            "a_span_earlier_N": period, "probe_a_span_earlier": shift,
            "band_std_N": rms(B[24.0] - B[24.0].mean())}


def part_damping(device):
    m = load_model("en50318", 20).with_element_length(0.5)
    c = m.catenary
    out = {}
    for alpha, beta in ((c.rayleigh_alpha_per_s, c.rayleigh_beta_s), (0.5, c.rayleigh_beta_s), (2.0, c.rayleigh_beta_s),
                        (c.rayleigh_alpha_per_s, 1e-3)):
        B = bands(damped(m, alpha, beta), 10, [2.0, 4.0, 10.0], device)
        out[f"alpha {alpha:g} /s, beta {beta:g} s"] = {"lead 2 against 10 N": rms(B[2.0] - B[10.0]),
                                                        "lead 4 against 10 N": rms(B[4.0] - B[10.0])}
    return out


def part_band(device):
    m = load_model("en50318", 20).with_element_length(0.5)
    c = m.catenary
    sec = (c.support_x(10), c.support_x(12))
    win = comparison_window(sec, c.dropper_interval_m)
    x = np.arange(win[0] - 60.0, win[1] + 40.0, 0.1)
    inside = (x >= win[0]) & (x <= win[1])
    lines = {"2": (2.0, ()), "4": (4.0, ()), "10": (10.0, ()), "dropper 1": (10.0, (Defect(11, 1, 0.004),)),
             "dropper 5": (10.0, (Defect(11, 5, 0.004),))}
    force = {}
    for name, (lead, defects) in lines.items():
        run = simulate(m, [Scenario(V, defects)], device=device, section_m=sec, lead_spans=lead, workers=2).runs[0]
        force[name] = np.interp(x, run.x_m, run.contact_force_N)
    out = {}
    for lo_hz in (0.0, 2.0, 4.0, 6.0, 8.0, 10.0):
        def band(f):
            low = lowpass(f, 10.0, lo_hz / V) if lo_hz > 0 else 0.0
            return (lowpass(f, 10.0, 20.0 / V) - low)[inside]
        b = {k: band(f) for k, f in force.items()}
        out[f"{lo_hz:g}-20 Hz"] = {"start 2 against 10 N": rms(b["2"] - b["10"]), "start 4 against 10 N": rms(b["4"] - b["10"]),
                                   "dropper 1 probe N": rms(b["dropper 1"] - b["10"]),
                                   "dropper 5 probe N": rms(b["dropper 5"] - b["10"])}
    return out


def part_identify(device, element_m=1.0):
    m = load_model("en50318").with_element_length(element_m)
    sec, true = (220.0, 330.0), Defect(6, 4, -0.005)
    out = {}
    for lead in (3.0, 4.0):
        run = simulate(m, [Scenario(V, (true,))], device=device, section_m=sec, lead_spans=lead, workers=2).runs[0]
        vr = 1.01 * V
        f = run.contact_force_N + np.random.default_rng(0).normal(0.0, 5.0, run.contact_force_N.shape)
        t0 = time.perf_counter()
        res = identify(Trace((run.x_m - run.x_m[0]) / vr, run.x_m, f, 1000.0, vr, sec), m, device=device, workers=2)
        out[f"trace started {lead:g} spans before"] = dict(
            run_start_m=round(float(run.x_m[0]), 2), wall_s=round(time.perf_counter() - t0, 1),
            lines=res.lines_simulated, band_sigma_N=round(res.band_sigma_N, 3),
            found=[[d.span, d.dropper, round(1e3 * d.dz_m, 2), round(1e3 * d.dz_sigma_m, 3)] for d in res.defects],
            top_candidates=[[c["span"], c["dropper"], round(1e3 * c["dz_m"], 2), round(c["chi2_drop"], 1)]
                            for c in res.candidates[:3]])
    return out


PARTS = {"lead": part_lead, "longlead": part_longlead, "damping": part_damping, "band": part_band, "identify": part_identify}


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cpu")
    ap.add_argument("--parts", nargs="+", choices=sorted(PARTS), default=list(PARTS))
    ap.add_argument("--identify-element-m", type=float, default=1.0, help="the part identify's element length, m")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rep = {"model": "en50318", "speed_kmh": 320.0, "device": a.device}
    for name in a.parts:
        rep[name] = PARTS[name](a.device, a.identify_element_m) if name == "identify" else PARTS[name](a.device)
        print(json.dumps({name: rep[name]}), flush=True)
    if a.out:
        atomic_write_text(a.out, json.dumps(rep, indent=1) + "\n")


if __name__ == "__main__":
    main()
