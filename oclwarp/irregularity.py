"""Contact wires that deviate from the design at every dropper: measured heights or a random line.

An irregularity is a height deviation of the contact wire at every dropper, built into the TCUD
targets exactly as a single dropper defect is (`tcud`): so it is a tuple of `Defect`s, one per
dropper, and everything that takes defects (shape, simulate, montecarlo) takes it.
- from a file: CSV of position (m) and deviation (mm), `x_m,dz_mm`, one point a row, a header
  line allowed; taken at every dropper by linear interpolation between the file's points (a
  dropper outside the file's range is an error that says which);
- at random: a zero-mean Gaussian line with standard deviation STD_MM and exponential
  correlation exp(-|dx| / CORR_M) between droppers (seeded: the same seed, the same line).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from .errors import InputFileError, ModelError, OptionError
from .model import Catenary, Defect

__all__ = ["parse", "from_csv", "random_line", "random_lines", "combine", "dropper_points", "given_the_others"]

MAX_STD_MM = 50.0
MAX_CORR_M = 10_000.0


def dropper_points(c: Catenary) -> list[tuple[int, int, float]]:
    """(span, dropper, x_m) of every dropper of the line, 1-based, by position."""
    return [(s, d, c.dropper_x(s, d)) for s in range(1, c.spans + 1)
            for d in range(1, c.droppers_in(s) + 1)]


def _defects(c: Catenary, dz_m) -> tuple:
    return tuple(Defect(s, d, float(z)) for (s, d, _), z in zip(dropper_points(c), dz_m) if z != 0.0)


def from_csv(path, c: Catenary) -> tuple:
    """The deviations of a measured line, interpolated at every dropper (see the module)."""
    p = Path(path)
    if not p.is_file():
        raise InputFileError(f"irregularity file {path}: no such file")
    rows = []
    try:
        with p.open(newline="", encoding="utf-8") as f:
            for n, row in enumerate(csv.reader(f), 1):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    x, dz = float(row[0]), float(row[1])
                except (ValueError, IndexError):
                    if n == 1:  # a header
                        continue
                    raise InputFileError(f"irregularity file {path}: line {n} is not 'x_m,dz_mm' numbers: {row!r}") from None
                if not (math.isfinite(x) and math.isfinite(dz) and abs(dz) <= 100.0):
                    raise InputFileError(f"irregularity file {path}: line {n}: x_m {x:g}, dz_mm {dz:g} out of range: "
                                     f"allowed finite x, |dz_mm| <= 100")
                rows.append((x, dz))
    except UnicodeDecodeError:
        raise InputFileError(f"irregularity file {path}: not a text CSV file") from None
    if len(rows) < 2:
        raise InputFileError(f"irregularity file {path}: needs at least two points (x_m,dz_mm)")
    x, dz = np.array(rows).T
    if not np.all(np.diff(x) > 0):
        raise InputFileError(f"irregularity file {path}: x_m must increase from row to row")
    pts = dropper_points(c)
    outside = [(s, d, xd) for s, d, xd in pts if not x[0] <= xd <= x[-1]]
    if outside:
        raise InputFileError(f"irregularity file {path}: the file covers {x[0]:g} .. {x[-1]:g} m; {len(outside)} dropper(s) "
                         f"lie outside it (first: span {outside[0][0]} dropper {outside[0][1]} at "
                         f"{outside[0][2]:g} m)")
    return _defects(c, np.interp([xd for _, _, xd in pts], x, dz) / 1e3)


def random_line(c: Catenary, std_m: float, corr_m: float, seed: int) -> tuple:
    """A seeded Gaussian line (see the module)."""
    if not (math.isfinite(std_m) and 0.0 <= std_m <= MAX_STD_MM / 1e3):
        raise ModelError(f"irregularity std {std_m * 1e3:g} mm is out of range: allowed 0 .. {MAX_STD_MM:g} mm",
                         field="irregularity")
    if not (math.isfinite(corr_m) and 0.0 < corr_m <= MAX_CORR_M):
        raise ModelError(f"irregularity correlation length {corr_m:g} m is out of range: allowed > 0 .. "
                         f"{MAX_CORR_M:g} m", field="irregularity")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise OptionError(f"seed {seed!r} is out of range: allowed an integer >= 0", field="seed")
    x = np.array([xd for _, _, xd in dropper_points(c)])
    cov = np.exp(-np.abs(x[:, None] - x[None, :]) / corr_m)
    L = np.linalg.cholesky(cov + 1e-12 * np.eye(len(x)))
    z = np.random.default_rng(seed).standard_normal(len(x))
    return _defects(c, np.round(std_m * (L @ z), 9))


def given_the_others(x_m, dz_m, std_m: float, corr_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Each dropper's deviation as every other dropper's tells it, on the Gaussian line of
    `random_line` (std_m, correlation corr_m) with deviations dz_m at positions x_m: the
    conditional mean and standard deviation at each, m. A dropper's deviation less that mean is
    the part of its irregularity that even a survey of every other dropper does not tell from a
    defect there (the exponential correlation is Markov: its two neighbours say all the others do)."""
    x, dz = np.asarray(x_m, float), np.asarray(dz_m, float)
    if not (std_m > 0.0 and corr_m > 0.0) or x.shape != dz.shape or x.size < 2:
        raise OptionError(f"given_the_others needs std_m > 0, corr_m > 0 and two or more droppers "
                          f"(std_m {std_m:g}, corr_m {corr_m:g}, {x.size} droppers)", field="irregularity")
    P = np.linalg.inv(std_m ** 2 * np.exp(-np.abs(x[:, None] - x[None, :]) / corr_m))
    d = np.diag(P)
    return dz - (P @ dz) / d, 1.0 / np.sqrt(d)


def random_lines(c: Catenary, std_m: float, corr_m: float, seed: int, n: int) -> list[tuple]:
    """n random lines of a Monte Carlo study, line i from the seed sequence (seed, i)."""
    return [random_line(c, std_m, corr_m, int(np.random.SeedSequence([seed, i]).generate_state(1)[0]))
            for i in range(n)]


def parse_random(text: str) -> tuple[float, float]:
    """random:STD_MM:CORR_M as (std_m, corr_m)."""
    parts = text.split(":")
    try:
        if len(parts) != 3 or parts[0] != "random":
            raise ValueError
        return float(parts[1]) / 1e3, float(parts[2])
    except ValueError:
        raise ModelError(f"irregularity {text!r}: expected random:STD_MM:CORR_M, e.g. random:5:20",
                         field="irregularity") from None


def combine(*defect_sets) -> tuple:
    """Defects of several sources on one line: the dz at a dropper is their sum."""
    line = {}
    for ds in defect_sets:
        for d in ds:
            line[(d.span, d.dropper)] = line.get((d.span, d.dropper), 0.0) + d.dz_m
    return tuple(Defect(s, k, round(z, 9)) for (s, k), z in sorted(line.items()) if z != 0.0)


def parse(text: str, c: Catenary, seed: int = 0) -> tuple:
    """`FILE.csv` or `random:STD_MM:CORR_M` (the --irregularity option) as defects."""
    if text.startswith("random:"):
        return random_line(c, *parse_random(text), seed)
    return from_csv(text, c)
