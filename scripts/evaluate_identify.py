"""Honest evaluation of `oclwarp identify` on synthetic traces whose defects it is not told.

    python scripts/evaluate_identify.py --model en50318 --set reported --device cuda:0 --out DIR
        [--element-m 0.5] [--dz-mm -10 -7 -5 -3 3 5 7 10] [--healthy 20] [--droppers 1 .. 9]
        [--dz-per-dropper 2] [--condition exact|irregularity|pantograph|tension|fine|coloured|combined|beams|overlap|start]

--condition: how the true line differs from the identifier's design (the evaluation under
mismatch; `exact`, the default, is the same line and mesh):
- irregularity: every dropper's height off by a seeded Gaussian line of IRREGULARITY_MM rms and
  IRREGULARITY_CORR_M correlation (the trace's own), the defect on top of it;
- pantograph: each non-zero mass, stiffness and damping of the pantograph off by up to
  +-PANTOGRAPH_ERROR (uniform, the trace's own);
- tension: contact wire and messenger tensions off by +-TENSION_ERROR (half the traces each sign,
  the two wires opposite);
- fine: the truth on half the identifier's element length (closer to the continuum);
- coloured: besides the white noise, COLOURED_N rms of noise low-passed at 20 Hz (in the band);
- combined: all of them at once;
- beams: the true wires have their bending stiffness (BEAMS_EI, the benchmark's), the
  identifier's are pure cables (not part of `combined`);
- overlap: the line, truth and identifier alike, as two tension sections joined by an
  OVERLAP_SPANS-span overlap over the central section (`overlap_line`); the droppers searched by
  default those of the wire in running in the set's span (the incoming section's over the
  overlap's second span, the outgoing one's over its first), the others' listed by identify as
  unseen (not part of `combined`);
- start: the truth's run starts START_LATER_SPANS spans after the identifier's lines start (they
  start `lead_spans`, 3, spans before the section, where the line allows it; in every other
  condition the truth's run starts there too): the line's vibration
  from the start is the trace's own history's, not the identifier's (not part of `combined`).

Two sets, kept apart: `tuning` (the first span of the model's central section, and healthy
traces of seeds 1000+) is what the identifier's threshold and model-error floor were set on;
`reported` (the second span of the section, healthy traces of seeds 0+) is what the docs report.
Every dropper of the set's span at every dz, plus healthy traces. Each trace: the engine's run
of the true line at 320 km/h (float64) with the set force off by up to +-3 % (uniform), white
noise of 5 N rms added to the 1 kHz samples, and a reported speed 1 % off (sign at random): the
identifier gets that speed and a time axis rebuilt from it (positions stay exact, as an
inspection train registers them at the masts). Lines that cannot be built (the dropper would
have to push) are listed and left out. Found exactly: the set of defects found is exactly the
true one (span and dropper); dz error: found minus true. Height error: the found dropper's whole
fitted height (height_dz) minus its true departure from the design (the defect and, on an irregular
line, that dropper's irregularity), which separates measuring the dropper from splitting its
departure between defect and irregularity. Known neighbours (dz_known_neighbours_mm, on an
irregular line): the defect's dz as one told every other dropper's true height would give it (its
departure less the irregularity those tell at its dropper); its error against the defect is the
part of the dropper's own irregularity that no trace tells from a defect (0.79 mm rms on en50318's
droppers at 1.5 mm and 20 m), the floor under every identifier's dz error there.

Writes DIR/identify_<model>_<set>_<condition>.json (every case, then a summary by |dz| band and dropper) as
it goes, and prints the summary.
"""
import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option, add_element_option, add_model_options, add_workers_option, model_of  # noqa: E402
from oclwarp.analysis import central_section  # noqa: E402
from oclwarp.analysis.trace import Trace  # noqa: E402
from oclwarp.analysis import lowpass  # noqa: E402
from oclwarp.identify import PANTOGRAPH_NUISANCES, IdentifyOptions, identify_many, tensioned  # noqa: E402
from oclwarp.irregularity import combine, dropper_points, given_the_others, random_line  # noqa: E402
from oclwarp.mesh import build_mesh  # noqa: E402
from oclwarp.model import Defect, Overlap  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.results import run_plan  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402

