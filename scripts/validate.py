"""Regenerate docs/validation.md from the model and the measurement files.

    python scripts/validate.py [--measurements docs/measurements] [--paper docs/figures/paper]

Computed here (seconds): pre-sag, dropper lengths and elasticity of span 5 of en50318.
Read from measurement files written by the other scripts (each names its command and machine):
bench_cuda.json / bench_cpu.json (scripts/bench_engine.py), reference_en50318.json
(scripts/reference_runs.py), convergence.json (scripts/convergence.py), detector_*.json
(scripts/evaluate_detector.py), the paper's findings (scripts/reproduce_paper.py).
A missing file leaves its section saying so.
"""
import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.analysis import STAT_KEYS  # noqa: E402
from oclwarp.reports import shape_report  # noqa: E402
from oclwarp.statics import BENCHMARK_ELASTICITY_MM_PER_N  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.statics import elasticity  # noqa: E402
from oclwarp.tcud import solve_shape  # noqa: E402

STATS = STAT_KEYS
CONV = tuple(k for k in STATS if k != "contact_loss_pct")  # what scripts/convergence.py compares


def _load(path):
    p = Path(path)
    return json.loads(p.read_text()) if p.exists() else None


def _table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def paper_section(ps) -> list:
    """The paper's findings checked per sensitivity (scripts/paper_study.py report)."""
    keys = [f"{d}:{dz:+g}" for d in (1, 9) for dz in (-10.0, -5.0, 5.0, 10.0)]
    sens = ps["sensitivities"]
    yes = lambda b: "yes" if b else "no"
    elem = sens["baseline"].get("element_m")
    md = [f"`scripts/paper_study.py run --device cuda:0` on the H200, float64, {elem} m elements (the default "
          "when it ran; 0.22 m and 0.25 m agree within the convergence figures above), d = -10, -5, "
          "+5, +10 mm at each of the nine droppers plus the healthy line, one batch per sensitivity; "
          "`report` on this CPU. d = -10 mm is infeasible at droppers 2-8 in every case (those droppers would "
          "have to push), as the paper's own constraint implies. Local peak: the largest 20 Hz (or 10 Hz) force "
          "within one dropper interval of the defective dropper, minus the healthy line's there.", "",
          "Change of the local peak (N) at the first and last dropper:", "",
          _table(["sensitivity"] + keys, [(name, *(f"{s['findings']['first_last_peak_change_N'][k]:+.1f}"
                                                   for k in keys)) for name, s in sens.items()]), "",
          "The paper's findings, per sensitivity (reproduced: yes / no):", "",
          _table(["sensitivity", "std change max", "peak rises as dropper 1 and 9 are lowered",
                  "first or last dropper raises it most (d = -5)", "reverse sag lowers it at 1 and 9",
                  "mean offset of the peak (m)"],
                 [(name, f"{s['findings']['std_change_max_pct']:.1f} %",
                   yes(s["findings"]["peak_rises_as_first_last_lowered"]),
                   yes(s["findings"]["first_or_last_rise_most_at_minus5"]),
                   yes(s["findings"]["reverse_sag_lowers_first_last"]),
                   f"{s['findings']['mean_peak_offset_m']:+.2f}") for name, s in sens.items()]), ""]
    st = ps.get("dropper_statics")
    if st:
        by = {(r["dropper"], r["dz_mm"]): r for r in st if not r.get("infeasible")}
        cell = lambda d, dz: (f"{by[(d, dz)]['tension_N']:.0f} / {by[(d, dz)]['slack_at_force_N']:.0f}"
                              if (d, dz) in by else "infeasible")
        md += ["The defective dropper's static tension and the upward static force at its contact-wire point "
               "at which it goes slack (N, tension / slack force; `report --statics`, nonlinear statics):", "",
               _table(["dropper", "healthy", "d = -10 mm", "d = -5 mm", "d = +5 mm", "d = +10 mm"],
                      [(d, *(cell(d, dz) for dz in (0.0, -10.0, -5.0, 5.0, 10.0))) for d in range(1, 10)]), ""]
        rows = {(r["dropper"], r["dz_mm"]): r for r in sens["baseline"]["rows"][1:]}
        peak = lambda d, dz: rows[(d, dz)]["local_peak_N"]  # noqa: E731
        healthy1, healthy9 = rows[(1, -5.0)]["healthy_local_peak_N"], rows[(9, -5.0)]["healthy_local_peak_N"]
        md += ["**Why the first and last droppers disagree with the paper.** In the baseline the healthy line's "
               f"local peak at dropper 1 is {healthy1:.0f} N and at dropper 9 {healthy9:.0f} N (20 Hz), while the "
               f"healthy dropper there goes slack at a static force of {by[(1, 0.0)]['slack_at_force_N']:.0f} N. "
               f"Lowering the point by 5 and 10 mm takes its preload from {by[(1, 0.0)]['tension_N']:.0f} N to "
               f"{by[(1, -5.0)]['tension_N']:.0f} and {by[(1, -10.0)]['tension_N']:.0f} N and its slack force to "
               f"{by[(1, -5.0)]['slack_at_force_N']:.0f} and {by[(1, -10.0)]['slack_at_force_N']:.0f} N, far below "
               "the force the pantograph brings, so the dropper must go slack as the pantograph passes (judged from "
               "the statics; the runs do not record dropper tensions), the point gives way, and the local peak "
               "falls "
               f"(dropper 1: {peak(1, -5.0):.0f} and {peak(1, -10.0):.0f} N). Raising the point does the opposite "
               f"(slack forces {by[(1, 5.0)]['slack_at_force_N']:.0f} and {by[(1, 10.0)]['slack_at_force_N']:.0f} "
               f"N; peaks {peak(1, 5.0):.0f} and {peak(1, 10.0):.0f} N). With droppers that may push (the "
               "bilateral sensitivity) the lowered point stays held, the head meets a stiff dip, and "
               "the local peak at dropper 1 rises with |d| as the paper reports (+"
               f"{sens['bilateral droppers']['findings']['first_last_peak_change_N']['1:-5']:.0f} and +"
               f"{sens['bilateral droppers']['findings']['first_last_peak_change_N']['1:-10']:.0f} N at -5 and -10 mm), "
               "though not at dropper 9. No other sensitivity (10 Hz, element length, 300-350 km/h, 20 kN) turns "
               "the sign at both droppers. So the paper's first-and-last-dropper findings appear in this model "
               "only if the defective dropper keeps pulling while the pantograph passes; with the paper's own "
               "slack law (its Eq. 4) they reverse. The std finding (a defect hardly moves the std: at most "
               f"{max(q['findings']['std_change_max_pct'] for q in sens.values()):.1f} % here) is reproduced in "
               "every case. No model data were tuned.", ""]
    return md


def train_section(meas) -> list:
    """Two pantographs against the reference (scripts/reference_runs.py --pantographs 2)."""
    rows = _load(meas / "reference_train.json")
    md = ["## Two pantographs against the implicit reference", ""]
    if not rows:
        return md + ["(not measured: `scripts/reference_runs.py --pantographs 2`)", ""]
    r0 = rows[0]
    md += [f"`scripts/reference_runs.py --model {r0['model']} --spans 3 --element-m {r0['element_m']:g} --speeds "
           f"{r0['speed_kmh']:g} --pantographs 2 --spacing {rows[1]['distance_m']:g} --section "
           f"{r0['section_m'][0]:g} {r0['section_m'][1]:g}` on this CPU: a train of two pantographs "
           f"{rows[1]['distance_m']:g} m apart, the trailing one in the leading one's waves, on 3 spans of "
           f"{r0['element_m']:g} m elements; the reference at dt = {r0['reference_dt_s']:.3g} s "
           "(`tests/test_train.py` holds 2 % and a correlation of 0.99 for each pantograph).", "",
           _table(["pantograph", "statistic", "engine", "reference", "difference"],
                  [("leading" if r["pantograph"] == 1 else f"{r['distance_m']:g} m behind", k, f"{r['engine'][k]:.2f}",
                    f"{r['reference'][k]:.2f}", f"{100 * r['rel_diff'][k]:+.3f} %")
                   for r in rows for k in STATS if k in r["rel_diff"]]), "",
           "Correlation of the 20 Hz traces over the section: " +
           ", ".join(f"pantograph {r['pantograph']} {r['corr_20Hz_section']:.5f}" for r in rows) + ".", ""]
    bt = _load(meas / "bench_train_cpu.json")
    if bt and bt.get("second_pantograph"):
        one, two = bt["second_pantograph"][0]["one"], bt["second_pantograph"][0]["two"]
        md += ["**seed18 at 320 km/h, two pantographs 200 m apart** (default 0.22 m mesh, float64, central section "
               "440-550 m; `scripts/bench_train.py --device cpu`, this CPU), against the single pantograph:", "",
               _table(["run", "pantograph"] + list(STATS),
                      [("one pantograph", "alone", *(f"{one['stats'][0][k]:.2f}" for k in STATS))] +
                      [("two, 200 m apart", "leading" if q == 0 else "200 m behind", *(f"{st[k]:.2f}" for k in STATS))
                       for q, st in enumerate(two["stats"])]), "",
               "The leading pantograph rides as it does alone (std within 0.6 %); the trailing one, in the "
               "leading one's waves, has here a smaller std and a higher minimum. How a trailing pantograph fares "
               "depends strongly on the spacing, the line and the mesh: on `en50318` at 320 km/h with 100 m (the "
               "study below, design line) the trailing one's std is 11 % above the leading one's on the default "
               "mesh and 31 % above, with contact loss, on 0.5 m elements, and at 200 m "
               "and 300 km/h on the 1 m mesh (`tests/test_train.py`'s isolation case) 68 % above. Both solvers "
               "agree on such a trailing pantograph (the table above), so it is what the model says; the paper "
               "has no result for several pantographs to compare with.", ""]
    return md


