"""A contact-force trace from a file, and its whole analysis: statistics, PSD peaks, detector.

A run file of oclwarp (`SimulationResult.save`) carries the line's geometry (span length and
dropper interval); a measured trace does not, and takes it from the line's model.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputFileError, OptionError, check_speed
from ..io import read_npz
from ..model import Catenary
from ..results import passage_window_m
from .detector import Detection, locate_defect
from .psd import Peak, Spectrum, find_peaks, welch_psd
from .stats import contact_stats


@dataclass(frozen=True)
class LineGeometry:
    """The structural wavelengths of a line, as the analysis needs them."""

    span_m: float
    dropper_interval_m: float

    @staticmethod
    def of(catenary: Catenary) -> "LineGeometry":
        return LineGeometry(catenary.span_length_m, catenary.dropper_interval_m)


@dataclass
class Trace:
    """One pantograph's contact force along the line (raw samples)."""

    t_s: np.ndarray
    x_m: np.ndarray
    force_N: np.ndarray
    rate_hz: float
    speed_m_s: float
    section_m: tuple | None = None
    geometry: LineGeometry | None = None
    uplift_support_m: np.ndarray | None = None  # (samples, supports) registration-point uplift
    support_x_m: np.ndarray | None = None
    distance_m: float = 0.0  # behind the train's leading pantograph
    uplift_window_m: float | None = None  # a train's pantograph: its own passages' uplift only


def _numeric(path, name, a, ndim=None) -> np.ndarray:
    if not (np.issubdtype(a.dtype, np.number) and not np.issubdtype(a.dtype, np.complexfloating)):
        raise InputFileError(f"{path}: {name} holds {a.dtype} values; allowed: real numbers")
    a = a.astype(float)
    if ndim is not None and a.ndim != ndim:
        raise InputFileError(f"{path}: {name} has shape {a.shape}; allowed: a {ndim}-D array")
    if not np.all(np.isfinite(a)):
        raise InputFileError(f"{path}: {name} holds {int(np.sum(~np.isfinite(a)))} NaN or infinite value(s); "
                         f"allowed: finite numbers")
    return a


def _first(path, name, a) -> np.ndarray:
    """A numeric array that holds at least one value (its values, flat)."""
    v = np.ravel(_numeric(path, name, a))
    if v.size == 0:
        raise InputFileError(f"{path}: {name} is empty; allowed: a number")
    return v


def pantograph_count(path: str) -> int:
    """Pantographs whose traces a file holds (a run file of a train; 1 for any other trace)."""
    z = read_npz(path)
    return int(np.size(z["pantograph_distance_m"])) if "pantograph_distance_m" in z else 1


def load_trace(path: str, row: int = 0, pantograph: int = 0) -> Trace:
    """t_s, x_m, contact_force_N (and, where present, speed, section, the line's geometry and the
    registration uplift) of an .npz; a batch file gives its row `row`, a train's file its
    pantograph `pantograph` (0: the leading one). Missing, non-numeric, misshapen or non-finite
    arrays are errors that name them."""
    z = read_npz(path)
    missing = [k for k in ("t_s", "x_m", "contact_force_N") if k not in z]
    if missing:
        raise InputFileError(f"{path}: missing array(s) {', '.join(missing)} (needs t_s, x_m, contact_force_N)")
    P = int(np.size(z["pantograph_distance_m"])) if "pantograph_distance_m" in z else 1
    if not 0 <= pantograph < P:
        raise InputFileError(f"{path}: pantograph {pantograph + 1} is out of range: the file holds 1 .. {P}")
    batch_ndim = 3 if P > 1 else 2  # a batch file's per-pantograph arrays: (B[, P], samples)

    def pick(a):
        a = a[row] if a.ndim == batch_ndim else a
        return a[pantograph] if P > 1 and a.ndim == 2 else a
    t = _numeric(path, "t_s", z["t_s"], 1)
    x, f = (_numeric(path, k, pick(z[k]), 1) for k in ("x_m", "contact_force_N"))
    if not (t.shape == x.shape == f.shape) or t.size < 50:
        raise InputFileError(f"{path}: t_s, x_m and contact_force_N must be equal-length 1-D traces of >= 50 samples")
    if not np.all(np.diff(t) > 0):
        raise InputFileError(f"{path}: t_s must increase from sample to sample")
    if "speed_kmh" in z:
        speed = float(_first(path, "speed_kmh", z["speed_kmh"])[0]) / 3.6
    elif "speed_m_s" in z:
        v = _first(path, "speed_m_s", z["speed_m_s"])
        speed = float(v[row if v.size > 1 else 0])
    else:
        speed = float((x[-1] - x[0]) / (t[-1] - t[0]))
    try:
        check_speed(speed)
    except OptionError as exc:
        raise InputFileError(f"{path}: the trace's {exc}") from None
    section = None
    if "section_m" in z:
        section = tuple(float(v) for v in np.ravel(_numeric(path, "section_m", z["section_m"])))
        if len(section) != 2 or not section[0] < section[1]:
            raise InputFileError(f"{path}: section_m {section} must be two positions x0 < x1, m")
    trace = Trace(t, x, f, 1.0 / float(np.median(np.diff(t))), speed, section)
    if "span_length_m" in z and "dropper_interval_m" in z:
        span, interval = (float(_first(path, k, z[k])[0]) for k in ("span_length_m", "dropper_interval_m"))
        if not 0.0 < interval < span:
            raise InputFileError(f"{path}: span_length_m {span:g} and dropper_interval_m {interval:g} must satisfy "
                             f"0 < interval < span")
        trace.geometry = LineGeometry(span, interval)
    if "uplift_support_m" in z and "support_x_m" in z:
        u = z["uplift_support_m"]
        trace.uplift_support_m, trace.support_x_m = (u[row] if u.ndim == 3 else u), z["support_x_m"]
    if P > 1:
        distances = _numeric(path, "pantograph_distance_m", z["pantograph_distance_m"], 1)
        trace.distance_m = float(distances[pantograph])
        trace.uplift_window_m = passage_window_m(distances, trace.geometry.span_m if trace.geometry else np.inf)
    return trace


