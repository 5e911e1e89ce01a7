"""Time the SPWVD of a 20 000-sample trace (default windows and the analysis pictures' windows).

    python scripts/bench_spwvd.py [--samples 20000] [--repeat 3]
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.analysis.spwvd import spwvd  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    x = np.random.default_rng(0).normal(size=a.samples)
    out = {}
    for name, kw in (("default windows", {}), ("pictures' windows (51, 255)", {"time_window": 51, "lag_window": 255})):
        best = np.inf
        for _ in range(a.repeat):
            t = time.perf_counter()
            spwvd(x, 200.0, **kw)
            best = min(best, time.perf_counter() - t)
        out[name] = round(best, 3)
    print(json.dumps({"samples": a.samples, "best_of": a.repeat, "seconds": out}))


if __name__ == "__main__":
    main()
