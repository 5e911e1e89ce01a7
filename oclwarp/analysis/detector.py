"""Defect localisation from a contact-force trace (beyond the paper).

A defective dropper leaves a local disturbance in a force pattern that otherwise repeats span
after span: the dropper-interval component 'breaks' (paper §IV) and a local peak appears just
ahead of the dropper. The detector predicts the healthy force at every position, from a
healthy reference trace of the same line when one is given, else from the same trace one and
two spans before and after (median, so that a defect in one span does not spoil the prediction
of the others), and looks for where the measured force departs from that prediction.

anomaly(x): moving RMS, over one dropper interval, of the 20 Hz force minus its prediction.
location: the position of the anomaly's maximum. score: that maximum over the anomaly's median
level in the searched section (plus a floor of `floor_N`): a healthy trace scores about 1-3.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .stats import Filtered


@dataclass(frozen=True)
class Detection:
    flagged: bool
    location_m: float | None
    score: float
    x_m: np.ndarray  # positions of the anomaly curve
    anomaly_N: np.ndarray


def _predict_from_neighbours(x, f, span_m):
    """Median of the force one and two spans away (NaN where none is recorded)."""
    preds = []
    for k in (-2, -1, 1, 2):
        xs = x + k * span_m
        inside = (xs >= x[0]) & (xs <= x[-1])
        p = np.full_like(f, np.nan)
        p[inside] = np.interp(xs[inside], x, f)
        preds.append(p)
    preds = np.stack(preds)
    ok = np.sum(np.isfinite(preds), axis=0) >= 2
    out = np.full_like(f, np.nan)
    out[ok] = np.nanmedian(preds[:, ok], axis=0)
    return out


def _filtered(trace, rate_hz) -> Filtered:
    if isinstance(trace, Filtered):
        return trace
    x, force = trace
    return Filtered.of(np.arange(len(x)) / rate_hz, x, force, rate_hz)


def locate_defect(x, force, rate_hz, *, span_m: float, dropper_interval_m: float, section=None, reference=None,
                  threshold=4.0, floor_N=0.5, filtered: Filtered | None = None) -> Detection:
    """x, force: raw trace (>= 200 Hz) of a pantograph at constant speed; span_m and
    dropper_interval_m: the line's (`Catenary.typical_span_m`, `dropper_interval_m`; the anomaly's
    window is one dropper interval); reference: (x, force) of a healthy run of the same line, or
    its `Filtered` (a study filters it once), or None. section: (x0, x1) searched (default: the
    whole trace minus two dropper intervals at each end with a reference, one span without).
    filtered: this trace's `Filtered`, where the caller has it."""
    window_m = dropper_interval_m
    flt = _filtered((x, force), rate_hz) if filtered is None else filtered
    order = np.argsort(flt.x_m)
    xs, fs = flt.x_m[order], flt.force_N[order]
    if reference is not None:
        ref = _filtered(reference, rate_hz)
        pred = np.interp(xs, ref.x_m, ref.force_N, left=np.nan, right=np.nan)
    else:
        pred = _predict_from_neighbours(xs, fs, span_m)
    r = fs - pred
    dx = float(np.median(np.diff(xs)))
    width = max(1, int(round(window_m / dx)))
    good = np.isfinite(r)
    ms = ndimage.uniform_filter1d(np.where(good, r, 0.0) ** 2, width) / \
        np.maximum(ndimage.uniform_filter1d(good.astype(float), width), 1e-9)
    rms = np.sqrt(np.maximum(ms, 0.0))  # the running mean may round below zero
    rms[~good] = np.nan
    if section is None:
        # a reference cancels the start transient (not the filter's edge effects, two dropper
        # intervals at the ends); the span prediction needs a span each side
        margin = 2 * window_m if reference is not None else span_m
        covered = xs[np.isfinite(pred)] if reference is not None else xs  # where both traces exist
        if covered.size == 0:
            return Detection(False, None, 0.0, xs, np.full_like(xs, np.nan))
        section = (covered[0] + margin, covered[-1] - margin)
    x0, x1 = section
    sel = (xs >= x0) & (xs <= x1) & np.isfinite(rms)
    if not sel.any():
        return Detection(False, None, 0.0, xs, rms)
    a = rms[sel]
    k = int(np.argmax(a))
    score = float(a[k] / (np.median(a) + floor_N))
    flagged = score >= threshold
    return Detection(flagged, float(xs[sel][k]) if flagged else None, score, xs, rms)