def irregularity_section(meas) -> list:
    """The irregularity study (scripts/irregularity_study.py), its table and figure."""
    import importlib.util

    md = ["## A study: contact force against the contact wire's irregularity, one and two pantographs", ""]
    for name in ("irregularity_en50318.json",):
        r = _load(meas / name)
        if not r:
            return md + ["(not run: `scripts/irregularity_study.py`)", ""]
        spec = importlib.util.spec_from_file_location("irregularity_study", Path(__file__).with_name("irregularity_study.py"))
        study = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(study)
        where = "this CPU" if r["device"] == "cpu" else r.get("machine", r["device"])
        md += [f"`scripts/irregularity_study.py --model {r['model']} --std-mm {' '.join(f'{x:g}' for x in r['std_mm'])} "
               f"--lines {r['lines']} --corr-m {r['corr_m']:g} --pantographs 1 2 --spacing {r['spacing_m']:g}"
               + (f" --element-m {r['element_m']:g}" if r["element_m"] != 0.22 else "") + f"` on {where}: "
               f"{r['element_m']:g} m elements, section {r['section_m'][0]:g}-{r['section_m'][1]:g} m, "
               f"{', '.join(f'{v:g}' for v in r['speeds_kmh'])} km/h. The contact wire is off its design height at "
               f"every dropper by a seeded Gaussian line of the given standard deviation with exponential correlation "
               f"over {r['corr_m']:g} m (`oclwarp.irregularity.random_line`, lines (seed, i)), built into the TCUD "
               f"targets; the same {r['lines']} lines at every speed and train (0 mm: the design line). Lines a TCUD "
               "solve cannot build (a dropper would push) are left out: " +
               ", ".join(f"{k} mm: {v}" for k, v in r["infeasible_lines"].items()) + " of each. Two pantographs: "
               f"{r['spacing_m']:g} m apart (a 550 m line holds that train with two spans of lead before the central "
               "section; 200 m does not fit it, `seed18` below). Mean over the lines, the lowest and highest line "
               "in brackets.", "",
               study.markdown(r["summary"]), "",
               f"![contact force against irregularity](figures/{Path(name).stem}.png)", ""]
        row = {(x["pantographs"], x["speed_kmh"], x["std_mm"], x["pantograph"]): x for x in r["summary"]}
        lo, hi = min(r["std_mm"]), max(r["std_mm"])
        said = []
        for v in r["speeds_kmh"]:
            a, b = row.get((1, v, lo, 1)), row.get((1, v, hi, 1))
            t, l2 = row.get((2, v, lo, 2)), row.get((2, v, lo, 1))
            if a and b and t and l2:
                said.append(f"at {v:g} km/h one pantograph's std rises from {a['std_N']['mean']:.1f} N ({lo:g} mm) to "
                            f"{b['std_N']['mean']:.1f} N ({hi:g} mm, lines {b['std_N']['lo']:.1f} to "
                            f"{b['std_N']['hi']:.1f}), its maximum from {a['max_N']['mean']:.0f} to "
                            f"{b['max_N']['mean']:.0f} N and its minimum falls from {a['min_N']['mean']:.0f} to "
                            f"{b['min_N']['mean']:.0f} N; on the design line the train's trailing pantograph has a std "
                            f"{100 * (t['std_N']['mean'] / l2['std_N']['mean'] - 1):.0f} % above the leading one's")
        if said:
            md += ["What it shows: " + "; ".join(said) + ". The irregularity moves the maximum and the minimum "
                   "more than the std (relative to their values; likely, not shown here: local peaks at a line's "
                   "lowest droppers); the train's leading pantograph rides as a single one does, within the spread "
                   "of the lines.", ""]
    f = _load(meas / "irregularity_feasibility_en50318.json")
    if f:
        corrs = sorted({x["corr_m"] for x in f["rows"]})
        stds = sorted({x["std_mm"] for x in f["rows"]})
        cell = {(x["corr_m"], x["std_mm"]): f"{x['buildable']}/{x['lines']}" for x in f["rows"]}
        md += ["Why the correlation length is two spans: a random line with a short correlation length soon asks "
               "a dropper to push (most often the second dropper of a span, next to the support, which carries "
               "little). Lines a TCUD solve can build of those drawn (`scripts/irregularity_study.py --feasibility "
               + " ".join(f"{c:g}" for c in corrs) + f" --lines {f['rows'][0]['lines']}`, {f['element_m']:g} m "
               "elements, this CPU):", "",
               _table(["correlation (m)"] + [f"{s:g} mm" for s in stds],
                      [(f"{c:g}", *(cell.get((c, s), "-") for s in stds)) for c in corrs]), ""]
    return md


IDENTIFY_METHOD = (
    '`oclwarp identify` answers which dropper is off and by how much from the contact force alone, on'
    ' a line the model does not know exactly (`oclwarp/identify.py`). The design line and its '
    'sensitivities are simulated by the batch engine, each stage one batch shared by every trace: (A)'
    ' the healthy line at speeds 0, +-1, +-2, +-3 % about the reported one and one set force 5 % '
    "higher, the speed that fits best to a parabola's minimum; (B) at that speed rounded to 1 km/h "
    '(traces within a km/h share these lines; the speed column takes up the rest), the healthy line '
    'and its sensitivities to speed (+-0.5 %), set force (+5 %), each non-zero mass, stiffness and '
    "damping of the pantograph (+10 %) and each wire's tension (+3 %, the line's own TCUD shape), and"
    ' every dropper of the window and one interval either side lowered and raised by 4 mm (the lower '
    "probe short of where it would go slack), each dropper's effect a quadratic in dz between its "
    'probes and a straight line beyond them; (C) a joint fit without the engine: every probed '
    "dropper's dz at once, with the line's normal irregularity as their prior (a Gaussian line of "
    '`--irregularity-mm` 1.5 mm rms correlated as exp(-dx / 20 m), plus 0.5 mm at each dropper '
    "alone), the set force free, the speed about the reported one (1 % rms), the pantograph's data "
    "(10 % rms) and the tensions (3 % rms) as nuisances with priors (a wire's tension and the speed "
    "move the force alike, through the ratio of the speed to the wire's wave speed: the speed's prior"
    ' tells them apart). A defect is a dropper with a free dz of its own on top of the irregularity; '
    'defects are added one at a time (the one that lowers the objective most) while the drop exceeds '
    '12, about the 99 % point of the largest of nine chi-square(1) drops; each decision is an F-test,'
    ' the noise judged on the residual of the fit with the new defect. (D) The identified line (every'
    " dropper at its fitted height, the speed, the pantograph's data and the tensions as fitted, "
    'rounded to 0.25 km/h, 1 % and 1 %) is simulated and the fit repeated about it, three times: a '
    "wire's tension moves the force far from linearly over +-3 %, which the columns of (B) alone "
    'would leave as model error. Where the fit about the design leaves a band noise over twice the '
    "white noise's (in variance: the model errs), the droppers that the first identified line moves "
    '(2 mm or more off the design, or within a probe step of slack, and the droppers beside them) are'
    ' probed again about it (4 mm either side of the fitted dz) and their quadratics taken there: a '
    'dropper lowered towards slack, or one an irregular line leaves carrying little, does not act as '
    "the design's quadratic says, and one identified line mends only one direction of it; a dropper "
    'left near its design height acts as its design quadratic says. The comparison: both forces on '
    'one 0.1 m grid of position, low-passed at 20 Hz of the reported speed, over the section, one '
    "dropper interval before it and half of one after it. The noise of the band is the residual's "
    'own: its variance per grid sample and its correlation length (the integrated autocorrelation, at'
    " least the band's own for white noise), floored at 0.5 N, so model error that is larger or more "
    "coloured than the white noise counts for what it is. dz is the defect's departure from the "
    "irregularity the fit finds about it, dz_sigma from the fit's curvature with the prior's "
    "uncertainty of that irregularity in it; confidence: one minus the chance (over the section's "
    'candidates) that noise and irregularity alone lower the objective that much.')

IDENTIFY_ASSUMES = (
    "What the method assumes about the line: its design (span, droppers, wires, heights) is known and the "
    "defects are departures at single droppers; the rest of the line departs from the design as a smooth "
    "Gaussian line of the prior's size (1.5 mm rms over 20 m, 0.5 mm per dropper): a line more irregular "
    "than its prior says raises false alarms, and a defect smaller than about three times the prior's "
    "conditional spread at one dropper (about 1 mm for the default) is taken for irregularity; the "
    "pantograph's data are right to about 10 % and the tensions to about 3 %; the model error left after "
    "those nuisances is stationary along the section (it sets the noise the decisions stand on); the droppers "
    "more than one interval outside the window are at the design (their irregularity is model error to the "
    "fit, below); the wires bend as the identifier's model says (the `beams` condition: a cable identifier "
    "on a line of beams); positions are exact (registered at the masts), the speed is constant over the "
    "section and the reported speed right to about 1 %. And the trace's run began where the identifier's lines "
    "begin, `lead_spans` (3) spans before the section, from the line at rest: the section's force depends on "
    "where the run started by far more than the noise (below, `start_reach.py`), and every synthetic trace here "
    "starts there.")

IDENTIFY_TRACES = (
    "The synthetic traces (`scripts/evaluate_identify.py`): the engine's run of the true line at 320 km/h "
    "(float64) with the set force off by up to +-3 % (uniform), 5 N rms white noise on the 1 kHz samples, and "
    "a reported speed 1 % off (sign at random) with the trace's time axis rebuilt from it. The identifier is "
    "not told the defect, the speed, the force or how the line differs. Found exactly: the set of droppers "
    "found equals the true one (irregularity is no defect). dz error: found minus true. The threshold is a "
    "chi-square quantile and the prior an assumption about lines, neither fitted to these sets.")

MISMATCH_INTRO = (
    'Each condition: 6-span `en50318`, the default mesh (0.22 m) for the identifier, the reported set'
    ' (span 4, its droppers at dz -7, -5, -4, -3, +3, +4, +5, +7 mm, four per dropper, and 20 healthy'
    " traces), on the H100 of 2026-12-22 (`sh scripts/gpu_round.sh OUT '' mismatch`). Every row ran "
    'the code as it is (the probes again only for the droppers the identified line moves, the probes '
    'at the speed rounded to 1 km/h): exact, irregularity, pantograph, coloured and combined at '
    'f8a5f18 (exact alone with 15 workers, irregularity and combined two at once with 7 each '
    '(`JOBS=2`), pantograph and coloured two at once with 7 each), tension, fine and beams at '
    "a38da6d, whose identification is f8a5f18's (three at once with 5 workers each, `JOBS=3`); overlap "
    "on an H200 of 2026-12-24 at 4e45a0f's identification, alone with 15 workers (`CONDITIONS=overlap "
    "sh scripts/gpu_round.sh OUT '' mismatch`). "
    'Against the code before those two changes (every fitted dropper probed again, the probes at the '
    'speed rounded to 0.25 km/h; 0cb44d0, 2726d20 and 7e2e912, which identify alike) on the same '
    'traces they find the same droppers in every case of exact, irregularity, pantograph and '
    "coloured; in 53 of tension's 55 (now found exactly: span 4 dropper 5 at +3 mm and dropper 8 at "
    "+4 mm), 55 of fine's 56 (now missed: dropper 5 at +3 mm), 55 of beams' 56 (now found exactly: "
    "dropper 1 at -4 mm) and 50 of combined's 55 (now found exactly: span 4 dropper 2 at -5 mm and "
    'dropper 9 at -4 mm, and nothing where dropper 1 at +3 mm had a false one at span 3 dropper 5; '
    'now missed: dropper 6 at -5 mm and dropper 8 at +4 mm), with dz errors within about a sigma of '
    'the earlier ones either way, at 18-27 % of the lines.')