NOISE_N = 5.0
SPEED_ERROR = 0.01
FORCE_ERROR = 0.03
SPEED_KMH = 320.0
BANDS_MM = ((0, 3), (3, 5), (5, 7.5), (7.5, 100))
IRREGULARITY_MM, IRREGULARITY_CORR_M = 1.5, 20.0
PANTOGRAPH_ERROR = 0.10
TENSION_ERROR = 0.03
COLOURED_N = 3.0
BEAMS_EI = (195.0, 131.7)  # N m^2, contact wire and messenger
OVERLAP_SPANS = 2
START_LATER_SPANS = 1.0
CONDITIONS = ("exact", "irregularity", "pantograph", "tension", "fine", "coloured", "combined", "beams", "overlap",
              "start")


def overlap_line(model):
    """The model as two tension sections that overlap over its central section's two spans."""
    n = model.catenary.spans
    half = n // 2 + 1  # each section reaches one span past the middle: spans n/2 and n/2 + 1 shared
    return dataclasses.replace(model, catenary=dataclasses.replace(
        model.catenary, tension_sections=(half, n + OVERLAP_SPANS - half), overlap=Overlap(spans=OVERLAP_SPANS)))


def cases(model, which, droppers, dz_mm, healthy, per_dropper=None):
    c = model.catenary
    sec = central_section(c.line.support_x)
    span = c.span_of(sec[0]) + (0 if which == "tuning" else 1)
    seed0 = 1000 if which == "tuning" else 0
    out = [dict(defects=[], seed=seed0 + k) for k in range(healthy)]
    n = len(dz_mm)
    if per_dropper:  # dropper i takes dz[(i + j n/K) mod n]: every dz in turn, each dropper both signs
        dz_mm = sorted(dz_mm)
        pairs = [(d, dz_mm[(i + j * n // per_dropper) % n]) for i, d in enumerate(droppers) for j in range(per_dropper)]
    else:
        pairs = [(d, z) for d in droppers for z in dz_mm]
    out += [dict(defects=[(span, d, z / 1e3)], seed=seed0 + healthy + i) for i, (d, z) in enumerate(pairs)]
    return sec, out


def irregularity(c, case) -> tuple:
    """The trace's own irregular line (seeded by the case): every dropper's height off."""
    return random_line(c, IRREGULARITY_MM / 1e3, IRREGULARITY_CORR_M, case["seed"] + 7)


def departures(case, irregular_line=()) -> list:
    """Each true defect's dropper as it is in the truth: the defect's dz and that dropper's dz on the
    irregular line (`irregularity`, none on a regular one), m: what a survey would measure there."""
    off = {(d.span, d.dropper): d.dz_m for d in irregular_line}
    return [z + off.get((s, d), 0.0) for s, d, z in case["defects"]]


def known_neighbours(c, case, departure, irregular_line=()) -> list:
    """Each true defect's dz as a survey of every other dropper would give it: its dropper's whole
    departure less the irregularity the others' true heights tell there (`given_the_others` on the
    trace's own Gaussian line), m; on a regular line the defect itself. What it differs from the
    defect by is its dropper's own irregularity that no trace tells from a defect, the floor of any
    identifier's dz error on an irregular line. departure: the defects' (`departures`)."""
    if not irregular_line:
        return [z for _, _, z in case["defects"]]
    pts = dropper_points(c)
    off = {(d.span, d.dropper): d.dz_m for d in irregular_line}
    told, _ = given_the_others([x for _, _, x in pts], [off.get((s, d), 0.0) for s, d, _ in pts],
                               IRREGULARITY_MM / 1e3, IRREGULARITY_CORR_M)
    at = dict(zip(((s, d) for s, d, _ in pts), told))
    return [h - at[(s, d)] for (s, d, _), h in zip(case["defects"], departure)]


def main():
    ap = argparse.ArgumentParser()
    add_model_options(ap, defects=False, default="en50318")
    ap.add_argument("--set", choices=("tuning", "reported"), default="reported")
    add_device_option(ap, None)
    add_element_option(ap)
    ap.add_argument("--dz-mm", type=float, nargs="+", default=[-10, -7, -5, -3, 3, 5, 7, 10])
    ap.add_argument("--droppers", type=int, nargs="*", default=None,
                    help="droppers of the span with a defect (none: healthy traces only; default 1-9, the "
                         "overlap condition's reported set 10-18: the wire in running)")
    ap.add_argument("--healthy", type=int, default=10)
    ap.add_argument("--dz-per-dropper", type=int, default=None,
                    help="K dz values per dropper, taken in turn from --dz-mm (default: every dz at every dropper)")
    ap.add_argument("--irregularity-mm", type=float, default=None,
                    help="the identifier's prior of the line's irregularity, mm rms (default: identify's own)")
    ap.add_argument("--condition", choices=CONDITIONS, default="exact",
                    help="how the true line differs from the identifier's (see the module)")
    add_workers_option(ap, None)
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                    help="an IdentifyOptions field for the identifier (repeatable), e.g. speed_probe=0.001")
    ap.add_argument("--out", default=".")
    a = ap.parse_args()
    try:  # the code this run loads (read now: the checkout may move on while it runs)
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent).stdout.strip() or None
    except OSError:
        commit = None
    model = model_of(a)
    if a.condition == "beams":  # the identifier on cables, the truth below on beams
        model = model.with_bending(0.0, 0.0)
    if a.condition == "overlap":
        model = overlap_line(model)
    if a.droppers is None:  # over the overlap's second span the incoming section's wire runs (10-18)
        a.droppers = list(range(10, 19)) if a.condition == "overlap" and a.set == "reported" else list(range(1, 10))
    c = model.catenary
    sec, todo = cases(model, a.set, a.droppers, a.dz_mm, a.healthy, a.dz_per_dropper)
    mesh = build_mesh(c)
    design = Preparation(model, mesh=mesh, workers=a.workers)
    built = design.lines([[Defect(*d) for d in case["defects"]] for case in todo])
    feasible = [case for case, p in zip(todo, built) if p.ok]  # lines that cannot be built are not traces
    infeasible = [dict(case, reason=p.error[:200]) for case, p in zip(todo, built) if not p.ok]
    v = SPEED_KMH / 3.6
    t0 = time.perf_counter()
    on = lambda name: a.condition in (name, "combined")  # noqa: E731
    groups = {}  # truth model -> (cases, scenarios)
    for k, case in enumerate(feasible):
        rng = np.random.default_rng(case["seed"])
        case["force_error"] = float(rng.uniform(-FORCE_ERROR, FORCE_ERROR))
        case["speed_error"] = float(SPEED_ERROR * rng.choice((-1.0, 1.0)))
        defects = tuple(Defect(*d) for d in case["defects"])
        irregular_line = irregularity(c, case) if on("irregularity") else ()
        if irregular_line:
            defects = combine(defects, irregular_line)
        case["departure_m"] = departures(case, irregular_line)
        case["known_neighbours_m"] = known_neighbours(c, case, case["departure_m"], irregular_line)
        panto = None
        if on("pantograph"):
            p = model.pantograph
            off = {n: getattr(p, n) * (1 + rng.uniform(-PANTOGRAPH_ERROR, PANTOGRAPH_ERROR))
                   for n in PANTOGRAPH_NUISANCES if getattr(p, n) != 0.0}
            panto = dataclasses.replace(p, **off)
        truth_model = model
        if on("tension"):
            sign = 1.0 if k % 2 == 0 else -1.0
            truth_model = tensioned(tensioned(truth_model, "contact_wire", 1 + sign * TENSION_ERROR),
                                    "messenger", 1 - sign * TENSION_ERROR)
            case["tension_sign"] = sign
        if on("fine"):
            truth_model = truth_model.with_element_length(0.5 * c.max_element_length_m)
        if a.condition == "beams":
            truth_model = truth_model.with_bending(*BEAMS_EI)
        cs, sc = groups.setdefault(truth_model, ([], []))
        cs.append(case)
        sc.append(Scenario(v, defects, model.pantograph.set_force_N(v) * (1 + case["force_error"]), panto))
    truth_runs = []
    opts = IdentifyOptions.parse(a.option, **({} if a.irregularity_mm is None else
                                              {"irregularity_std_m": a.irregularity_mm / 1e3}))
    # the truth's run starts where the identifier's lines do; the start condition's START_LATER_SPANS after
    lead = opts.lead_spans
    if a.condition == "start":
        lead = (sec[0] - run_plan(c, v, sec, lead)[1]) / c.typical_span_m - START_LATER_SPANS
    for tm, (cs, sc) in groups.items():
        # the true line as it is (its irregularity, its tensions) may not be buildable where the
        # defect alone was: left out and listed, as above
        prep = design if tm == model else Preparation(tm, workers=a.workers)  # the design's shapes are solved
        built = prep.lines([q.defects for q in sc])
        infeasible += [dict(case, reason=p.error[:200]) for case, p in zip(cs, built) if not p.ok]
        cs, sc = [q for q, p in zip(cs, built) if p.ok], [q for q, p in zip(sc, built) if p.ok]
        truth = simulate(tm, sc, device=a.device, section_m=sec, workers=a.workers, preparation=prep,
                         lead_spans=lead)
        truth_runs += list(zip(cs, truth.runs))
    feasible = [case for case, _ in truth_runs]
    t_truth = time.perf_counter() - t0
    traces = []
    for case, run in truth_runs:
        rng = np.random.default_rng(case["seed"] + 10 ** 6)
        vr = v * (1 + case["speed_error"])
        f = run.contact_force_N + rng.normal(0.0, NOISE_N, run.contact_force_N.shape)
        if on("coloured"):
            col = lowpass(rng.standard_normal(len(f)), truth.rate_hz, 20.0)
            f = f + COLOURED_N * col / np.std(col)
        traces.append(Trace((run.x_m - run.x_m[0]) / vr, run.x_m.copy(), f, truth.rate_hz, vr, sec))
    t1 = time.perf_counter()
    found = identify_many(traces, model, device=a.device, workers=a.workers, options=opts)
    t_id = time.perf_counter() - t1
    rows = []
    for case, res in zip(feasible, found):
        true = {(s, d): z for s, d, z in case["defects"]}
        got = {(f.span, f.dropper): f for f in res.defects}
        row = dict(defects_true=[[s, d, round(1e3 * z, 3)] for s, d, z in case["defects"]],
                   found=[f.report() for f in res.defects], seed=case["seed"],
                   speed_error_pct=100 * case["speed_error"], force_error_pct=round(100 * case["force_error"], 3),
                   speed_kmh_estimated=round(3.6 * res.speed_m_s, 3), noise_N=round(res.noise_N, 3),
                   band_sigma_N=round(res.band_sigma_N, 3), correlation_m=round(res.correlation_m, 2),
                   top_drop=round(res.candidates[0]["chi2_drop"], 2) if res.candidates else None,
                   pantograph_off=res.report()["pantograph_off"],
                   chi2_healthy=round(res.chi2_healthy, 2), chi2_final=round(res.chi2_final, 2),
                   exact=set(got) == set(true),
                   dz_error_mm=[round(1e3 * (got[k].dz_m - z), 3) for k, z in true.items() if k in got],
                   dz_error_sigmas=[round((got[k].dz_m - z) / got[k].dz_sigma_m, 3) for k, z in true.items() if k in got],
                   departure_true_mm=[round(1e3 * h, 3) for h in case["departure_m"]],
                   dz_known_neighbours_mm=[round(1e3 * h, 3) for h in case["known_neighbours_m"]],
                   height_error_mm=[round(1e3 * (got[(s, d)].height_m - h), 3)
                                    for (s, d, _), h in zip(case["defects"], case["departure_m"]) if (s, d) in got],
                   top_candidate=[res.candidates[0]["span"], res.candidates[0]["dropper"]] if res.candidates else None,
                   unseen=[[u["span"], u["dropper"]] for u in res.unseen])
        rows.append(row)
    summary = summarise(rows)
    rep = dict(model=a.model, set=a.set, condition=a.condition, commit=commit, element_m=c.max_element_length_m,
               irregularity_prior_mm=1e3 * opts.irregularity_std_m, section_m=list(sec), speed_kmh=SPEED_KMH,
               options=a.option, noise_N=NOISE_N, speed_error=SPEED_ERROR, force_error=FORCE_ERROR, device=truth.device,
               traces=len(rows), infeasible=infeasible, truth_s=round(t_truth, 1), identify_s=round(t_id, 1),
               lines_simulated=found[0].lines_simulated if found else 0,
               identify_seconds={k: round(v, 1) for k, v in found[0].seconds.items()} if found else {},
               summary=summary, cases=rows)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    prior = "" if a.irregularity_mm is None else f"_prior{a.irregularity_mm:g}mm"
    options = "".join(f"_{o}" for o in a.option)
    path = out / f"identify_{a.model}_{a.set}_{a.condition}{prior}{options}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(rep, indent=1))
    os.replace(tmp, path)
    print(json.dumps(dict(condition=a.condition, summary=summary, traces=len(rows), identify_s=rep["identify_s"],
                          lines_simulated=rep["lines_simulated"], device=truth.device), indent=1))


def summarise(rows):
    healthy = [r for r in rows if not r["defects_true"]]
    out = {"healthy": {"traces": len(healthy), "false_defects": sum(bool(r["found"]) for r in healthy)}}
    single = [r for r in rows if len(r["defects_true"]) == 1]
    for lo, hi in BANDS_MM:
        rs = [r for r in single if lo <= abs(r["defects_true"][0][2]) < hi]
        if not rs:
            continue
        err = [e for r in rs if r["exact"] for e in r["dz_error_mm"]]
        out[f"|dz| {lo:g}-{hi:g} mm"] = {
            "traces": len(rs), "found_exactly": sum(r["exact"] for r in rs),
            "found_pct": round(100 * np.mean([r["exact"] for r in rs]), 1),
            "dz_error_mm_mean": round(float(np.mean(err)), 3) if err else None,
            "dz_error_mm_max_abs": round(float(np.max(np.abs(err))), 3) if err else None,
            "within_1mm_pct": round(100 * np.mean([abs(e) <= 1.0 for e in err]), 1) if err else None}
    big = [r for r in single if abs(r["defects_true"][0][2]) >= 3]
    by_dropper = {}
    for r in big:
        d = r["defects_true"][0][1]
        b = by_dropper.setdefault(d, [0, 0])
        b[0] += 1
        b[1] += r["exact"]
    out["|dz| >= 3 mm by dropper (traces, found exactly)"] = {str(k): v for k, v in sorted(by_dropper.items())}
    by_dz = {}
    for r in single:
        by_dz.setdefault(abs(r["defects_true"][0][2]), []).append(r["exact"])
    limit = [z for z in sorted(by_dz) if all(np.mean(by_dz[w]) >= 0.9 for w in by_dz if w >= z)]
    out["found_pct by |dz| mm"] = {f"{z:g}": round(100 * np.mean(v), 1) for z, v in sorted(by_dz.items())}
    out["detection_limit_mm"] = limit[0] if limit else None  # the smallest |dz| from which on 90 % are found
    sig = [e for r in single if r["exact"] for e in r["dz_error_sigmas"]]
    if sig:
        out["sigma_coverage"] = {"found": len(sig), "within_1_sigma_pct": round(100 * np.mean(np.abs(sig) <= 1), 1),
                                 "within_3_sigma_pct": round(100 * np.mean(np.abs(sig) <= 3), 1)}
    five = [r for r in single if abs(r["defects_true"][0][2]) >= 5]
    if five:
        err = [e for r in five if r["exact"] for e in r["dz_error_mm"]]
        height = [e for r in five if r["exact"] for e in r.get("height_error_mm", ())]
        # the floor: the dz error of one told every other dropper's true height, found or not
        floor = [k - r["defects_true"][0][2] for r in five for k in r.get("dz_known_neighbours_mm", ())]
        out["|dz| >= 5 mm"] = {"traces": len(five), "found_pct": round(100 * np.mean([r["exact"] for r in five]), 1),
                               "dz_error_mm_max_abs": round(float(np.max(np.abs(err))), 3) if err else None,
                               # the found dropper's whole fitted height against its true departure (defect
                               # and irregularity): how well the dropper is measured, apart from how the
                               # departure is split between defect and irregularity
                               "height_error_mm_max_abs": round(float(np.max(np.abs(height))), 3) if height else None}
        if floor and np.any(np.abs(floor) > 0):
            out["|dz| >= 5 mm"]["dz_error_known_neighbours_mm_max_abs"] = round(float(np.max(np.abs(floor))), 3)
    if big:
        err = [e for r in big if r["exact"] for e in r["dz_error_mm"]]
        out["|dz| >= 3 mm"] = {"traces": len(big), "found_pct": round(100 * np.mean([r["exact"] for r in big]), 1),
                               "dz_within_1mm_pct": round(100 * np.mean([abs(e) <= 1.0 for e in err]), 1) if err else None}
    return out


if __name__ == "__main__":
    main()
