"""What a finished study's table says: samples ok and failed (by kind), the detector's hit rate,
the range of the local peak."""
from __future__ import annotations

from collections import Counter

import numpy as np

from .storage import read_table


def failure_reason(status: str) -> str:
    """A failed sample's status reduced to its kind (divergence, infeasible design, ...)."""
    return "diverged" if status.startswith("diverged") else status.split(":")[0].strip()


def report_summary(path) -> dict:
    t = read_table(path)
    status = t["status"]
    ok = [i for i, s in enumerate(status) if s == "ok"]
    hits = [t["detector_hit"][i] for i in ok]
    failures = dict(Counter(failure_reason(s) for s in status if s != "ok"))
    return {"ok": len(ok), "failed": len(status) - len(ok), "failures": failures,
            "detector_hit_rate": float(np.mean(hits)) if hits else None,
            "local_peak_N_range": [float(np.min([t["local_peak_N"][i] for i in ok])),
                                   float(np.max([t["local_peak_N"][i] for i in ok]))] if ok else None}