MISMATCH_EARLIER_LINES = (
    'The same conditions on the earlier code: exact 1775 lines, irregularity 2972, pantograph 2292, '
    'tension 3166, fine 2991, coloured 2875, combined 3445, beams 2987.')

BEAMS_TEXT = (
    'Beams: the misses are 5 mm defects whose drops stay under the threshold; the identifier on '
    'cables leaves a band noise of 5.5-7.1 N on a line of beams, against 1.0-2.7 N on its own line. '
    'The bending is no nuisance a cable identifier can fit as it fits a tension: on 6-span `en50318` '
    '(default mesh, 320 km/h, the band identify compares over 110-220 m; `scripts/beams_study.py '
    "--device cpu --parts band`, this CPU, `measurements/beams_band_cpu.json`) the wires' bending at "
    "0.5, 1 and 1.5 times the benchmark's EI moves the band from the cables' by 4.46, 6.39 and 7.02 N"
    " rms: 1.43 and 1.57 times the half's change, not 2 and 3, and of other shapes (correlations "
    '0.67-0.91 between them), so one column scaled by a fitted factor leaves most of it. A line of '
    "beams is identified with an identifier on beams (en50318's default).")

OVERLAP_TEXT = (
    '10-span `en50318` as two tension sections of 6 spans joined by a 2-span overlap (supports 4-6, '
    "220-330 m), 1.0 m elements, the overlap's two spans searched, 5 N of white noise and the speed "
    'reported 0.5 % high; 2026-12-22, this CPU, two processes. Over an overlap each span has two '
    "contact wires, and a span's droppers are numbered by wire (1-9 the first section's, 10-18 the "
    "second's). Three traces identified together (the healthy line, span 5 dropper 4 raised 7 mm, "
    'span 6 dropper 5 lowered 7 mm; 401 s): the healthy line gave no defect; span 5 dropper 4 (the '
    "first section's wire, in running) was found alone at +6.61 mm (sigma 1.01 mm); span 6 dropper 5 "
    "gave nothing: it hangs on the first section's wire where that wire rises out of running, which "
    'the pantograph does not touch. The identifier says so (the trace of span 5 dropper 4 alone '
    'again, 391 s and 115 lines; '
    '`tests/test_identify.py::test_over_an_overlap_the_wire_out_of_running_is_unseen`, marked slow): '
    "each candidate's `detectable_dz_mm` (the smallest defect there that would be found, to first "
    'order sqrt(threshold) times its dz_sigma) is 2.75-4.0 mm for every dropper of a wire in running '
    "(4.85 mm at span 6 dropper 1, by the overlap's middle), and 37-534 mm for span 5 droppers 10-16 "
    'and span 6 droppers 2-9, which `unseen` lists: a defect there passes unnoticed whatever its size'
    " within the search's 12 mm.")

OVERLAP_CHECK_TEXT = (
    "`evaluate_identify.py --condition overlap` puts the central section of the evaluation's line on "
    'such an overlap (truth and identifier alike, `overlap_line`; the reported set searches the wire '
    "in running over the overlap's second span, droppers 10-18). A first check: 6-span `en50318` at "
    '1.0 m elements, one healthy trace and span 4 dropper 14 raised 7 mm (this CPU, beside the test '
    'suite, 309 s, 108 lines; 5ff3dd4, `measurements/identify/overlap_condition_check_cpu.json`): the'
    ' healthy trace clean, the defect found alone at +6.36 +- 0.96 mm, and span 3 droppers 10-16 and '
    'span 4 droppers 2-9 (the wires out of running) unseen in both. The condition on the default mesh '
    'is a row of the table above (the H200); the evaluations below ran on this CPU at 1.0 m.')

SAME_NOW_TEXT = (
    'The code as it is (the refinements at the fitted nuisances, the probes again for the droppers '
    'the identified line moves, the probes at the speed rounded to 1 km/h; f8a5f18, H100, '
    "`SAME_SETS='reported tuning' SAME_WORKERS=4 sh scripts/gpu_round.sh OUT '' same`, the four sets "
    'at once with 4 workers each): en50318 reported 100.0 % of its 10 defects of 5 mm and more found '
    'exactly, their dz within 0.503 mm, 36.8 s for 21 sections (314 lines, 15.0 a section); en50318 '
    'tuning 100.0 % of 10, 0.661 mm, 42.4 s (317 lines, 15.1 a section); seed18 reported 100.0 % of '
    '10, 0.731 mm, 45.7 s (255 lines, 12.1 a section); seed18 tuning 100.0 % of 10, 0.671 mm, 46.6 s '
    '(297 lines, 14.1 a section); no false defect on any healthy trace. On one core of this CPU each '
    'en50318 set alike case for case, every dz to 0.001 mm and the same lines (reported 1604 s, '
    'tuning 1632 s, `evaluate_identify.py --set SET --element-m 0.5 --healthy 6 --dz-per-dropper 2 '
    '--device cpu --workers 1`, the two sets at once, one on each core; '
    '`measurements/identify/same_en50318_{reported,tuning}_05_cpu_f8a5f18.json`). The code before the'
    ' two changes (every fitted dropper probed again, the probes at the speed rounded to 0.25 km/h): '
    'en50318 reported (one core of this CPU, df12081, and the H100, 0cb44d0, case for case alike) '
    '100.0 % of 10, 0.655 mm, 1060 lines (50.5 a section); seed18 reported (H100, 0cb44d0) 100.0 % of'
    ' 10, 1.068 mm, 893 lines (42.5 a section); the tuning sets were not run on that code.')

CONDITION_TEXT = {
    "exact": "the identifier's own line and mesh",
    "irregularity": "every dropper's height off (1.5 mm rms, correlated over 20 m, each trace its own)",
    "pantograph": "each mass, stiffness and damping of the pantograph off by up to +-10 %",
    "tension": "contact wire and messenger tension +-3 % (opposite signs)",
    "fine": "the truth on half the identifier's element length",
    "coloured": "3 N rms of 0-20 Hz noise besides the white",
    "combined": "all of the above at once",
    "beams": "the true wires as beams (EI 195 and 131.7 N m^2), the identifier's pure cables (not in combined)",
    "overlap": "the central section on a 2-span overlap, truth and identifier alike (not in combined)",
    "start": "the truth's run started a span after the identifier's lines (not in combined)",
}


def _found_text(found) -> str:
    return ", ".join(f"span {f['span']} dropper {f['dropper']} at {f['dz_mm']:+.2f} +- {f['dz_sigma_mm']:.2f} mm"
                     for f in found) or "nothing"


def _true_text(defects) -> str:
    return ", ".join(f"span {s} dropper {d} at {dz:+g} mm" for s, d, dz in defects) or "healthy"


def _overlap_full(d) -> list:
    """The overlap condition on the CPU at 1.0 m with the evaluation's full set (20 healthy traces,
    four dz a dropper), and the same traces before blind droppers were left out of the search."""
    ov, old = (_load(d / f"overlap_en50318_6spans_10_cpu_20healthy{tag}.json") for tag in ("", "_b01461d"))
    if not ov:
        return []
    md = ["The overlap condition with the evaluation's whole set, still at 1.0 m elements on this CPU (its droppers "
          "10-18 at dz -7, -5, -4, -3, +3, +4, +5, +7 mm, four a dropper, and 20 healthy traces, two processes; "
          f"{ov.get('commit') or '?'}; `evaluate_identify.py --model en50318 --spans 6 --element-m 1.0 --set reported "
          "--condition overlap --healthy 20 --dz-mm -7 -5 -4 -3 3 4 5 7 --dz-per-dropper 4 --device cpu --workers 2`; "
          f"{ov['identify_s']:.0f} s for {ov['traces']} traces, {ov['lines_simulated']} lines):", "",
          _table(IDENTIFY_HEAD, [_identify_row(f"overlap: {CONDITION_TEXT['overlap']}", ov)]), ""]
    if old:
        pairs = [(a, b) for a, b in zip(old["cases"], ov["cases"])
                 if [(f["span"], f["dropper"]) for f in a["found"]] != [(f["span"], f["dropper"]) for f in b["found"]]]
        dropped_unseen = all((f["span"], f["dropper"]) in {tuple(u) for u in b.get("unseen", [])}
                             for a, b in pairs for f in a["found"]
                             if (f["span"], f["dropper"]) not in {(g["span"], g["dropper"]) for g in b["found"]})
        md += [f"The same traces at {old.get('commit')}, before the search left out the droppers it cannot see: "
               + f"{old['summary']['healthy']['false_defects']} of {old['summary']['healthy']['traces']} healthy traces "
               f"with a false defect, {old['summary']['|dz| >= 5 mm']['found_pct']} % of abs(dz) >= 5 mm found exactly. "
               "The cases that differ: " + "; ".join(
                   f"{_true_text(a['defects_true'])}: {_found_text(a['found'])}, now {_found_text(b['found'])}"
                   for a, b in pairs)
               + (". Each dropped finding was at a dropper the trace cannot see (listed unseen)." if dropped_unseen
                  else "."), ""]
    return md


def _identify_row(name, r):
    s = r["summary"]
    h = s["healthy"]
    five = s.get("|dz| >= 5 mm", {})
    sig = s.get("sigma_coverage", {})
    byz = s.get("found_pct by |dz| mm", {})
    lim = s.get("detection_limit_mm")
    return (name, f"{h['false_defects']} of {h['traces']}", f"{five.get('found_pct', '-')} % of {five.get('traces', 0)}",
            "-" if five.get("dz_error_mm_max_abs") is None else five["dz_error_mm_max_abs"],
            "-" if lim is None else f"{lim:g} mm",
            ", ".join(f"{z}: {v:g} %" for z, v in byz.items()),
            f"{sig.get('within_1_sigma_pct', '-')} % / {sig.get('within_3_sigma_pct', '-')} %")


IDENTIFY_HEAD = ("condition", "healthy traces with a false defect", "abs(dz) >= 5 mm found exactly",
                 "its dz error max (mm)", "detection limit (90 %)", "found exactly by abs(dz) (mm)",
                 "dz within 1 / 3 sigma")


