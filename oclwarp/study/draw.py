"""A study's defect sets: drawn at random from a seed, or every combination of a grid."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import analysis
from ..errors import ModelError, OptionError
from ..model import Defect, Model

DZ_FORMS = "normal:MEAN:STD, uniform:LO:HI or choice:A,B,..."
MAX_DZ_MM = 100.0


@dataclass(frozen=True)
class DzDistribution:
    """dz of a defect, m: normal:MEAN_MM:STD_MM, uniform:LO_MM:HI_MM or choice:A_MM,B_MM,..."""

    kind: str
    a: tuple

    @classmethod
    def parse(cls, text: str) -> "DzDistribution":
        def bad(why):
            return OptionError(f"dz distribution {text!r}: {why}", field="dz_distribution")

        try:
            kind, rest = text.split(":", 1)
            vals = tuple(float(v) for v in rest.replace(",", ":").split(":"))
        except ValueError:
            raise bad(f"expected {DZ_FORMS}") from None
        if kind not in ("normal", "uniform", "choice") or (kind != "choice" and len(vals) != 2) or not vals:
            raise bad(f"expected {DZ_FORMS}")
        if not all(math.isfinite(v) for v in vals):
            raise bad("every value must be a finite number of mm")
        for v in vals if kind != "normal" else vals[:1]:
            if abs(v) > MAX_DZ_MM:
                raise bad(f"values are out of range: allowed -{MAX_DZ_MM:g} .. {MAX_DZ_MM:g} mm")
        if kind == "uniform" and not vals[0] < vals[1]:
            raise bad("uniform:LO:HI needs LO < HI")
        if kind == "normal" and not 0.0 < vals[1] <= MAX_DZ_MM:
            raise bad(f"normal:MEAN:STD needs 0 < STD <= {MAX_DZ_MM:g} mm")
        return cls(kind, vals)

    def draw(self, rng, n) -> np.ndarray:
        if self.kind == "normal":
            v = rng.normal(self.a[0], self.a[1], n)
        elif self.kind == "uniform":
            v = rng.uniform(self.a[0], self.a[1], n)
        else:
            v = rng.choice(np.asarray(self.a), n)
        return np.clip(v, -MAX_DZ_MM, MAX_DZ_MM) * 1e-3


def sample_defects(model: Model, n: int, seed: int, dz: DzDistribution, defects_per_line: int = 1,
                   spans=None) -> list[tuple]:
    """n defect sets, reproducible from the seed: spans inside the analysis section, droppers
    1-9, dz from the distribution; no dropper twice in one line."""
    c = model.catenary
    if spans is None:
        x0, x1 = analysis.central_section(c.line.support_x)
        spans = [s for s in range(1, c.spans + 1)
                 if c.support_x(s - 1) >= x0 - 1e-9 and c.support_x(s) <= x1 + 1e-9]
    cells = [(s, d) for s in spans for d in range(1, c.droppers_in(s) + 1)]  # every dropper of those spans
    if defects_per_line < 1 or defects_per_line > len(cells):
        raise OptionError(f"defects_per_line {defects_per_line} is out of range: allowed 1 .. {len(cells)}",
                          field="defects_per_line")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        picked = rng.choice(len(cells), defects_per_line, replace=False)
        dzs = dz.draw(rng, defects_per_line)
        out.append(tuple(sorted((Defect(int(cells[k][0]), int(cells[k][1]), float(round(z, 6)))
                                 for k, z in zip(picked, dzs)), key=lambda d: (d.span, d.dropper))))
    return out


def grid_defects(model: Model, spans, droppers, dz_mm) -> list[tuple]:
    """Every combination (one defect per line): for sweeps. A span, dropper or dz outside the
    line is an error (naming it) before anything runs."""
    grid = [(Defect(s, d, z * 1e-3),) for s in spans for d in droppers for z in dz_mm]
    for (d,) in grid:
        try:
            d.check(model.catenary)
        except ModelError as exc:
            raise ModelError(f"grid: {exc}", field="grid") from None
    return grid
