"""The errors oclwarp raises on purpose, by kind, and the limits that several modules check.

Every one is an `OclwarpError`: the command line prints it as one line (exit 2), adding the
option's flag where it maps that option to the error's `field`. The core words its messages
in its own terms (the field and its value, in SI), never in the command line's flags.

- `ModelError`: model data (a description, a defect, an irregular line) out of its range.
- `ShapeError`: a line that cannot be built as designed (TCUD: a dropper would have to push).
- `OptionError`: a setting of a run, a study or a search out of its range, or settings that
  do not fit together.
- `InputFileError`: a file that cannot be read, or is not what it should be (a trace, a saved
  shape, a model file, a study's table).
- `StudyError`: a study held by another process, or one whose inputs differ from those on disk.
- `ClusterError`: a cluster that cannot be reached, or that lacks what the study needs.
"""
from __future__ import annotations

import math


class OclwarpError(Exception):
    """An input oclwarp cannot take; `field` names the setting it is about, where one is."""

    def __init__(self, message: str, *, field: str | None = None):
        super().__init__(message)
        self.field = field


class ModelError(OclwarpError, ValueError):
    """Model data outside its allowed range (the field and the range named)."""


class ShapeError(OclwarpError, RuntimeError):
    """The design cannot be met: names the element and the reason."""


class OptionError(OclwarpError, ValueError):
    """A setting out of range, or settings that do not fit together."""


class InputFileError(OclwarpError, ValueError):
    """A file that cannot be read or is not of its kind (the path named)."""


class StudyError(OclwarpError):
    """A study held by another process, or one that differs from the one on disk."""


class ClusterError(OclwarpError):
    """A cluster that cannot be reached or lacks what is asked of it."""


# the speed of a run along the line, m/s: 540 km/h, well past any line's design speed
MAX_SPEED_M_S = 150.0


def check_speed(speed_m_s, *, moving: bool = True, field: str = "speed_m_s") -> float:
    """A train speed in range (m/s): 0 < v <= MAX_SPEED_M_S, or 0 <= v where moving is False."""
    v = speed_m_s
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v <= MAX_SPEED_M_S
    ok = ok and (v > 0.0 if moving else v >= 0.0)
    if not ok:
        shown = f"{v * 3.6:g} km/h" if isinstance(v, (int, float)) else repr(v)
        allowed = f"0 < v <= {MAX_SPEED_M_S * 3.6:g}" if moving else f"0 .. {MAX_SPEED_M_S * 3.6:g}"
        raise OptionError(f"speed {shown} is out of range: allowed {allowed} km/h", field=field)
    return float(v)


def check_range(name: str, value, lo, hi, unit: str = "", *, integer: bool = False, kind=OptionError):
    """value within lo .. hi (an int where integer), else a `kind` error naming name and the range."""
    good = isinstance(value, int if integer else (int, float)) and not isinstance(value, bool)
    good = good and (integer or math.isfinite(value)) and lo <= value <= hi
    if not good:
        u = f" {unit}" if unit else ""
        raise kind(f"{name} {value!r} is out of range: allowed {lo:g} .. {hi:g}{u}", field=name)
    return value
