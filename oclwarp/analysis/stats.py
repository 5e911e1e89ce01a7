"""Contact-force analysis: EN 50318-style statistics over an analysis section.

The raw contact force (>= 1 kHz, each sample the mean over its solver steps) is low-passed at
20 Hz with a zero-phase Butterworth filter and taken at 200 Hz (paper §III.B); the statistics
are over the samples whose pantograph position lies in the section.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy import signal

CUTOFF_HZ = 20.0
STATS_RATE_HZ = 200.0


def central_section(support_x) -> tuple[float, float]:
    """The central two spans of a line with supports at support_x (the EN 50318 analysis
    section of the 10-span model): about the middle support, or from the middle of the span
    before the middle one to the middle of the span after it where the count is odd; the one
    span of a one-span line."""
    x = [float(v) for v in support_x]
    n = len(x) - 1
    if n == 1:
        return x[0], x[1]
    m = n // 2
    if n % 2 == 0:
        return x[m - 1], x[m + 1]
    return 0.5 * (x[m - 1] + x[m]), 0.5 * (x[m + 1] + x[m + 2])


@functools.lru_cache(maxsize=64)
def _butter_sos(cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """The filter's design (a millisecond: most of a study's analysis of one trace when redone
    for every call); the same arguments give the same coefficients."""
    return signal.butter(4, cutoff_hz, fs=rate_hz, output="sos")


def lowpass(force: np.ndarray, rate_hz: float, cutoff_hz: float = CUTOFF_HZ) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass (forward-backward, so order 8 in effect)."""
    sos = _butter_sos(float(cutoff_hz), float(rate_hz)).copy()  # scipy takes it writeable
    n = np.shape(force)[-1]
    return signal.sosfiltfilt(sos, force, axis=-1, padlen=min(n - 1, 3 * (2 * len(sos) + 1)))


def filtered_at_stats_rate(t, x, force, rate_hz, cutoff_hz: float = CUTOFF_HZ):
    """Low-passed force taken at 200 Hz, with the matching times and positions. force (and x)
    may hold several traces of one length, (..., samples): one filter call for them all."""
    step = max(1, int(round(rate_hz / STATS_RATE_HZ)))
    f = lowpass(force, rate_hz, cutoff_hz)
    return t[..., ::step], x[..., ::step], f[..., ::step]


@dataclass(frozen=True)
class Filtered:
    """A raw trace's force low-passed and taken at 200 Hz (`filtered_at_stats_rate`), with its
    times and positions: what the statistics, the local peak and the detector read. Made once
    per trace (`of`), or for a batch's traces in one filter call (`of_batch`: a filtering's
    fixed cost, a millisecond, is most of a 3 s trace's)."""

    t_s: np.ndarray
    x_m: np.ndarray
    force_N: np.ndarray

    @classmethod
    def of(cls, t, x, force, rate_hz) -> "Filtered":
        return cls(*filtered_at_stats_rate(np.asarray(t, float), np.asarray(x, float), np.asarray(force, float),
                                           rate_hz))

    @classmethod
    def of_batch(cls, t, x, force, rate_hz) -> list["Filtered"]:
        """x, force: (traces, samples); t: (samples,). A trace with NaN gives NaN alone."""
        ts, xs, fs = filtered_at_stats_rate(np.asarray(t, float), np.asarray(x, float), np.asarray(force, float),
                                            rate_hz)
        return [cls(ts, xs[k], fs[k]) for k in range(fs.shape[0])]


# the keys of `contact_stats`, in this order
STAT_KEYS = ("mean_N", "std_N", "max_N", "min_N", "stat_max_N", "stat_min_N", "contact_loss_pct", "max_uplift_mm")


def contact_stats(t, x, force, rate_hz, section, uplift_support=None, support_x=None, uplift_window_m=None,
                  filtered: Filtered | None = None) -> dict:
    """Statistics of one run: mean, std, max, min, mean +- 3 sigma (N), contact loss (% of raw
    samples in the section with no contact), maximum uplift of the registration points inside the
    section over the whole run (mm). uplift_window_m: count a registration point's uplift only
    while this pantograph (at x) is within that distance of it (a train's several pantographs
    each get the uplift of their own passage). filtered: this trace's `Filtered`, where the
    caller has it."""
    x0, x1 = section
    filtered = Filtered.of(t, x, force, rate_hz) if filtered is None else filtered
    xs, fs = filtered.x_m, filtered.force_N
    sel = (xs >= x0) & (xs <= x1)
    if not sel.any():
        raise ValueError(f"no samples inside the analysis section [{x0}, {x1}] m")
    f = fs[sel]
    mean, std = float(f.mean()), float(f.std())
    raw = force[(x >= x0) & (x <= x1)]
    out = {"mean_N": mean, "std_N": std, "max_N": float(f.max()), "min_N": float(f.min()),
           "stat_max_N": mean + 3 * std, "stat_min_N": mean - 3 * std,
           "contact_loss_pct": float(100.0 * np.mean(raw <= 0.0))}
    if uplift_support is not None:
        inside = (support_x >= x0) & (support_x <= x1)
        up = uplift_support[:, inside]
        if uplift_window_m is not None:
            up = np.where(np.abs(x[:, None] - support_x[None, inside]) <= uplift_window_m, up, -np.inf)
        out["max_uplift_mm"] = float(1e3 * np.max(up)) if inside.any() else float("nan")
    return out
