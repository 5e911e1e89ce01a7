"""A line span by span: the survey (model data), the line geometry every stage reads
(`Catenary.line`), and the survey table as CSV (docs/model.md, *Survey*).

The CSV holds one row per support and per dropper, by x:

    kind,x_m,height_m,stagger_m,encumbrance_m
    support,0.0,5.30,0.20,1.20
    dropper,4.5,5.300,,
    dropper,10.25,5.276,,
    ...
    support,55.0,5.30,-0.20,1.20

heights are the contact wire's design heights (m); a support's stagger (m, signed) and
encumbrance (the messenger's height above the contact wire there, m); a dropper's other
columns empty. `#` starts a comment line. Everything else of the line (wires, droppers' data,
stitch wire, ends) is the model's (`load_model("line.csv")` takes en50318's).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputFileError, ModelError

@dataclass(frozen=True)
class Survey:
    """A line as surveyed, support by support and dropper by dropper (docs/model.md, *Survey*):
    supports ((x_m, height_m, stagger_m, encumbrance_m), ...) from x = 0 by x, droppers
    ((x_m, height_m), ...) by x, each strictly inside a span; heights are the contact wire's
    design heights. A dropper within a stitch wire's reach hangs from it. None (empty): the line
    is generated from the catenary's uniform fields."""

    supports: tuple = ()
    droppers: tuple = ()

    @property
    def present(self) -> bool:
        return len(self.supports) > 0

    @property
    def spans(self) -> int:
        return len(self.supports) - 1


@dataclass(frozen=True)
class Line:
    """Span-by-span geometry (`Catenary.line`): per support its x, design contact-wire height,
    stagger and encumbrance; per span its droppers (x, design height, hangs from a stitch wire)
    by x."""

    support_x: tuple
    support_height: tuple
    support_stagger: tuple
    support_encumbrance: tuple
    droppers: tuple  # per span, a tuple of (x_m, height_m, on_stitch, tension section) by section, then x

    @staticmethod
    def of(c: "Catenary") -> "Line":
        """The line of c; over an overlap each span holds both sections' droppers (the earlier
        section's first, numbered on from them), each at its own section's design height."""
        if len(c.sections) == 1:
            return c.base_line
        base = c.base_line
        spans = [[] for _ in range(c.spans)]
        for sec in c.sections:
            x0 = base.support_x[sec.first]
            for j, ds in enumerate(c.section_catenary(sec.index).line.droppers):
                spans[sec.first + j].extend((x + x0, z, hang, sec.index) for x, z, hang, _ in ds)
        return Line(base.support_x, base.support_height, base.support_stagger, base.support_encumbrance,
                    tuple(tuple(d) for d in spans))

    @staticmethod
    def single(c: "Catenary") -> "Line":
        """The line of c as one tension section (its sections ignored)."""
        st = c.stitch
        if c.survey.present:
            sup = c.survey.supports
            sx = tuple(float(r[0]) for r in sup)
            half = 0.5 * st.length_m if st.present else -1.0
            spans = [[] for _ in range(len(sx) - 1)]
            for x, z in c.survey.droppers:
                k = int(np.searchsorted(sx, x)) - 1
                near = min(x - sx[k], sx[k + 1] - x)
                spans[k].append((float(x), float(z), bool(near < half), 0))
            return Line(sx, tuple(float(r[1]) for r in sup), tuple(float(r[2]) for r in sup),
                        tuple(float(r[3]) for r in sup), tuple(tuple(d) for d in spans))
        L, H = c.span_length_m, c.contact_wire_height_m
        own = [(x, z, False) for x, z in zip(c.dropper_positions_m, c.dropper_presag_m)]
        if st.present:
            own += [(o, z, True) for o, z in zip(st.dropper_offsets_m, st.dropper_presag_m)]
            own += [(L - o, z, True) for o, z in zip(st.dropper_offsets_m, st.dropper_presag_m)]
        own.sort()
        ns = c.spans + 1
        return Line(tuple(k * L for k in range(ns)), (H,) * ns,
                    tuple(c.stagger_m * (1.0 if k % 2 == 0 else -1.0) for k in range(ns)), (c.encumbrance_m,) * ns,
                    tuple(tuple(((span - 1) * L + x, H - z, hang, 0) for x, z, hang in own)
                          for span in range(1, c.spans + 1)))


SURVEY_LIMITS = {"span_m": (10.0, 100.0), "height_m": (3.0, 8.0), "stagger_m": (-0.4, 0.4),
                 "encumbrance_m": (0.3, 3.0)}


