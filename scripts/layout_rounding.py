"""Why a study must run one layout on a machine: the kernel layouts' float32 results differ in
their rounding, and the timing that picks the fastest may rank close candidates differently from
one measurement to the next.

    python scripts/layout_rounding.py --device cuda:0 [--element-m 0.5] [--batch 250] [--timings 5] --out FILE.json

1. One batch (the healthy line at --batch speeds from 250 to 350 km/h) runs in every candidate layout
   (`layouts.candidate_layouts`), each given explicitly: each layout's contact forces against the
   first's (largest difference, and whether equal bit for bit) and the statistics' means.
2. `layouts.choose_layout`'s measurement, as `simulate` makes it on that batch's start, repeated
   --timings times in this process (neither the process's choice nor the machine's record kept
   between them): each candidate's milliseconds a sample and the winner of each measurement.
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from oclwarp import layouts  # noqa: E402
from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.io import atomic_write_text  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import EngineOptions, Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cuda:0")
    ap.add_argument("--model", default="en50318")
    ap.add_argument("--element-m", type=float, default=0.5)
    ap.add_argument("--batch", type=int, default=250)
    ap.add_argument("--timings", type=int, default=5)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    m = load_model(a.model).with_element_length(a.element_m)
    prep = Preparation(m)
    # distinct instances without a shape-finding each: the healthy line at speeds 250-350 km/h
    scen = [Scenario((250.0 + 100.0 * i / max(1, a.batch - 1)) / 3.6) for i in range(a.batch)]
    mesh = prep.mesh
    cands = layouts.candidate_layouts(mesh, a.batch, 32, a.device)
    rep = dict(model=a.model, element_m=a.element_m, batch=a.batch, device=a.device, layouts=[], timings=[])
    first = None
    for c in cands:
        r = simulate(m, scen, device=a.device, precision=32, preparation=prep,
                     engine=EngineOptions(kernel=c.kernel, block_dim=c.block_dim or None, parts=c.parts or None))
        f = np.stack([run.contact_force_N for run in r.runs])
        first = f if first is None else first
        row = dict(layout=c.label, mean_N=float(f.mean()), std_N=float(f.std(axis=1).mean()),
                   max_abs_diff_to_first_N=float(np.abs(f - first).max()), equal_to_first=bool(np.array_equal(f, first)))
        rep["layouts"].append(row)
        print(row, file=sys.stderr, flush=True)
    # the measurement as simulate makes it (choose_layout on the batch's start), nothing kept between
    import oclwarp.simulate as sim

    def measured(*args, **kw):
        layouts._MEASURED.clear()
        got.append(layouts.choose_layout(*args, **kw, record=layouts.MeasuredLayouts(None)))
        return got[-1]

    sim.choose_layout, got = measured, []
    for _ in range(a.timings):
        simulate(m, scen, device=a.device, precision=32, preparation=prep, duration_s=0.01)
        best = got[-1]
        ms = {c.label: best.measured_ms_per_sample[str(i)] for i, c in enumerate(cands)}
        rep["timings"].append(dict(winner=best.label, ms_per_sample=ms))
        print(rep["timings"][-1], file=sys.stderr, flush=True)
    rep["winners"] = sorted({t["winner"] for t in rep["timings"]})
    print(json.dumps(rep, indent=1))
    if a.out:
        atomic_write_text(Path(a.out), json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