def _conditions(d, name):
    """(condition, file's record) for each condition whose file (name with {c}) exists."""
    rows = [(c, _load(d / name.format(c=c))) for c in CONDITION_TEXT]
    return [(c, r) for c, r in rows if r]


def _default_mesh_conditions(d) -> list:
    """The mismatch conditions on the default mesh: each condition's H100 file, else its H200 file,
    the card in the record's "card"."""
    rows = []
    for c in CONDITION_TEXT:
        for card in ("H100", "H200"):
            r = _load(d / f"mismatch_en50318_6spans_default_{card.lower()}_{c}.json")
            if r:
                rows.append((c, dict(r, card=card)))
                break
    return rows


START_GPU_FILE = "mismatch_en50318_6spans_default_h200_exact_start_0ef2e65.json"  # the start condition, default mesh


def _unmeasured(rows, d) -> str:
    left = [c for c in CONDITION_TEXT if c not in dict(rows)]
    elsewhere = " (above, under where the trace's run started)" if "start" in left and _load(
        d / START_GPU_FILE) else ""
    return ("conditions " + ", ".join(left) + ": not in this table" + elsewhere) if left else \
        "every condition measured"


def _height_error(r):
    v = r["summary"].get("|dz| >= 5 mm", {}).get("height_error_mm_max_abs")
    return "-" if v is None else v


def _combined_misses(r) -> str:
    """Where the combined condition misses: each |dz| >= 5 mm defect not found exactly, and the
    largest dz errors, with the dropper's true departure beside them."""
    big = [k for k in r["cases"] if len(k["defects_true"]) == 1 and abs(k["defects_true"][0][2]) >= 5]
    miss = [k for k in big if not k["exact"]]
    worst = sorted((k for k in big if k["exact"]), key=lambda k: -abs(k["dz_error_mm"][0]))[:3]
    fmt = lambda k: (f"span {k['defects_true'][0][0]} dropper {k['defects_true'][0][1]} at "  # noqa: E731
                     f"{k['defects_true'][0][2]:+g} mm (its true departure {k['departure_true_mm'][0]:+.1f} mm"
                     + (f", {k['dz_known_neighbours_mm'][0]:+.1f} mm from what its neighbours tell"
                        if k.get("dz_known_neighbours_mm") else "") + ")")
    drop = lambda k: (f"; its drop {k['top_drop']:g} against the threshold of 12"  # noqa: E731
                      if k.get("top_candidate") == k["defects_true"][0][:2] and k.get("top_drop", 0) > 8 else "")
    missed = "; ".join(
        fmt(k)[:-1] + drop(k) + ")" + (", found " + ", ".join(f"{f['span']}/{f['dropper']}" for f in k["found"])
                                      if k["found"] else ", nothing found")
        for k in miss)
    return ("Combined: " + (f"not found exactly {missed}" if miss else "every one found exactly")
            + ". Largest dz errors: " + "; ".join(
        fmt(k) + f" found at {k['found'][0]['dz_mm']:+.2f} mm, its height at {k['found'][0]['height_dz_mm']:+.2f} mm"
        for k in worst) + ".")


def _floor(rows) -> list:
    """The dz error's floor on the irregular conditions: one told every other dropper's true height."""
    from scipy.stats import norm

    floor = [(c, r["summary"]["|dz| >= 5 mm"]) for c, r in rows
             if "dz_error_known_neighbours_mm_max_abs" in r["summary"].get("|dz| >= 5 mm", {})]
    if not floor:
        return []
    n = max(f["traces"] for _, f in floor)
    from oclwarp.irregularity import dropper_points, given_the_others

    x = [p[2] for p in dropper_points(load_model("en50318", 6).catenary)]
    # the conditional spread at one dropper of evaluate_identify's line (1.5 mm rms, 20 m), mm
    spread = round(1e3 * float(np.median(given_the_others(x, np.zeros(len(x)), 1.5e-3, 20.0)[1])), 2)
    median_max = spread * norm.ppf((1 + 0.5 ** (1 / n)) / 2)
    return ["The floor under the dz error on an irregular line: a dropper's own irregularity is told from a "
            "defect there only as far as its neighbours' heights tell it (`irregularity.given_the_others`: "
            f"{spread} mm rms at one en50318 dropper, whatever measures them). One told every other dropper's "
            "true height would have been off by up to "
            + ", ".join(f"{f['dz_error_known_neighbours_mm_max_abs']} mm ({c})" for c, f in floor)
            + f" on these sets' defects of 5 mm and more; the largest of {n} such errors is {median_max:.2f} mm "
            "or more in half of all sets. A dz within 1.5 mm of the defect in every case is under that floor: "
            "the reported dz_sigma, which carries the prior's spread, is the bound that holds (within 1 / 3 "
            "sigma in the table).", ""]


def _sigmas(rows) -> list:
    """The found defects' dz_sigma against their dz errors (abs(dz) >= 5 mm), by condition."""
    sig, rms, count = {}, {}, {}
    for c, r in rows:
        e, s = [], []
        for k in r["cases"]:
            t = k["defects_true"]
            if len(t) != 1 or abs(t[0][2]) < 5:
                continue
            for f in k["found"]:
                if [f["span"], f["dropper"]] == t[0][:2]:
                    e.append(f["dz_mm"] - t[0][2])
                    s.append(f["dz_sigma_mm"])
        if e:
            sig[c], rms[c] = (float(np.mean(s)), float(np.min(s))), float(np.sqrt(np.mean(np.square(e))))
            count[c] = len(e)
    if not sig:
        return []
    by = sorted(rms, key=rms.get)
    col = dict(rows).get("coloured")
    out = (f"The dz errors against their sigmas (the found defects of 5 mm and more, the table's runs): dz_sigma "
           f"{min(m for m, _ in sig.values()):.2f}-{max(m for m, _ in sig.values()):.2f} mm on average by condition "
           f"and never under {min(lo for c, (_, lo) in sig.items() if c != 'overlap'):.2f} mm "
           "(the prior's conditional spread at one dropper"
           + (f"; over the overlap down to {sig['overlap'][1]:.2f} mm: its spans carry the droppers of both wires, "
              "and the prior, a line along x, ties each to more neighbours" if "overlap" in sig else "")
           + "); the "
           f"rms dz error {rms[by[0]]:.2f} mm ({by[0]}), " + ", ".join(f"{rms[c]:.2f} ({c})" for c in by[1:]) + ".")
    if col and "coloured" in rms:
        from scipy.stats import norm

        n = count["coloured"]
        # the expected largest of n Gaussian errors' magnitudes, in rms units (a quadrature of its density)
        z = np.linspace(0.0, 8.0, 8001)
        cdf = (2 * norm.cdf(z) - 1) ** n
        e_max = float(np.trapezoid(1.0 - cdf, z))
        out += (" Coloured has no floor from the line: its errors are the in-band noise's own spread (3 N in the "
                f"band, about three times the white noise's), and over {n} defects an rms of {rms['coloured']:.2f} mm "
                "puts the "
                f"largest, in expectation, near {e_max * rms['coloured']:.1f} mm ({e_max:.2f} times the rms for {n} "
                f"Gaussian errors); it is {col['summary']['|dz| >= 5 mm']['dz_error_mm_max_abs']} mm, within the sigma "
                "that comes with it.")
    return [out, ""]


def _reach(d) -> list:
    """What the droppers beyond the fitted ones leave (scripts/irregularity_reach.py)."""
    runs = [(f, _load(d / f"irregularity_reach_{f}_cpu.json")) for f in ("default", "05")]
    runs = [(f, r) for f, r in runs if r]
    if not runs:
        return []
    part = lambda r, k: f"{min(x[k] for x in r['rows']):.1f}-{max(x[k] for x in r['rows']):.1f} N"  # noqa: E731
    return ["Why the irregular conditions leave a band noise of 2-5 N where the identifier's own line leaves 1-3: "
            "identify fits the droppers whose effect reaches its window (the window and one interval either "
            "side) and takes the others at the design. On the irregularity condition's healthy lines "
            "(`scripts/irregularity_reach.py`, this CPU, the reported section, seeds "
            + ", ".join(str(x["seed"]) for x in runs[0][1]["rows"]) + ") the irregularity moves the band by "
            + "; ".join(f"{part(r, 'effect_N')} rms at {r['element_m']:g} m elements, of which the droppers beyond "
                        f"the fitted ones leave {part(r, 'beyond_fitted_N')} (up to "
                        f"{max(max(x['beyond_fitted_by_5m_N']) for x in r['rows']):.1f} N over 5 m at the window's start, "
                        f"where the droppers before it still act), and {part(r, 'beyond_one_more_N')} with one interval "
                        "more fitted" for _, r in runs)
            + ": a wider reach takes little of it up (the far droppers act together, not as single droppers), and "
            "the fit judges what is left as noise, which shrinks every defect's drop against the fixed threshold.", ""]


def _cost(rows) -> str:
    return "; ".join(f"{c} {r['identify_s']:.0f} s for {r['traces']} sections ({r['lines_simulated']} lines)"
                     for c, r in rows)


