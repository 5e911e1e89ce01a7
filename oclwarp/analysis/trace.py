"""A contact-force trace from a file, and its whole analysis: statistics, PSD peaks, detector.

A run file of oclwarp (`SimulationResult.save`) carries the line's geometry (span length and
dropper interval); a measured trace does not, and takes it from the line's model.
"""
from __future__ import annotations

import math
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

    span_m: float  # the typical (median) span
    dropper_interval_m: float
    spans_m: tuple = ()  # the distinct span lengths the trace passed, where they differ (else ())
    overlaps_m: tuple = ()  # (x0, x1) of every overlap of the line's tension sections

    def __post_init__(self):
        if len(self.spans_m) < 2:  # one length passed is the typical span's: a uniform line's geometry
            object.__setattr__(self, "spans_m", ())

    @staticmethod
    def of(catenary: Catenary, section=None) -> "LineGeometry":
        x0, x1 = section or (0.0, catenary.length_m)
        return LineGeometry(catenary.typical_span_m, catenary.dropper_interval_m, catenary.span_lengths_in(x0, x1),
                            catenary.overlaps_m)

    @property
    def passed_spans(self) -> tuple:
        """The span lengths whose wavelengths a trace's PSD marks."""
        return self.spans_m or (self.span_m,)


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


MIN_RATE_HZ = 100.0  # a contact-force trace's lowest sample rate (the analysis low-passes at 20 Hz)
RATE_JITTER = 0.01  # largest departure of a time step from the median step, relative
SPEED_AGREEMENT = 0.05  # a stored speed and the trace's x over t may differ by this fraction
MIN_FORCE_N = -10.0  # below this a contact force is no measuring noise: the file is wrong


def check_samples(path, t, x, f) -> None:
    """A trace's samples as a contact-force trace has them: time increasing at one rate of at
    least MIN_RATE_HZ (in seconds), the pantograph moving along the line, no pushing force."""
    dt = np.diff(t)
    if not np.all(dt > 0):
        raise InputFileError(f"{path}: t_s must increase from sample to sample")
    step = float(np.median(dt))
    if 1.0 / step < MIN_RATE_HZ:
        raise InputFileError(f"{path}: t_s is sampled at {1.0 / step:g} Hz; allowed >= {MIN_RATE_HZ:g} Hz "
                             f"(is t_s in seconds?)")
    if np.abs(dt - step).max() > RATE_JITTER * step:
        raise InputFileError(f"{path}: t_s is not sampled at one rate: its steps range {dt.min():.6g} .. "
                             f"{dt.max():.6g} s around {step:.6g} s; allowed within {100 * RATE_JITTER:g} %")
    if not np.all(np.diff(x) > 0):
        raise InputFileError(f"{path}: x_m must increase from sample to sample (the pantograph moving along the "
                             f"line); it holds {int(np.sum(np.diff(x) <= 0))} step(s) that do not")
    if f.min() < MIN_FORCE_N:
        raise InputFileError(f"{path}: contact_force_N reaches {f.min():.1f} N: a contact force only presses "
                             f"(allowed >= {MIN_FORCE_N:g} N, measuring noise about 0)")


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
    check_samples(path, t, x, f)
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
    own = float((x[-1] - x[0]) / (t[-1] - t[0]))
    if abs(own - speed) > SPEED_AGREEMENT * speed:
        raise InputFileError(f"{path}: the stored speed {3.6 * speed:g} km/h and the trace's own x over t "
                             f"({3.6 * own:.4g} km/h) disagree by more than {100 * SPEED_AGREEMENT:g} %: one of them "
                             f"is wrong (is t_s in seconds, x_m in metres?)")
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
        spans = tuple(float(v) for v in np.ravel(_numeric(path, "span_lengths_m", z["span_lengths_m"]))) \
            if "span_lengths_m" in z else ()
        overlaps = tuple(tuple(float(v) for v in row) for row in np.asarray(z["overlaps_m"], float).reshape(-1, 2)) \
            if "overlaps_m" in z else ()
        trace.geometry = LineGeometry(span, interval, spans, overlaps)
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
    reference: Trace | None = None  # the healthy trace the detector compared against

    def report(self) -> dict:
        """The `oclwarp analyse --json` payload."""
        d = self.detection
        return {"distance_m": self.trace.distance_m, "stats": self.stats, "section_m": list(self.section_m), "speed_kmh": self.trace.speed_m_s * 3.6,
                "span_m": self.geometry.span_m, "dropper_interval_m": self.geometry.dropper_interval_m,
                "psd": {"peaks": [{"frequency_hz": p.frequency_hz, "wavelength_m": p.wavelength_m, "power": p.power,
                                   "marks": p.near} for p in self.peaks]},
                "detector": {"flagged": d.flagged, "location_m": d.location_m, "score": d.score}}


