"""Time to identify the defects of one 110 m section (the central two spans of `en50318`).

    python scripts/time_identify.py --device cuda:0 [--element-m 0.22] [--lead-spans 3] --out identify_time.json [--png DIR]

A synthetic trace (a dropper of span 6 lowered 5 mm, 5 N white noise, speed reported 1 % high:
--speed-error; the identifier's options --option NAME=VALUE)
is identified from cold (no line simulated before; Warp's kernels compiled first on a short run,
as a service that identifies section after section keeps them). Written: the wall time, this
process's CPU time (with --workers 1 on the CPU the whole identification runs in it, on one
core), the lines simulated, where the time went (the engine's time march, the host's
preparation of the lines, the search), the answer, and with --profile N the identification's N
costliest functions. --lead-spans: where the trace's run and the identifier's lines start, spans
before the section (3, the default, starts them at the second support; 4 or more at the first, the
wire's entry, as a run measured along the whole line).
"""
import argparse
import cProfile
import json
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option, add_element_option, add_workers_option  # noqa: E402
from oclwarp.analysis.trace import Trace  # noqa: E402
from oclwarp.identify import IdentifyOptions, identify  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, None)
    add_element_option(ap)
    ap.add_argument("--out", default=None)
    ap.add_argument("--png", default=None, help="draw the worked example (identify.png) into this folder")
    add_workers_option(ap, None)
    ap.add_argument("--lead-spans", type=float, default=IdentifyOptions().lead_spans, help="the run's and the lines' start, spans before the section")
    ap.add_argument("--speed-error", type=float, default=0.01, help="the reported speed's error, fraction")
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                    help="an IdentifyOptions field for the identifier (repeatable), e.g. speed_span=0")
    ap.add_argument("--profile", type=int, default=0,
                    help="also write the identification's N costliest functions (cProfile, cumulative s)")
    a = ap.parse_args()
    m = load_model("en50318")
    if a.element_m is not None:
        m = m.with_element_length(a.element_m)
    v = 320 / 3.6
    true = Defect(6, 4, -0.005)
    opts = IdentifyOptions.parse(a.option, lead_spans=a.lead_spans)  # the truth's run starts where its lines do
    run = simulate(m, [Scenario(v, (true,))], device=a.device, workers=a.workers, lead_spans=opts.lead_spans).runs[0]
    simulate(m, [Scenario(v)] * 2, device=a.device, duration_s=0.01)  # compile outside the timing
    vr = v * (1.0 + a.speed_error)
    f = run.contact_force_N + np.random.default_rng(0).normal(0, 5.0, run.contact_force_N.shape)
    trace = Trace((run.x_m - run.x_m[0]) / vr, run.x_m, f, 1000.0, vr, (220.0, 330.0))
    prof = cProfile.Profile() if a.profile else None
    t0, c0 = time.perf_counter(), time.process_time()
    if prof:
        prof.enable()
    res = identify(trace, m, device=a.device, workers=a.workers, options=opts)
    if prof:
        prof.disable()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # on the CPU with --workers 1 everything runs in this process on one core: its CPU time is
    # the section's cost on one core even where other work shares the machine
    rep = dict(device=a.device, element_m=m.catenary.max_element_length_m, lead_spans=opts.lead_spans,
               speed_error=a.speed_error, options=a.option, wall_s=wall, process_cpu_s=cpu,
               lines_simulated=res.lines_simulated, true=[true.span, true.dropper, 1e3 * true.dz_m],
               answer=res.report()["defects"], speed_kmh=3.6 * res.speed_m_s, seconds=res.report()["seconds"])
    if prof:
        st = pstats.Stats(prof).stats  # (file, line, name) -> (calls, primitive calls, own s, cumulative s, callers)
        top = sorted(st.items(), key=lambda kv: -kv[1][3])[:a.profile]
        rep["profile"] = [dict(function=f"{Path(k[0]).name}:{k[1]}({k[2]})", calls=v[0], own_s=round(v[2], 3),
                               cumulative_s=round(v[3], 3)) for k, v in top]
    print(json.dumps(rep))
    if a.out:
        Path(a.out).write_text(json.dumps(dict(rep, report=res.report()), indent=1))
    if a.png:
        from oclwarp.viz.plots import identification_png

        identification_png(a.png, res, m.catenary, truth=[(true.span, true.dropper, true.dz_m)])


if __name__ == "__main__":
    main()
