"""A study's analysis of one sample: its statistics and its table row, three ways side by side:
the filter designed at every call (as before `analysis.stats` kept the design), designed once
(each use of a trace filters it again: the statistics, the local peak, the detector and the
reference), and filtered once (`analysis.Filtered`: a batch's traces in one filter call, the
reference once), as the study does now.

    python scripts/bench_analysis.py [--element-m 0.5] [--repeats 50] [--out FILE.json]

One `en50318` run at 320 km/h (span 6, dropper 4 lowered 5 mm) and the healthy reference on
the CPU engine, float32; then, alternated three times, `contact_stats` and the study's row
(`montecarlo._sample_row`: local peak and detector against the reference) per sample for a
batch of `--repeats` copies of the run. Reports ms per sample and whether the ways give the
same row.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.analysis import stats  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.study.metrics import sample_row as _sample_row  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--element-m", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    m = load_model("en50318").with_element_length(a.element_m)
    v = 320 / 3.6
    defects = (Defect(6, 4, -0.005),)
    res = simulate(m, [Scenario(v), Scenario(v, defects)], device="cpu", precision=32)
    ref, run = (res.runs[0].x_m, res.runs[0].contact_force_N), res.runs[1]

    def each_use(n):
        out = []
        for _ in range(n):
            s = stats.contact_stats(run.t_s, run.x_m, run.contact_force_N, res.rate_hz, (220.0, 330.0))
            out.append((s, _sample_row(run, res.rate_hz, defects, ref, m.catenary)))
        return out

    def once(n):
        batch = stats.Filtered.of_batch(run.t_s, np.stack([run.x_m] * n), np.stack([run.contact_force_N] * n),
                                        res.rate_hz)
        fr = stats.Filtered.of(res.runs[0].t_s, *ref, res.rate_hz)
        return [(stats.contact_stats(run.t_s, run.x_m, run.contact_force_N, res.rate_hz, (220.0, 330.0),
                                     filtered=f), _sample_row(run, res.rate_hz, defects, fr, m.catenary, f))
                for f in batch]

    cached = stats._butter_sos
    ways = {"designed at every call": (lambda cutoff, rate: signal.butter(4, cutoff, fs=rate, output="sos"), each_use),
            "designed once": (cached, each_use), "filtered once, a batch in one call": (cached, once)}
    ms, rows = {k: [] for k in ways}, {}
    for _ in range(3):
        for name, (design, way) in ways.items():
            stats._butter_sos = design
            way(1)
            t = time.perf_counter()
            rows[name] = way(a.repeats)[-1]
            ms[name].append(1e3 * (time.perf_counter() - t) / a.repeats)
    stats._butter_sos = cached
    (s0, r0), *others = rows.values()
    same = all(s0 == s1 and all(r0[k] == r1[k] or (np.isnan(r0[k]) and np.isnan(r1[k])) for k in r0)
               for s1, r1 in others)
    first = list(ms.values())[0]
    rep = dict(element_m=a.element_m, samples_in_trace=len(run.x_m), batch=a.repeats, ms_per_sample=ms,
               same_results=bool(same),
               ratio_to_designed_at_every_call={k: [x / y for x, y in zip(first, v)] for k, v in ms.items()})
    print(json.dumps(rep, indent=1))
    if a.out:
        Path(a.out).write_text(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
