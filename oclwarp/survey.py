"""A line's survey table as CSV: one row per support and per dropper, by x (docs/model.md, *Survey*).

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
from pathlib import Path

from .errors import InputFileError, ModelError
from .model import Survey, check_survey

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
    line = catenary.line
    supports = tuple((x, h, y, e) for x, h, y, e in zip(line.support_x, line.support_height, line.support_stagger,
                                                        line.support_encumbrance))
    return Survey(supports, tuple((x, z) for span in line.droppers for x, z, _ in span))