def _start_reach(d) -> list:
    """Where the trace's run started (scripts/start_reach.py): the section's band against the run's
    start, under the model's damping and heavier, and a lone section whose trace started a span
    earlier than the identifier's lines."""
    r = _load(d / "start_reach_cpu.json")
    if not r:
        return ["### Where the trace's run started", "", "Not measured (`scripts/start_reach.py`).", ""]
    lead, damp, ident = r["lead"], r["damping"], r["identify"]
    against, nxt = lead["against_10_spans_lead_N"], lead["next_lead_N"]
    rows = [("20-span line (0.5 m), section over supports 10-12: the run started " + ", ".join(against)
             + " spans before it, against 10 (the line's first support)", ", ".join(f"{v:.1f}" for v in against.values())),
            ("the same, each start against the next (" + ", ".join(k.replace(" -> ", "-") for k in nxt) + " spans)",
             ", ".join(f"{v:.1f}" for v in nxt.values())),
            ("the same start before the section (2 or 4 spans), the 10-span line against the 20-span one",
             ", ".join(f"{v:.1f}" for v in lead["line_behind_the_start_N"].values()))]
    long = r.get("longlead")
    if long:
        la, ln, lp = long["against_24_spans_lead_N"], long["next_lead_N"], long["a_span_earlier_N"]
        rows += [("30-span line (0.5 m), section over supports 24-26: the run started " + ", ".join(la)
                  + " spans before it, against 24 (the line's first support)", ", ".join(f"{v:.1f}" for v in la.values())),
                 ("the same, each start against the next (" + ", ".join(k.replace(" -> ", "-") for k in ln) + " spans)",
                  ", ".join(f"{v:.1f}" for v in ln.values())),
                 ("the same runs (started " + ", ".join(lp) + " spans before), the section a span earlier "
                  "(supports 23-25) against it", ", ".join(f"{v:.1f}" for v in lp.values()))]
        rows += [(f"span 25 dropper 4's 4 mm probe against span 24 dropper 4's (each in its section's window), the run "
                  f"started {k} spans before: their difference (the probe itself)", f"{v['shifted_difference_N']:.1f} ({v['probe_N']:.1f})")
                 for k, v in long["probe_a_span_earlier"].items()]
    for name, v in list(damp.items())[1:]:
        rows.append((f"2 and 4 spans against 10 with {name}", f"{v['lead 2 against 10 N']:.1f}, {v['lead 4 against 10 N']:.1f}"))
    same, early = ident["trace started 3 spans before"], ident["trace started 4 spans before"]
    (sp, dr, dz, sig), = same["found"]
    top = early["top_candidates"][0]
    return ["### Where the trace's run started (this CPU)", "",
            "A run starts from the line at rest, the pantograph in static contact at its start; the start sets the "
            "line vibrating, and the model's Rayleigh damping (`en50318`: 0.0125 /s on the mass, 1e-4 s on the "
            "stiffness) hardly decays that vibration at the line's low frequencies: the force in a section still "
            f"carries it after ten spans. `scripts/start_reach.py --device {r['device']}` ({r['date'][:10]}, the tree "
            f"of {r['commit'].split()[0]}, `measurements/identify/start_reach_cpu.json`; 320 km/h, the healthy "
            "line's band as identify compares it, rms over the comparison window, whose band's own spread is "
            f"{lead['band_std_N']:.0f} N):", "",
            _table(["what differs", "band difference, N rms"], rows), "",
            "What it does to a lone section (scripts/time_identify.py's case at 1.0 m elements: span 6 dropper 4 "
            "lowered 5 mm, 5 N noise, the speed reported 1 % high): its trace's run started 3 spans before the "
            f"section, where the identifier's lines start, gives span {sp} dropper {dr} at {dz:+.2f} +- {sig:.2f} mm "
            f"with the band's noise judged {same['band_sigma_N']:.1f} N ({same['lines']} lines); the same trace's run "
            "started one span earlier, at the line's first support, gives "
            + ("no defect" if not early["found"] else "; ".join(f"span {f[0]} dropper {f[1]} at {f[2]:+.2f} mm" for f in early["found"]))
            + f": the band's noise is judged {early['band_sigma_N']:.1f} N and the largest candidate's drop is "
            f"{top[3]:g} ({early['lines']} lines)." + _start_default_mesh(r) + _start_from_entry(d) + " So the figures of this page hold for a trace whose run started "
            "where the identifier's lines start (`IdentifyOptions.lead_spans`, `--lead-spans`, 3 spans before the "
            "section by default, as every synthetic trace here). A measured trace's pantograph has run on this "
            "line since it entered the wire, and the vibration it meets in the section is that run's history: "
            "the lines must start where it entered (the section's spans from the first support of its tension "
            "section), or the identifier judges the difference model error of the size above and sees only "
            "defects far larger than these sets'. The 30-span rows say how far that history reaches: the band "
            "settles to about 2 N only when the run starts some 20 spans before the section, and the line then "
            "answers each span more alike (a span earlier the band differs by 3 N, a dropper's probe by 0.17 of "
            "itself, against 9 N and 0.36 four spans into the run), as sharing one span's probes with the next "
            "would need (docs/performance.md, the lines a section simulates). The start's vibration decays within "
            "a few spans where the line is damped as in the damping rows. The conditions below do not vary the "
            "start.", ""] + _start_band(r) + _start_condition(d)


def _start_default_mesh(r) -> str:
    """The same lone section on the default mesh (`start_reach.py --parts identify --identify-element-m 0.22`)."""
    q = r.get("identify_default_mesh")
    if not q:
        return ""
    same, early = q["trace started 3 spans before"], q["trace started 4 spans before"]
    found = lambda f: "; ".join(f"span {a} dropper {b} at {z:+.2f} +- {s:.2f} mm" for a, b, z, s in f) or "no defect"  # noqa: E731
    return (f" On the default mesh (0.22 m, `--identify-element-m 0.22`): {found(same['found'])}, the band's noise "
            f"{same['band_sigma_N']:.1f} N ({same['lines']} lines, {same['wall_s']:.0f} s), against {found(early['found'])}, "
            f"{early['band_sigma_N']:.1f} N ({early['lines']} lines, {early['wall_s']:.0f} s).")


def _start_band(r) -> list:
    """Whether another band would tell the start's vibration from a dropper's effect."""
    b = r.get("band")
    if not b:
        return []
    return ["Nor does another band tell the start's vibration from a dropper's effect (`start_reach.py --parts band`, "
            "the same 20-span line, a 4 mm probe of span 11's dropper 1 and 5 run from 10 spans before): high-passed "
            "besides the 20 Hz low-pass, the start's difference falls with the droppers' effects, "
            + "; ".join(f"{k}: the start (2, 4 spans against 10) {v['start 2 against 10 N']:.1f} and "
                        f"{v['start 4 against 10 N']:.1f} N, the probes {v['dropper 1 probe N']:.1f} and "
                        f"{v['dropper 5 probe N']:.1f} N" for k, v in b.items() if k in ("0-20 Hz", "4-20 Hz", "10-20 Hz"))
            + ".", ""]


def _start_from_entry(d) -> str:
    """The lone section with the trace's run and the identifier's lines both from the line's first
    support (`time_identify.py --lead-spans 4`) beside both at 3 spans, and with the speed reported
    exact, then pinned."""
    e = _load(d / "lone_section_lead_cpu.json")
    if not e:
        return ""
    three, four = e["runs"]["3"], e["runs"]["4"]
    ex, pin = e["runs"]["4, speed reported exact"], e["runs"]["4, speed reported exact and pinned (speed_span 0, speed_prior 1e-4)"]
    four_p, three_p = e["runs"]["4, speed_probe 0.001"], e["runs"]["3, speed_probe 0.001"]
    (f4p,), (f3p,) = four_p["answer"], three_p["answer"]
    (f3,), (f4,) = three["answer"], four["answer"]
    return (f" With the trace's run and the identifier's lines both started at the line's first support (4 spans "
            f"before the section, `time_identify.py --lead-spans 4`, this CPU, 1.0 m): span {f4['span']} dropper "
            f"{f4['dropper']} at {f4['dz_mm']:+.2f} +- {f4['dz_sigma_mm']:.2f} mm, its drop {f4['chi2_drop']:g} against "
            f"the threshold of 12, the band's noise judged {four['band_sigma_N']:.1f} N ({four['lines_simulated']} lines, "
            f"{four['wall_s']:.0f} s), against {f3['dz_mm']:+.2f} +- {f3['dz_sigma_mm']:.2f} mm, drop {f3['chi2_drop']:g}, "
            f"{three['band_sigma_N']:.1f} N ({three['lines_simulated']} lines, {three['wall_s']:.0f} s) with both at 3 "
            "spans. It is the speed: reported exact, the speed came out "
            f"{ex['speed_kmh']:.2f} km/h for 320 and the band's noise {ex['band_sigma_N']:.1f} N; pinned to it as well "
            f"(`--option speed_span=0 --option speed_prior=0.0001`), {pin['band_sigma_N']:.1f} N and dz "
            f"{pin['answer'][0]['dz_mm']:+.2f} mm. Its column: the speed's sensitivity from lines 0.1 % either side "
            f"(`--option speed_probe=0.001`; 0.5 % by default) gives {f4p['dz_mm']:+.2f} +- {f4p['dz_sigma_mm']:.2f} mm, "
            f"drop {f4p['chi2_drop']:g}, {four_p['band_sigma_N']:.1f} N from the line's first support and "
            f"{f3p['dz_mm']:+.2f} +- {f3p['dz_sigma_mm']:.2f} mm, drop {f3p['chi2_drop']:g}, {three_p['band_sigma_N']:.1f} N "
            "at 3 spans: from the line's end the section's force moves with the speed less linearly than a column "
            "from 0.5 % either side follows, over the 0.16 % that the probes' speed (rounded to 1 km/h) leaves to it."
            + _finer_speed_column(d))


def _finer_speed_column(d) -> str:
    """The same-model sets with the speed's column from lines 0.1 % either side, against the
    default's records (f8a5f18, the same cases)."""
    said = []
    for name in ("reported", "tuning"):
        new, old = (_load(d / f"same_en50318_{name}_05_cpu{tag}.json") for tag in ("_speed_probe_0.001", "_f8a5f18"))
        if not (new and old):
            continue
        same = sum([(f["span"], f["dropper"]) for f in a["found"]] == [(f["span"], f["dropper"]) for f in b["found"]]
                   for a, b in zip(old["cases"], new["cases"]))
        five_new, five_old = new["summary"]["|dz| >= 5 mm"], old["summary"]["|dz| >= 5 mm"]
        said.append(f"the {name} set ({new['commit']}) the same droppers in {same} of its {len(new['cases'])} cases, "
                    f"{five_new['found_pct']:g} % of abs(dz) >= 5 mm exactly (dz within {five_new['dz_error_mm_max_abs']:g} "
                    f"mm, against {five_old['dz_error_mm_max_abs']:g}), {new['summary']['healthy']['false_defects']} false "
                    f"defects, {new['lines_simulated']} lines (the default {old['lines_simulated']})")
    if not said:
        return ""
    return (" With the finer column the same-model sets (`en50318`, 0.5 m, `--option speed_probe=0.001`, this CPU) "
            "give: " + "; ".join(said) + ". The default stays 0.5 % until the default mesh's sets have run with it.")


def _band_range(r) -> str:
    """The band's noise judged over a record's cases, lowest-highest (N)."""
    return f"{min(k['band_sigma_N'] for k in r['cases']):.1f}-{max(k['band_sigma_N'] for k in r['cases']):.1f}"


def _exact_and_start(rows) -> tuple:
    """The exact and start conditions' records (condition, record): their seconds and lines said in
    a line, and their table."""
    said = "; ".join(f"{c} {q['identify_s']:.0f} s for {q['traces']} traces, {q['lines_simulated']} lines" for c, q in rows)
    return said, _table(IDENTIFY_HEAD + ("band noise judged (N)",),
                        [_identify_row(f"{c}: {CONDITION_TEXT[c]}", q) + (_band_range(q),) for c, q in rows])