def _check_reference(trace: Trace, reference: Trace, geo: LineGeometry) -> None:
    """A healthy reference must be of the trace's line: the same span and dropper interval, the
    same section, and cover the trace's section."""
    ref_geo = reference.geometry or geo
    for name, a, b in (("span length", geo.span_m, ref_geo.span_m),
                       ("dropper interval", geo.dropper_interval_m, ref_geo.dropper_interval_m)):
        if not math.isclose(a, b, rel_tol=1e-6):
            raise OptionError(f"reference: its line's {name} is {b:g} m, the trace's {a:g} m: give a healthy trace of "
                              f"the same line", field="reference")
    if trace.section_m and reference.section_m and not np.allclose(trace.section_m, reference.section_m, atol=1e-6):
        raise OptionError(f"reference: its section is {reference.section_m[0]:g} .. {reference.section_m[1]:g} m, the "
                          f"trace's {trace.section_m[0]:g} .. {trace.section_m[1]:g} m: give a healthy trace of the same "
                          f"section", field="reference")


def analyse_trace(trace: Trace, reference: Trace | None = None, geometry: Catenary | None = None) -> TraceAnalysis:
    """Statistics over the trace's section (default: its middle half), the PSD's peaks with the
    line's span and dropper-interval wavelengths marked, and the defect detector (against a
    healthy `reference` trace of the same line where one is given). geometry: the line's model,
    where the trace does not carry its geometry."""
    geo = trace.geometry or (LineGeometry.of(geometry, trace.section_m) if geometry is not None else None)
    if geo is None:
        raise OptionError("the trace carries no line geometry (span_length_m, dropper_interval_m): give the model",
                          field="model")
    if reference is not None:
        _check_reference(trace, reference, geo)
    x, f, rate = trace.x_m, trace.force_N, trace.rate_hz
    section = trace.section_m or (x[0] + 0.25 * (x[-1] - x[0]), x[0] + 0.75 * (x[-1] - x[0]))
    inside = (x >= section[0]) & (x <= section[1])
    if inside.sum() < 50:
        raise OptionError(f"the analysis section {section[0]:g} .. {section[1]:g} m holds {int(inside.sum())} samples "
                          f"of the trace ({x.min():g} .. {x.max():g} m); allowed: a section with >= 50")
    stats = contact_stats(trace.t_s, x, f, rate, section, trace.uplift_support_m, trace.support_x_m,
                          trace.uplift_window_m)
    spec = welch_psd(f[inside], rate, trace.speed_m_s)
    peaks: list[Peak] = find_peaks(spec, geo.passed_spans, geo.dropper_interval_m)
    ref = None if reference is None else (reference.x_m, reference.force_N)
    det = locate_defect(x, f, rate, span_m=geo.span_m, dropper_interval_m=geo.dropper_interval_m, reference=ref,
                        section=section)
    return TraceAnalysis(trace, geo, section, stats, spec, peaks, det, reference)
