"""Lines a whole inspection run costs: a 10-span en50318 at 1.0 m elements run over 110-440 m
(span 5 dropper 4 raised 7 mm, 5 N noise, the reported speed 1 % off) and identified section by
section in the same batches (`identify.identify_line`), on the CPU, one process (or as the options say).

    python scripts/whole_run_lines.py [ROOT] [--device cuda:0 --element-m 0.22 --workers 15] [--out out.json]
    # ROOT: the checkout to run (default: this one); the report printed (after Warp's lines) and to --out
"""
import argparse
import json
import sys
import time
from pathlib import Path

ap = argparse.ArgumentParser()
ap.add_argument("root", nargs="?", default=str(Path(__file__).resolve().parents[1]))
ap.add_argument("--device", default="cpu")
ap.add_argument("--element-m", type=float, default=1.0, help="the elements' length, m (the default mesh: 0.22)")
ap.add_argument("--workers", type=int, default=1, help="host processes of the identification's preparation")
ap.add_argument("--out", default=None, help="the report's JSON file too")
ARGS = ap.parse_args()
ROOT = Path(ARGS.root).resolve()
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from oclwarp.analysis.trace import Trace  # noqa: E402
from oclwarp.identify import identify_line  # noqa: E402
from oclwarp.io import atomic_write_text  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    model = load_model("en50318", 10).with_element_length(ARGS.element_m)
    v, sec = 320 / 3.6, (110.0, 440.0)
    res = simulate(model, [Scenario(v, (Defect(5, 4, 0.007),))], device=ARGS.device, section_m=sec,
                   workers=ARGS.workers)
    run = res.runs[0]
    f = run.contact_force_N + np.random.default_rng(4).normal(0, 5.0, run.contact_force_N.shape)
    reported = 1.01 * v
    trace = Trace((run.x_m - run.x_m[0]) / reported, run.x_m.copy(), f, res.rate_hz, reported, sec)
    t = time.perf_counter()
    out = identify_line(trace, model, device=ARGS.device, workers=ARGS.workers)
    rep = json.dumps({"root": str(ROOT), "device": ARGS.device, "element_m": ARGS.element_m,
                      "sections": [list(r.section_m) for r in out],
                      "lines": out[0].lines_simulated, "wall_s": time.perf_counter() - t, "seconds": out[0].seconds,
                      "found": [[(d.span, d.dropper, round(1e3 * d.dz_m, 2)) for d in r.defects] for r in out]})
    print(rep)
    if ARGS.out:
        atomic_write_text(ARGS.out, rep + "\n")


if __name__ == "__main__":
    main()
