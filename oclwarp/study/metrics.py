"""A sample's row of a study: its statistics, the local peak at its defects and the detector's
verdict; and a batch's rows as a table."""
from __future__ import annotations

import numpy as np

from .. import analysis
from ..analysis import STAT_KEYS
from ..analysis.detector import locate_defect


def peak_near(xs, fs, x_m: float, half_width_m: float) -> tuple[float, float]:
    """Largest force fs within half_width_m of x_m and the position xs where it is; (nan, nan)
    where no sample lies that close."""
    near = np.flatnonzero(np.abs(xs - x_m) <= half_width_m)
    if not near.size:
        return float("nan"), float("nan")
    k = near[np.argmax(fs[near])]
    return float(fs[k]), float(xs[k])


def local_peak(x, force, rate_hz, defects, catenary, filtered: analysis.Filtered | None = None) -> float:
    """Largest 20 Hz force within one dropper interval of any defective dropper (paper Fig. 12).
    filtered: the trace's `analysis.Filtered`, where the caller has it."""
    if filtered is None:
        filtered = analysis.Filtered.of(np.arange(len(x)) / rate_hz, x, force, rate_hz)
    xs, fs = filtered.x_m, filtered.force_N
    peaks = [peak_near(xs, fs, catenary.dropper_x(d.span, d.dropper), catenary.dropper_interval_m)[0] for d in defects]
    peaks = [p for p in peaks if not np.isnan(p)]
    return max(peaks) if peaks else float("nan")


def sample_row(run, rate_hz, defects, reference, c, filtered=None) -> dict:
    """A sample's row; reference: the healthy trace, raw (x, force) or `analysis.Filtered`;
    filtered: the run's leading trace's `analysis.Filtered`, where the caller has it (else the
    local peak and the detector each filter it)."""
    if run.diverged_at_s is not None or run.stats is None:
        return {"status": f"diverged at t = {run.diverged_at_s} s"}
    row = dict(run.stats)
    for q, p in enumerate(run.trailing, start=2):  # the leading pantograph's are the plain columns
        row.update({f"pantograph{q}_{k}": v for k, v in (p.stats or {}).items()})
    row["local_peak_N"] = local_peak(run.x_m, run.contact_force_N, rate_hz, defects, c, filtered)
    det = locate_defect(run.x_m, run.contact_force_N, rate_hz, span_m=c.typical_span_m,
                        dropper_interval_m=c.dropper_interval_m, reference=reference, filtered=filtered)
    row["detector_flagged"] = det.flagged
    row["detector_location_m"] = det.location_m
    row["detector_score"] = det.score
    true = [c.dropper_x(d.span, d.dropper) for d in defects]
    row["detector_hit"] = bool(det.flagged and min(abs(det.location_m - x) for x in true) <= c.dropper_interval_m)
    return row


def batch_table(idx, defect_sets, rows, pantographs: int = 1):
    """The batch's columns: the defects, the leading pantograph's statistics, each further
    pantograph q's as pantograph{q}_<statistic>, the local peak and the detector (both on the
    leading pantograph's trace), the status."""
    import pyarrow as pa

    cols = {"sample": idx,
            "defect_span": [[d.span for d in defect_sets[i]] for i in idx],
            "defect_dropper": [[d.dropper for d in defect_sets[i]] for i in idx],
            "defect_dz_mm": [[d.dz_m * 1e3 for d in defect_sets[i]] for i in idx]}
    trailing = tuple(f"pantograph{q}_{k}" for q in range(2, pantographs + 1) for k in STAT_KEYS)
    for key in STAT_KEYS + trailing + ("local_peak_N", "detector_score", "detector_location_m"):
        cols[key] = pa.array([rows[i].get(key) for i in idx], type=pa.float64())
    for key in ("detector_flagged", "detector_hit"):
        cols[key] = pa.array([rows[i].get(key) for i in idx], type=pa.bool_())
    cols["status"] = [rows[i]["status"] for i in idx]
    return pa.table(cols)
