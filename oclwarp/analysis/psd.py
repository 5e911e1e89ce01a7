"""Power spectral density of the contact force against temporal and spatial frequency.

At constant speed v a wavelength lambda along the line shows at f = v / lambda: the span (55 m
on en50318) and the dropper interval (5.75 m) are the OCL's two structural wavelengths.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class Peak:
    frequency_hz: float
    wavelength_m: float
    power: float  # N^2/Hz
    near: str | None  # "span", "dropper interval" or None


@dataclass(frozen=True)
class Spectrum:
    frequency_hz: np.ndarray
    power: np.ndarray  # N^2/Hz
    speed_m_s: float

    @property
    def spatial_frequency_per_m(self):
        return self.frequency_hz / self.speed_m_s


def welch_psd(force, rate_hz, speed_m_s, segment_s=None, oversample=8) -> Spectrum:
    """Welch estimate (Hann, 50 % overlap) of the mean-removed force; one segment by default, so
    that the span frequency (about 1.6 Hz at 320 km/h) is resolved over a short section."""
    f = np.asarray(force, float)
    f = f - f.mean()
    nper = f.size if segment_s is None else min(f.size, int(round(segment_s * rate_hz)))
    fr, p = signal.welch(f, fs=rate_hz, window="hann", nperseg=nper, noverlap=nper // 2,
                         nfft=oversample * nper, detrend="linear")
    return Spectrum(fr, p, float(speed_m_s))


def find_peaks(spec: Spectrum, spans_m, dropper_interval_m: float, max_hz=40.0, n=6,
               tolerance=0.15) -> list[Peak]:
    """The n strongest local maxima below max_hz. For the line's structural wavelengths (each
    span length passed, `spans_m`, and the dropper interval) the strongest peak within
    `tolerance` (relative) of each is marked with its name ('span', or 'span 63 m' where the
    spans passed differ)."""
    spans_m = tuple(np.atleast_1d(spans_m))
    sel = (spec.frequency_hz > 0) & (spec.frequency_hz <= max_hz)
    fr, p = spec.frequency_hz[sel], spec.power[sel]
    idx, _ = signal.find_peaks(p)
    idx = idx[np.argsort(p[idx])[::-1][:n]]
    lam = spec.speed_m_s / fr[idx]
    mark = {}
    names = [(w, "span" if len(spans_m) == 1 else f"span {w:g} m") for w in spans_m]
    for w, name in names + [(dropper_interval_m, "dropper interval")]:
        close = np.flatnonzero(np.abs(lam - w) <= tolerance * w)
        if close.size:
            mark[int(close[np.argmax(p[idx][close])])] = name
    order = np.argsort(fr[idx])
    return [Peak(float(fr[idx][k]), float(lam[k]), float(p[idx][k]), mark.get(int(k))) for k in order]