def _start_condition(d) -> list:
    """`evaluate_identify.py --condition start` beside `exact` on the same small set (this CPU)."""
    rows = [(c, _load(d / f"start_condition{tag}_en50318_6spans_10_cpu.json")) for c, tag in (("exact", "_exact"), ("start", ""))]
    if not all(r for _, r in rows):
        return []
    r = rows[1][1]
    said, table = _exact_and_start(rows)
    return ["The same as an evaluation condition (`evaluate_identify.py --condition start`: the truth's run from a "
            "span after where the identifier's lines start), beside `exact` on the same traces: 6-span `en50318`, "
            "1.0 m elements, the reported set's droppers at one dz each of -7, -5, +5, +7 mm in turn and "
            f"{r['summary']['healthy']['traces']} healthy traces, one core each ({r.get('commit') or '?'}; "
            "`evaluate_identify.py --model en50318 --spans 6 --element-m 1.0 --set reported --condition C --healthy 5 "
            "--dz-mm -7 -5 5 7 --dz-per-dropper 1 --device cpu --workers 1`; " + said + "):", "",
            table, ""] + _start_condition_gpu(d)


def _start_condition_gpu(d) -> list:
    """The start condition beside `exact` with the evaluation's whole set on the default mesh (an H200)."""
    g = _load(d / START_GPU_FILE)
    if not g:
        return []
    said, table = _exact_and_start([(c, g[c]) for c in ("exact", "start")])
    return ["The same with the evaluation's whole set on the default mesh (an H200, 0ef2e65; the reported set's "
            "droppers at dz -7, -5, -4, -3, +3, +4, +5, +7 mm, four a dropper, and 20 healthy traces; the two "
            "conditions at once, 7 workers each, `JOBS=2 CONDITIONS='exact start' sh scripts/gpu_round.sh OUT '' "
            "mismatch`; " + said + "):", "", table, ""]


def identify_section(meas) -> list:
    """`oclwarp identify` on synthetic traces (scripts/evaluate_identify.py)."""
    md = ["## Defect identification from a trace (scripts/evaluate_identify.py)", "", IDENTIFY_METHOD, "",
          "The H200 table and the same-model sets below ran on pure-cable wires, before the wires' bending "
          "stiffness (en50318's default now), the speed's prior and the refinement at the fitted nuisances; the "
          "H100 and CPU tables run on the default wires (beams). `evaluate_identify.py --condition "
          "beams` puts the truth on beams and the identifier on cables.", "",
          IDENTIFY_TRACES, "", IDENTIFY_ASSUMES, ""]
    d = meas / "identify"
    md += _start_reach(d)
    latest = _default_mesh_conditions(d)
    if latest:
        md += ["### Under mismatch on the default mesh (H100, H200)", "",
               MISMATCH_INTRO + " " + _unmeasured(latest, d).capitalize()
               + ". Height error: the found dropper's whole fitted "
               "height against its true departure (defect and irregularity). It is larger than the dz error, "
               "on the identifier's own line too: the contact force tells a dropper's departure from its "
               "neighbours well and an offset shared by several neighbouring droppers hardly at all, so the fit's "
               "absolute height at a dropper is less sure than its dz (the departure from the irregularity fitted "
               "about it), the figure to act on.", "",
               _table(IDENTIFY_HEAD + ("its height error max (mm)",),
                      [_identify_row(f"{c}: {CONDITION_TEXT[c]} ({r['card']}, {r.get('commit') or '?'})", r)
                       + (_height_error(r),) for c, r in latest]), "",
               "Cost (every trace of a condition identified together, lines shared where their speed is): "
               + "; ".join(f"{c} {r['identify_s']:.1f} s for {r['traces']} sections ({r['lines_simulated']} lines, "
                           f"{r['lines_simulated'] / r['traces']:.1f} a section)" for c, r in latest)
               + ". " + MISMATCH_EARLIER_LINES, ""]
        if "combined" in dict(latest):
            md += [_combined_misses(dict(latest)["combined"]), ""]
        if "beams" in dict(latest):
            md += [BEAMS_TEXT, ""]
        md += _floor(latest) + _sigmas(latest) + _reach(d)
    md += ["### On a line with an overlap (this CPU)", "", OVERLAP_TEXT, "", OVERLAP_CHECK_TEXT, ""]
    ov = _load(d / "overlap_en50318_6spans_10_cpu.json")
    if ov:  # the overlap condition on the CPU at 1.0 m elements (a small set)
        unseen = sorted(set.intersection(*({tuple(u) for u in k.get("unseen", [])} for k in ov["cases"])))
        md += ["The overlap condition as a small evaluation on this CPU: 6-span `en50318`, 1.0 m elements, the "
               "reported set's droppers 10-18 (the wire in running over span 4) at one dz each of -7, -5, +5, +7 mm "
               f"in turn and {ov['summary']['healthy']['traces']} healthy traces, two processes "
               f"({ov.get('commit') or '?'}; `evaluate_identify.py --model en50318 --spans 6 --element-m 1.0 --set "
               "reported --condition overlap --healthy 5 --dz-mm -7 -5 5 7 --dz-per-dropper 1 --device cpu --workers "
               f"2`; {ov['identify_s']:.0f} s for {ov['traces']} traces, {ov['lines_simulated']} lines):", "",
               _table(IDENTIFY_HEAD, [_identify_row(f"overlap: {CONDITION_TEXT['overlap']}", ov)]), "",
               "Unseen in every trace: " + "; ".join(
                   f"span {sp} droppers " + ", ".join(str(dr) for s2, dr in unseen if s2 == sp)
                   for sp in sorted({sp for sp, _ in unseen})) + " (the wires out of running).", ""]
    md += _overlap_full(d)
    mm = _load(d / "mismatch_en50318_6spans_default_h200.json")
    if mm:
        any_c = next(iter(mm.values()))
        md += ["### Under mismatch, earlier code (H200)", "",
               "The same sets on the default mesh, "
               f"measured on an {'H200' if 'cuda' in any_c['device'] else any_c['device']} at commit e82e0f4: "
               "before the tension nuisances, the straight line beyond the probes, the window's half interval "
               "after the section, the third refinement, the speed's prior, the refinement at the fitted "
               "nuisances and the probes again.", ""]
        rows = [_identify_row(f"{c}: {CONDITION_TEXT.get(c, c)}", mm[c]) for c in CONDITION_TEXT if c in mm]
        md += [_table(IDENTIFY_HEAD, rows), ""]
        md += ["Cost: " + _cost(mm.items()) + " (H200).", ""]
    cpu = _conditions(d, "mismatch_en50318_4spans_05_cpu_{c}.json")
    if cpu:
        md += ["### On this CPU (0.5 m elements)", "",
               "4-span `en50318` (its wires as beams), 0.5 m elements for truth and identifier, span 3 at dz -7, "
               "-5, +5, +7 mm (two a dropper) and 10 healthy traces, this 2-core CPU, one core, the commit each "
               "row ran named in it "
               "(`scripts/evaluate_identify.py --model en50318 --spans 4 --element-m 0.5 --condition C --healthy 10 "
               "--dz-mm -7 -5 5 7 --dz-per-dropper 2 --device cpu --workers 1`):", ""]
        md += [_table(IDENTIFY_HEAD, [_identify_row(f"{c}: {CONDITION_TEXT[c]} ({r.get('commit') or '?'})", r)
                                      for c, r in cpu]), ""]
        md += ["Cost: " + _cost(cpu) + ".", ""]
        before = _conditions(d, "mismatch_en50318_4spans_05_cpu_{c}_b321f08.json")
        if before:
            md += ["The same at b321f08, before the probes again:", "",
                   _table(IDENTIFY_HEAD, [_identify_row(f"{c}: {CONDITION_TEXT[c]}", r) for c, r in before]), "",
                   "Cost: " + _cost(before) + ".", ""]
        band = {c: [k["band_sigma_N"] for k in r["cases"]] for c, r in cpu}
        md += ["The band's noise as the fits judge it from their residuals (N rms, over the traces; 5 N of white "
               "noise at 1 kHz is about 1 N in the band): " + "; ".join(f"{c} {min(v):.1f}-{max(v):.1f}"
                                                                        for c, v in band.items()) + ".", ""]
        if ("combined" in band or "fine" in band) and mm and "fine" in mm:
            fine = mm["fine"]["summary"].get("|dz| >= 5 mm", {})
            md += ["At 0.5 m the largest mismatch is the identifier's own mesh: a truth on 0.25 m elements leaves "
                   "the residual above, which no 5-7 mm defect stands out of. On the default mesh (0.22 m, the "
                   f"truth on 0.11 m) the same condition found {fine.get('found_pct', '-')} % of "
                   f"{fine.get('traces', 0)} exactly on the H200 (e82e0f4, above).", ""]
    same = [(f, _load(d / f)) for f in ("same_en50318_reported_05_h200.json", "same_seed18_reported_05_h200.json",
                                         "same_en50318_reported_05_prior0_cpu.json", "same_en50318_reported_05_cpu.json",
                                         "same_en50318_reported_05_h100_0cb44d0.json",
                                         "same_seed18_reported_05_h100_0cb44d0.json",
                                         "same_en50318_reported_05_h100.json", "same_en50318_tuning_05_h100.json",
                                         "same_seed18_reported_05_h100.json", "same_seed18_tuning_05_h100.json")]
    same = [(f, r) for f, r in same if r]
    if same:
        md += ["### The same-model sets", "",
               "The identifier's own line and mesh (0.5 m elements), 10-span `en50318` (span 6) and 18-span `seed18` "
               "(span 10), dz -10, -7, -5, -3, +3, +5, +7, +10 mm (two a dropper) and 6 healthy traces "
               "(`scripts/evaluate_identify.py --model M --set reported --element-m 0.5 --healthy 6 "
               "--dz-per-dropper 2`):", ""]
        rows = []
        for f, r in same:
            prior = r.get("irregularity_prior_mm", 1.5)
            where = ("H200, e82e0f4" if "h200" in f else f"H100, {r.get('commit') or '?'}" if "h100" in f
                     else f"this CPU, {r.get('commit') or '?'}")
            # the H100 files of f8a5f18 have a reported and a tuning set each; the earlier ones, one
            current = r.get("commit") not in (None, "0cb44d0", "df12081", "e82e0f4") and "h100" in f
            which = f", {r['set']} set" if current else ""
            rows.append(_identify_row(f"{r['model']}{which}, prior {prior:g} mm ({where})", r))
        md += [_table(IDENTIFY_HEAD, rows), "",
               "With the prior at 0 every defect of 3 mm and more is found exactly, as with the former search that "
               "simulated each candidate at its dz; its dz is not as close: a 10 mm defect comes out at 5.8-9.9 mm "
               "(the fit about the simulated line lowers the neighbours instead, which the force tells apart only "
               "weakly), where the former search's stayed within 0.25 mm. "
               "With the default prior (1.5 mm) a 3 mm defect lowers the objective by 8-10, under the threshold: "
               "on a line whose droppers may each be 1.5 mm off, a 3 mm one is not told apart from them. A line "
               "known to be as designed is identified with `--irregularity-mm 0`, where the prior is each "
               "dropper's 0.5 mm alone.", ""]
        md += [SAME_NOW_TEXT, ""]
    if Path("docs/figures/identify_example.png").exists():
        md += ["![identify worked example](figures/identify_example.png)", "",
               "*A worked example: the trace's band, the healthy line at the estimated speed and the identified "
               "line (top); how much each candidate as the one defect lowers the fit's objective, the true defect "
               "dashed (bottom).*", ""]
    if not (latest or mm or cpu or same):
        md += ["(not run: `scripts/evaluate_identify.py`)", ""]
    return md