def check_survey(supports, droppers, label) -> None:
    """A survey's rows in order and in range; label(kind, i) names row i of kind 'support' or
    'dropper' in the error (a TOML path or a CSV line)."""
    def need(ok, kind, i, msg):
        if not ok:
            raise ModelError(f"{label(kind, i)}: {msg}")

    def number(kind, i, row, k, name):
        v = row[k]
        need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v), kind, i,
             f"{name} = {v!r} is not a finite number")
        return float(v)

    need(len(supports) >= 2, "support", len(supports), f"a survey needs at least 2 supports (got {len(supports)})")
    xs = []
    for i, row in enumerate(supports):
        need(isinstance(row, (list, tuple)) and len(row) == 4, "support", i,
             "must be (x_m, height_m, stagger_m, encumbrance_m)")
        x, h, y, e = (number("support", i, row, k, n)
                      for k, n in enumerate(("x_m", "height_m", "stagger_m", "encumbrance_m")))
        if i == 0:
            need(x == 0.0, "support", i, f"x_m = {x:g} must be 0 (the line starts at its first support)")
        else:
            lo, hi = SURVEY_LIMITS["span_m"]
            need(lo <= x - xs[-1] <= hi, "support", i, f"x_m = {x:g} makes a span of {x - xs[-1]:g} m after the "
                                                       f"support before (x_m = {xs[-1]:g}): allowed {lo:g} .. {hi:g} m, "
                                                       "in increasing order")
        for v, name in ((h, "height_m"), (y, "stagger_m"), (e, "encumbrance_m")):
            lo, hi = SURVEY_LIMITS[name]
            need(lo <= v <= hi, "support", i, f"{name} = {v:g} is out of range: allowed {lo:g} .. {hi:g}")
        xs.append(x)
    prev, counts = -math.inf, [0] * (len(xs) - 1)
    for i, row in enumerate(droppers):
        need(isinstance(row, (list, tuple)) and len(row) == 2, "dropper", i, "must be (x_m, height_m)")
        x, h = number("dropper", i, row, 0, "x_m"), number("dropper", i, row, 1, "height_m")
        need(x > prev, "dropper", i, f"x_m = {x:g} must be after the dropper before (x_m = {prev:g}): droppers in "
                                     "increasing order")
        k = int(np.searchsorted(xs, x)) - 1
        need(0 <= k < len(counts) and xs[k] < x < xs[k + 1], "dropper", i,
             f"x_m = {x:g} is outside every span: allowed strictly between two supports (0 .. {xs[-1]:g} m, not at one)")
        lo, hi = SURVEY_LIMITS["height_m"]
        need(lo <= h <= hi, "dropper", i, f"height_m = {h:g} is out of range: allowed {lo:g} .. {hi:g}")
        counts[k] += 1
        prev = x
    for k, n in enumerate(counts):
        need(n > 0, "support", k, f"the span after it ({xs[k]:g} .. {xs[k + 1]:g} m) has no dropper")


COLUMNS = ("kind", "x_m", "height_m", "stagger_m", "encumbrance_m")
KINDS = ("support", "dropper")


def read_survey_csv(path) -> Survey:
    """The survey of a CSV file; a bad file is one error naming the line and the field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"survey {path}: cannot be read ({getattr(exc, 'strerror', None) or exc})",
                             field="model") from None
    lines = [(k, ln) for k, ln in enumerate(text.splitlines(), start=1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputFileError(f"survey {path}: no header and no rows (expected {','.join(COLUMNS)})", field="model")
    reader = csv.reader(io.StringIO("\n".join(ln for _, ln in lines)))
    header = [h.strip() for h in next(reader)]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputFileError(f"survey {path} line {lines[0][0]}: missing column(s) {', '.join(missing)} (the header "
                             f"must name {', '.join(COLUMNS)})", field="model")
    col = {c: header.index(c) for c in COLUMNS}
    rows = {"support": [], "dropper": []}
    where, span_of = {}, []  # the support row before each dropper row: its span
    for (lineno, _), cells in zip(lines[1:], reader):
        cells = [c.strip() for c in cells] + [""] * (len(header) - len(cells))
        kind = cells[col["kind"]]
        if kind not in KINDS:
            raise InputFileError(f"survey {path} line {lineno}: kind = {kind!r} is not allowed: support or dropper",
                                 field="model")
        names = COLUMNS[1:] if kind == "support" else COLUMNS[1:3]
        values = []
        for name in names:
            cell = cells[col[name]]
            try:
                values.append(float(cell))
            except ValueError:
                raise InputFileError(f"survey {path} line {lineno} ({kind}): {name} = {cell!r} is not a number",
                                     field="model") from None
        where[(kind, len(rows[kind]))] = lineno
        if kind == "dropper":
            span_of.append(len(rows["support"]) - 1)
        rows[kind].append(tuple(values))
    label = lambda kind, i: f"survey {path} line {where.get((kind, i), '?')} ({kind})"  # noqa: E731
    sx = [r[0] for r in rows["support"]]
    for i, (k, (x, _)) in enumerate(zip(span_of, rows["dropper"])):  # rows in order: a dropper lies in its span
        if 0 <= k < len(sx) - 1 and not sx[k] < x < sx[k + 1]:
            raise InputFileError(f"{label('dropper', i)}: x_m = {x:g} lies outside its span ({sx[k]:g} .. "
                                 f"{sx[k + 1]:g} m, between the supports of the rows around it)", field="model")
    try:
        check_survey(rows["support"], rows["dropper"], label)
    except ModelError as exc:
        raise InputFileError(str(exc), field="model") from None
    return Survey(tuple(rows["support"]), tuple(rows["dropper"]))


def survey_csv(survey: Survey) -> str:
    """The survey as CSV text (`read_survey_csv` reads it back)."""
    out = [",".join(COLUMNS)]
    items = [(s[0], 0, "support", s) for s in survey.supports] + [(d[0], 1, "dropper", d) for d in survey.droppers]
    for _, _, kind, r in sorted(items, key=lambda t: (t[0], t[1])):
        cells = [kind] + [repr(float(v)) for v in r] + [""] * (len(COLUMNS) - 1 - len(r))
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def surveyed(catenary) -> Survey:
    """The survey of a catenary's line as it is (a uniform line's, generated): supports and every
    dropper of the spans, stitch droppers included."""
    line = catenary.base_line  # one tension section (the survey of a line of several: their common line)
    supports = tuple((x, h, y, e) for x, h, y, e in zip(line.support_x, line.support_height, line.support_stagger,
                                                        line.support_encumbrance))
    return Survey(supports, tuple((x, z) for span in line.droppers for x, z, _, _ in span))