@dataclass
class TraceAnalysis:
    trace: Trace
    geometry: LineGeometry
    section_m: tuple
    stats: dict
    spectrum: Spectrum
    peaks: list = field(default_factory=list)  # of Peak
    detection: Detection | None = None

    def report(self) -> dict:
        """The `oclwarp analyse --json` payload."""
        d = self.detection
        return {"distance_m": self.trace.distance_m, "stats": self.stats, "section_m": list(self.section_m), "speed_kmh": self.trace.speed_m_s * 3.6,
                "span_m": self.geometry.span_m, "dropper_interval_m": self.geometry.dropper_interval_m,
                "psd": {"peaks": [{"frequency_hz": p.frequency_hz, "wavelength_m": p.wavelength_m, "power": p.power,
                                   "marks": p.near} for p in self.peaks]},
                "detector": {"flagged": d.flagged, "location_m": d.location_m, "score": d.score}}


def analyse_trace(trace: Trace, reference: Trace | None = None, geometry: Catenary | None = None) -> TraceAnalysis:
    """Statistics over the trace's section (default: its middle half), the PSD's peaks with the
    line's span and dropper-interval wavelengths marked, and the defect detector (against a
    healthy `reference` trace of the same line where one is given). geometry: the line's model,
    where the trace does not carry its geometry."""
    geo = trace.geometry or (LineGeometry.of(geometry) if geometry is not None else None)
    if geo is None:
        raise OptionError("the trace carries no line geometry (span_length_m, dropper_interval_m): give the model",
                          field="model")
    x, f, rate = trace.x_m, trace.force_N, trace.rate_hz
    section = trace.section_m or (x[0] + 0.25 * (x[-1] - x[0]), x[0] + 0.75 * (x[-1] - x[0]))
    inside = (x >= section[0]) & (x <= section[1])
    if inside.sum() < 50:
        raise OptionError(f"the analysis section {section[0]:g} .. {section[1]:g} m holds {int(inside.sum())} samples "
                          f"of the trace ({x.min():g} .. {x.max():g} m); allowed: a section with >= 50")
    stats = contact_stats(trace.t_s, x, f, rate, section, trace.uplift_support_m, trace.support_x_m,
                          trace.uplift_window_m)
    spec = welch_psd(f[inside], rate, trace.speed_m_s)
    peaks: list[Peak] = find_peaks(spec, geo.span_m, geo.dropper_interval_m)
    ref = None if reference is None else (reference.x_m, reference.force_N)
    det = locate_defect(x, f, rate, span_m=geo.span_m, dropper_interval_m=geo.dropper_interval_m, reference=ref,
                        section=section)
    return TraceAnalysis(trace, geo, section, stats, spec, peaks, det)