def beams_section(meas) -> list:
    """The wires as beams and the stitched line (scripts/beams_study.py, scripts/convergence.py)."""
    out = ["## Wires as beams, and the stitched catenary", ""]
    cpu, gpu = _load(meas / "beams_cpu.json"), _load(meas / "beams_gpu.json")
    if not (cpu or gpu):
        return out + ["(not measured: run `scripts/beams_study.py`)", ""]
    el = (cpu or gpu).get("elasticity")
    if el:
        b, c = el["bending"], el["cables"]
        out += ["Static elasticity of span 5 of en50318 under 100 N with the wires' bending stiffness (195 and "
                "131.7 N m², the default) and without (pure cables), against the benchmark's "
                "(`scripts/beams_study.py --parts elasticity`):", "",
                _table(["point", "benchmark (mm/N)", "with bending (mm/N)", "error", "cables (mm/N)", "error"],
                       [(p["point"], f"{p['benchmark_mm_per_N']:.3f}", f"{p['mm_per_N']:.4f}", f"{100 * p['error']:+.1f} %",
                         f"{q['mm_per_N']:.4f}", f"{100 * q['error']:+.1f} %") for p, q in zip(b, c)]), "",
                f"Largest error with bending {100 * max(abs(p['error']) for p in b):.1f} %, without "
                f"{100 * max(abs(q['error']) for q in c):.1f} %. The uniformity of the elasticity along span 5, "
                "(max - min)/(max + min): en50318 "
                f"{el['uniformity_en50318']['uniformity']:.3f} ({el['uniformity_en50318']['min_mm_per_N']:.3f} .. "
                f"{el['uniformity_en50318']['max_mm_per_N']:.3f} mm/N), stitched "
                f"{el['uniformity_stitched']['uniformity']:.3f} ({el['uniformity_stitched']['min_mm_per_N']:.3f} .. "
                f"{el['uniformity_stitched']['max_mm_per_N']:.3f} mm/N): the stitch wire evens the elasticity "
                "out, its purpose.", ""]
    for data, where in ((cpu, "this CPU"), (gpu, "the H200")):
        rows = (data or {}).get("stats")
        if not rows:
            continue
        out += [f"Contact-force statistics (central two spans, default mesh, float64) with and without bending, "
                f"`scripts/beams_study.py --parts stats` on {where}:", "",
                _table(["model", "wires", "km/h"] + list(STATS) + ["dt (s)", "engine, both speeds' batch (s)"],
                       [(r["model"], r["wires"], int(r["speed_kmh"]), *(f"{r['stats'][k]:.2f}" for k in STATS),
                         f"{r['dt_s']:.3g}", f"{r['engine_s']:.1f}") for r in rows]), ""]
    for data, where in ((cpu, "this CPU"), (gpu, "the H200")):
        paper = (data or {}).get("paper")
        if not paper:
            continue
        b, c = paper["bending"]["rows"], paper["cables"]["rows"]
        head = [f"{r['dropper']}:{r['dz_mm']:+g}" for r in b]
        out += [f"The paper study's baseline (seed18, span 10, 320 km/h, default mesh) with bending beside the "
                f"paper's cables: change of the 20 Hz local peak (N) against the healthy line's, "
                f"`scripts/beams_study.py --parts paper` on {where}:", "",
                _table(["wires"] + head, [("bending", *(f"{r['peak_change_N']:+.1f}" for r in b)),
                                          ("cables", *(f"{r['peak_change_N']:+.1f}" for r in c))]), ""]
    out += ["With bending en50318's elasticity stays within 2.5 % of the benchmark's (the cables' 2.3 %), the "
            "default mesh stays converged (std and max within 2 %, min and uplift within 5 % of half the element "
            "length, below) and a step costs 1.2 times as much on the CPU: the wires' bending is on by default for "
            "en50318 (and stitched), as in the benchmark's codes; seed18 keeps the paper's cables.", ""]
    cost = (cpu or {}).get("cost")
    if cost:
        out += [f"Engine cost per step on this CPU (`--parts cost`: 3 spans, alternating, best of three): "
                f"{cost['bending']['best_s_per_step'] * 1e6:.1f} us with bending, "
                f"{cost['cables']['best_s_per_step'] * 1e6:.1f} us without: {cost['ratio_best']:.2f} times.", ""]
    for name, where in (("convergence_beams_cpu.json", "this CPU"), ("convergence_beams_h200.json", "the H200")):
        conv = _load(meas / name)
        if not conv:
            continue
        out += [f"Mesh convergence with bending, `scripts/convergence.py` on {where} (en50318, float64):", "",
                _table(["km/h", "run", "element (m)", "dt (s)"] + list(CONV) + ["engine (s)"],
                       [(int(r["speed_kmh"]), r["label"], r["element_m"], f"{r['dt_s']:.3g}",
                         *(f"{r['stats'][k]:.2f}" for k in CONV), f"{r['engine_wall_s']:.2f}")
                        for r in conv["runs"] if "former" not in r["label"] and "again" not in r["label"]]), "",
                _table(["km/h", "from (m)", "to (m)"] + list(CONV),
                       [(int(r["speed_kmh"]), r["from_m"], r["to_m"],
                         *(f"{100 * r['rel_change'][k]:+.2f} %" for k in CONV)) for r in conv["refinement"]]), ""]
    return out


