"""Write the synthetic survey of the `line3km` preset (oclwarp/data/line3km.csv), reproducibly.

    python scripts/make_line3km.py

55 spans, 3.0 km: span lengths drawn from 45-65 m (seed 3), droppers 4.5 m from each support and
evenly between (one per 6.5 m of span, 5-11), the design pre-sag 1/1000 of the span on a
parabola through the inner droppers, support heights 5.30 m +- 2 cm, encumbrance 1.2 m scaled
with the span (1.0-1.6 m), stagger +-0.2 m alternating. Not a real line: a synthetic survey of
the kind an engineer's table holds (docs/model.md).
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.model import Survey  # noqa: E402
from oclwarp.survey import survey_csv  # noqa: E402

SPANS, SEED = 55, 3
OUT = Path(__file__).resolve().parents[1] / "oclwarp" / "data" / "line3km.csv"


def main():
    rng = np.random.default_rng(SEED)
    lengths = np.round(rng.uniform(45.0, 65.0, SPANS), 1)
    x, supports, droppers = 0.0, [], []
    heights = np.round(5.30 + rng.uniform(-0.02, 0.02, SPANS + 1), 3)
    for k in range(SPANS + 1):
        L = lengths[min(k, SPANS - 1)]
        supports.append((round(x, 3), float(heights[k]), 0.2 if k % 2 == 0 else -0.2,
                         float(np.clip(round(1.2 * L / 55.0, 2), 1.0, 1.6))))
        if k == SPANS:
            break
        n = int(np.clip(round(L / 6.5), 5, 11))
        pos = np.linspace(4.5, L - 4.5, n)
        h0, h1 = heights[k], heights[k + 1]
        for i, p in enumerate(pos):
            t = p / L
            u = (p - pos[0]) / (pos[-1] - pos[0])
            sag = 1e-3 * L * 4.0 * u * (1.0 - u)  # 1/1000 of the span at its middle, 0 at the outer droppers
            droppers.append((round(x + p, 3), round((1 - t) * h0 + t * h1 - sag, 4)))
        x += L
    OUT.parent.mkdir(parents=True, exist_ok=True)
    text = ("# oclwarp line3km: a synthetic survey (scripts/make_line3km.py), not a real line\n"
            + survey_csv(Survey(tuple(supports), tuple(droppers))))
    OUT.write_text(text)
    print(f"wrote {OUT}: {SPANS} spans, {x:.1f} m")


if __name__ == "__main__":
    main()
