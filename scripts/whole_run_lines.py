"""Lines a whole inspection run costs: a 10-span en50318 at 1.0 m elements run over 110-440 m
(span 5 dropper 4 raised 7 mm, 5 N noise, the reported speed 1 % off) and identified section by
section in the same batches (`identify.identify_line`), on the CPU, one process.

    python scripts/whole_run_lines.py [ROOT] > out.json   # ROOT: the checkout to run (default: this one)
"""
import json
import sys
import time
from pathlib import Path

ROOT = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parents[1]).resolve()
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from oclwarp.analysis.trace import Trace  # noqa: E402
from oclwarp.identify import identify_line  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    model = load_model("en50318", 10).with_element_length(1.0)
    v, sec = 320 / 3.6, (110.0, 440.0)
    res = simulate(model, [Scenario(v, (Defect(5, 4, 0.007),))], device="cpu", section_m=sec, workers=1)
    run = res.runs[0]
    f = run.contact_force_N + np.random.default_rng(4).normal(0, 5.0, run.contact_force_N.shape)
    reported = 1.01 * v
    trace = Trace((run.x_m - run.x_m[0]) / reported, run.x_m.copy(), f, res.rate_hz, reported, sec)
    t = time.perf_counter()
    out = identify_line(trace, model, device="cpu", workers=1)
    print(json.dumps({"root": str(ROOT), "sections": [list(r.section_m) for r in out],
                      "lines": out[0].lines_simulated, "wall_s": time.perf_counter() - t, "seconds": out[0].seconds,
                      "found": [[(d.span, d.dropper, round(1e3 * d.dz_m, 2)) for d in r.defects] for r in out]}))


if __name__ == "__main__":
    main()