def line_section(meas) -> list:
    """line3km: the statistics of the whole line, its sections and overlaps; the cost against the
    line's length (scripts/line_study.py)."""
    out = ["## Kilometres in one run: line3km, sections and overlaps", ""]
    runs = [r for r in (_load(meas / f"line3km_{v}_cpu.json") for v in (250, 320)) if r]
    if not runs:
        out += ["(not measured: run `scripts/line_study.py line3km`)", ""]
    for r in runs:
        out += [f"`scripts/line_study.py line3km --speed {r['speed_kmh']:g}` on this CPU: line3km "
                f"({r['length_m']:.0f} m, {r['nodes']} nodes, default mesh, float64), one run over "
                f"{r['section_m'][0]:.1f} .. {r['section_m'][1]:.1f} m, {r['steps']} steps, engine "
                f"{r['engine_s']:.0f} s.", "",
                _table(["zone", "x (m)"] + list(STATS),
                       [("whole", f"{r['section_m'][0]:.0f} .. {r['section_m'][1]:.0f}",
                         *(f"{r['stats'][k]:.2f}" for k in STATS))]
                       + [(z["zone"], f"{z['x_m'][0]:.0f} .. {z['x_m'][1]:.0f}", *(f"{z['stats'][k]:.2f}" for k in STATS))
                          for z in r["zones"]]), ""]
    if runs:
        out += ["![line3km: the contact force over the whole line](figures/line3km.png)", ""]
    ov = _load(meas / "overlap_reference_cpu.json")
    if ov:
        e, r = ov["engine"], ov["reference"]
        out += [f"An overlap against the implicit reference (`{ov['command']}`, {ov['machine']}): {ov['model']}, "
                f"the reference's step {ov['reference_dt_s']:g} s. Engine / reference:", "",
                _table(["statistic", "engine", "reference", "difference"],
                       [(k, f"{e[k]:.2f}", f"{r[k]:.2f}",
                         f"{100 * (e[k] - r[k]) / abs(e['std_N'] if k == 'stat_min_N' else r[k]):+.2f} %"
                         + (" of the std" if k == "stat_min_N" else "")) for k in STATS if k != "contact_loss_pct"]), ""]
    ln = _load(meas / "line_length_cpu.json")
    if ln:
        out += ["Cost of one run over the whole line against its length (`scripts/line_study.py length` on this "
                f"CPU, 320 km/h; {ln.get('note', '')}):", "",
                _table(["km", "line", "spans", "nodes", "steps", "engine (s)", "us per node-step"],
                       [(r["km"], r.get("line", "en50318, 55 m spans"), r["spans"], r["nodes"], r["steps"],
                         f"{r['engine_s']:.1f}", f"{r['us_per_node_step']:.3f}") for r in ln["runs"]]), "",
                "The engine holds the line whole (docs/model.md): the cost per node-step stays put, and a run "
                "over the whole line costs nodes x steps, both in proportion to its length.", ""]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--measurements", default="docs/measurements")
    ap.add_argument("--paper", default="docs/figures/paper")
    ap.add_argument("--out", default="docs/validation.md")
    a = ap.parse_args()
    meas = Path(a.measurements)
    md = ["# Validation of oclwarp", "",
          "Regenerated by `python scripts/validate.py`; every number below was measured by the named script on "
          "the named machine (CPU: this project's 2-core development machine, one core per run; H200: the lent NVIDIA H200).", ""]

    shape = solve_shape(load_model("en50318"))  # with the wires' bending, the default
    rep = shape_report(shape)
    d5 = [d for d in rep["droppers"] if d["span"] == 5]
    design = load_model("en50318").catenary.dropper_presag_m
    md += ["## Static: TCUD shape of en50318 (span 5)", "",
           f"TCUD: {rep['iterations']} Newton iterations, max residual {rep['max_residual_N']:.1e} N.", "",
           _table(["dropper", "x (m)", "design pre-sag (mm)", "TCUD pre-sag (mm)", "unstrained length (m)"],
                  [(d["index"], f"{d['x_m']:.2f}", f"{design[d['index'] - 1] * 1e3:.1f}", f"{d['presag_mm']:.4f}",
                    f"{d['unstrained_length_m']:.4f}") for d in d5]), ""]
    pts = elasticity(shape, 5, 100.0)
    fixed = dataclasses.replace(load_model("en50318"), catenary=dataclasses.replace(
        load_model("en50318").catenary, messenger_support="fixed", contact_wire_ends=("anchor", "anchor"),
        messenger_ends=("anchor", "anchor")))
    pts_fixed = elasticity(solve_shape(fixed), 5, 100.0)
    err = [p.elasticity_mm_per_N / b - 1 for p, b in zip(pts, BENCHMARK_ELASTICITY_MM_PER_N)]
    md += ["Static elasticity of span 5 under 100 N against the benchmark's (paper Tab. 2, quoted from the "
           "benchmark; EN 50318 asks for 10 %, `tests/test_statics.py` holds 5 %). The last column is the former "
           "model: messenger held along the track at every support and the wires on fixed anchors.", "",
           _table(["point", "x (m)", "benchmark (mm/N)", "oclwarp (mm/N)", "error", "former model (mm/N)"],
                  [(f"{p.kind} {p.index}", f"{p.x_m:.2f}", f"{bm:.3f}",
                    f"{p.elasticity_mm_per_N:.4f}", f"{100 * e:+.1f} %", f"{q.elasticity_mm_per_N:.4f}")
                   for p, q, bm, e in zip(pts, pts_fixed, BENCHMARK_ELASTICITY_MM_PER_N, err)]), "",
           f"Largest error {100 * max(abs(e) for e in err):.1f} % (the former model's: "
           f"{100 * max(abs(q.elasticity_mm_per_N / b - 1) for q, b in zip(pts_fixed, BENCHMARK_ELASTICITY_MM_PER_N)):.1f} %).",
           ""]

    md += ["## Dynamic statistics (central two spans, 20 Hz low-pass, 200 Hz)", ""]
    for name, where, elem in (("bench_cpu.json", "this CPU", "the default 0.22 m"),
                              ("bench_cuda_h200.json", "the H200", "0.25 m")):
        gpu = _load(meas / name)
        if not gpu:
            continue
        rows64 = [r for r in gpu["single"] if r["precision"] == 64]
        md += ["Measured on pure-cable wires, before the wires' bending stiffness (now en50318's default; seed18 "
               "keeps the paper's cables): the cable rows of *Wires as beams* below repeat these to the digit.", "",
               f"`scripts/bench_engine.py --device {gpu['device']} --batch 0` on {where}, {elem} elements (float64 rows; "
               "float32 within "
               + f"{max(abs(q['stats'][k] - r['stats'][k]) / abs(r['stats'][k]) for r in rows64 for q in gpu['single'] if q['precision'] == 32 and (q['model'], q['speed_kmh']) == (r['model'], r['speed_kmh']) for k in STATS if r['stats'][k]) * 100:.2f} %). "
               "Set force: EN 50367's target 0.00097 v² + 70 N; mean: the run's mean contact force.", "",
               _table(["model", "km/h", "set force (N)", "mean vs set"] + list(STATS) + ["dt (s)", "steps", "engine (s)"],
                      [(r["model"], int(r["speed_kmh"]), f"{r['set_force_N']:.1f}",
                        f"{100 * (r['stats']['mean_N'] / r['set_force_N'] - 1):+.2f} %",
                        *(f"{r['stats'][k]:.2f}" for k in STATS), f"{r['dt_s']:.3g}", r["steps"],
                        f"{r['engine_wall_s']:.2f}") for r in rows64]), ""]
    md += ["The benchmark's published result ranges (Bruni et al. 2015) and EN 50318's reference values were "
               "not in the material we could consult, so no published range stands beside these rows; the "
           "elasticity above is the benchmark comparison we can make.", ""]

    ref = _load(meas / "reference_en50318.json")
    md += ["## Verification against the implicit reference (Newmark, float64)", ""]
    if ref:
        md += [_table(["km/h", "statistic", "engine", "reference", "difference"],
                      [(int(r["speed_kmh"]), k, f"{r['engine'][k]:.2f}", f"{r['reference'][k]:.2f}",
                        f"{100 * r['rel_diff'][k]:+.3f} %") for r in ref for k in STATS if k in r["rel_diff"]]), "",
               _table(["km/h", "corr. of 20 Hz traces", "engine wall (s)", "reference wall (s)", "ratio"],
                      [(int(r["speed_kmh"]), f"{r['corr_20Hz_section']:.5f}", f"{r['engine_wall_s']:.1f}",
                        f"{r['reference_wall_s']:.1f}", f"{r['wall_ratio_reference_over_engine']:.1f}")
                       for r in ref]), "",
               "On this CPU, `scripts/reference_runs.py` once per speed (the speeds in processes side by "
               "side); the engine with its defaults (0.22 m, transverse stiffness damping, one Newton correction, "
               "float64), the reference with full Rayleigh damping and dt = 2.5e-4 s on the same mesh.", "",
               # a note by hand: the table's runs predate the damping change, which is too small to rerun them for
               "The table was measured before the cables' damping took the tangent of the step's warm start "
               "(docs/model.md); that change moved the default 320 km/h run's statistics by at most 2e-6 "
               "relative (std 48.5562 to 48.5563 N, max 302.077 to 302.078 N, min 87.419 to 87.418 N), below the "
               "table's digits and a hundredth of the engine's distance from the reference; "
               "`tests/test_reference.py` holds the engine to the reference with today's engine.", ""]
        fine = _load(meas / "reference_en50318_320_dt1.25e-4.json")
        if fine:
            r = fine[0]
            md += ["The reference at half its step (dt = 1.25e-4 s, 320 km/h): "
                   + ", ".join(f"{k} {100 * r['rel_diff'][k]:+.3f} %" for k in STATS if k in r["rel_diff"])
                   + f" (engine minus reference, relative); correlation {r['corr_20Hz_section']:.5f}.", ""]
    else:
        md += ["(not measured: run `scripts/reference_runs.py`)", ""]

    md += train_section(meas)

    md += ["## Convergence under mesh and step refinement (en50318, float64)", ""]
    for name, where in (("convergence_cpu.json", "this CPU"), ("convergence_h200.json", "the H200")):
        conv = _load(meas / name)
        if not conv:
            continue
        md += [f"`scripts/convergence.py --device {conv['runs'][0]['device']}` on {where}, from "
               f"{conv['default_element_m']} m elements (the default at the time of the run), pure-cable wires "
               "(before the wires' bending; with it: *Wires as beams* below).", "",
               _table(["km/h", "run", "element (m)", "dt (s)", "nodes"] + list(CONV) + ["engine (s)"],
                      [(int(r["speed_kmh"]), r["label"], r["element_m"], f"{r['dt_s']:.3g}", r["nodes"],
                        *(f"{r['stats'][k]:.2f}" for k in CONV), f"{r['engine_wall_s']:.2f}")
                       for r in conv["runs"]]), "",
               "Change of each statistic from one element length to its half:", "",
               _table(["km/h", "from (m)", "to (m)"] + list(CONV),
                      [(int(r["speed_kmh"]), r["from_m"], r["to_m"],
                        *(f"{100 * r['rel_change'][k]:+.2f} %" for k in CONV)) for r in conv["refinement"]]), "",
               f"Cost per simulated second against the former default (0.5 m, whole-tangent stiffness damping, "
               f"two Newton corrections), one process: {conv['cost']['ratio']:.2f} times "
               f"({conv['cost']['former_s_per_s']:.3f} s per simulated second before, "
               + " and ".join(f"{v:.3f}" for v in conv["cost"]["default_s_per_s"]) + " now, measured twice"
               + ("; other processes shared this CPU during the run, see the quiet measurement below" if where == "this CPU"
                  else "") + ").", ""]
    cost = _load(meas / "convergence_cost_cpu.json")
    if cost:
        md += [f"`scripts/convergence.py --cost-only --device cpu` on this CPU, quiet: the default costs "
               f"{cost['cost']['ratio']:.2f} times the former per simulated second "
               f"({cost['cost']['former_s_per_s']:.2f} s before; "
               + " and ".join(f"{v:.2f}" for v in cost["cost"]["default_s_per_s"]) + " s now, measured twice).", ""]

    md += beams_section(meas)
    md += line_section(meas)

    md += ["## Defect detector (scripts/evaluate_detector.py on scripts/defect_sweep.py batches, GPU)", "",
           "Measured on the former model (commit 68c705f: messenger held along the track, fixed anchors, "
           "k1 unloaded at the design height, 0.5 m elements) and not yet re-run on this one.", ""]
    for name in ("en50318", "seed18"):
        det = _load(meas / f"detector_{name}_320.json")
        if det:
            s = det["summary"]
            md.append(f"- {name}, 320 km/h: with a healthy reference {s['reference']['hits']}/"
                      f"{s['reference']['defect_runs']} located within one dropper interval "
                      f"(mean offset {s['reference']['mean_offset_m']:+.2f} m), {s['reference']['false_alarms']} "
                      f"false alarms on {s['reference']['healthy_runs']} healthy run; without a reference "
                      f"{s['alone']['hits']}/{s['alone']['defect_runs']}.")
    hv = _load(meas / "healthy_variants_en50318_320.json")
    if hv:
        md.append(f"- False alarms against the nominal healthy reference on {len(hv['runs'])} healthy runs under "
                  "changed conditions (uplift -6/+6 %, head mass 7.0/8.0 kg, 310/330 km/h; "
                  f"`scripts/healthy_variants.py`, CPU): {hv['false_alarms']} (scores "
                  + ", ".join(f"{r['score']:.1f}" for r in hv["runs"]) + "; the threshold is 4).")
    md.append("- Without a reference the span-periodic prediction does not separate a 5-10 mm defect from the "
              "line's own span-to-span variation (end effects and reflected waves of a 10- or 18-span section "
              "reach 30-60 N): reference-free localisation is not reliable and is not claimed.")
    md.append("")

    md += identify_section(meas)
    md += irregularity_section(meas)

    ps = _load(meas / "paper_study.json")
    md += ["## The paper's defect study on the corrected model (seed18, defects in span 10)", ""]
    if ps:
        md += paper_section(ps)
    else:
        md += ["(not run: `scripts/paper_study.py run` then `report`)", ""]
    Path(a.out).write_text("\n".join(md))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
