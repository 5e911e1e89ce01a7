"""Lines described span by span from a survey: the uniform survey is the preset, an irregular one
holds its design heights, a run over mixed spans marks each span length in its PSD, and bad
survey files are one-line errors naming the line and the field."""
import dataclasses

import numpy as np
import pytest

from oclwarp.analysis.trace import LineGeometry
from oclwarp.cli import main
from oclwarp.errors import InputFileError
from oclwarp.mesh import FREE
from oclwarp.model import Catenary, Model, Survey, load_model, model_from_dict, model_to_toml
from oclwarp.simulate import Scenario, simulate
from oclwarp.survey import read_survey_csv, survey_csv, surveyed
from oclwarp.tcud import solve_shape

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib


def irregular_survey(seed=1, spans=6, lengths=(45.0, 65.0), droppers=(5, 11)):
    """Spans of 45-65 m with 5-11 droppers each, pre-sag 1/1000 of the span, support heights
    +-5 cm, encumbrance 1.0-1.6 m, alternating stagger."""
    rng = np.random.default_rng(seed)
    x, supports, drops = 0.0, [(0.0, 5.3, 0.2, 1.2)], []
    for k in range(spans):
        L, n = rng.uniform(*lengths), int(rng.integers(droppers[0], droppers[1] + 1))
        h0, h1 = supports[-1][1], 5.3 + rng.uniform(-0.05, 0.05)
        for p in np.linspace(4.0, L - 4.0, n):
            xi = p / L
            drops.append((x + p, (1 - xi) * h0 + xi * h1 - 4e-3 * L * xi * (1 - xi)))
        x += L
        supports.append((x, h1, 0.2 * (-1) ** (k + 1), rng.uniform(1.0, 1.6)))
    return Survey(tuple(supports), tuple(drops))


def test_a_uniform_survey_is_the_preset_to_rounding(tmp_path):
    m = load_model("en50318", 3)
    path = tmp_path / "line.csv"
    path.write_text(survey_csv(surveyed(m.catenary)))
    s = load_model(str(path))
    assert s.catenary.survey.present and s.catenary.line == m.catenary.line
    assert model_from_dict(tomllib.loads(model_to_toml(s))) == s  # save_model writes the survey back
    a, b = (simulate(x, [Scenario(250 / 3.6)], device="cpu", duration_s=0.3) for x in (m, s))
    assert np.abs(a.runs[0].contact_force_N - b.runs[0].contact_force_N).max() < 1e-9
    assert a.section_m == b.section_m


def test_tcud_holds_every_design_height_of_an_irregular_survey():
    sv = irregular_survey()
    m = Model(name="irregular", catenary=Catenary(survey=sv, spans=len(sv.supports) - 1))
    counts = [m.catenary.droppers_in(k) for k in range(1, 7)]
    lengths = np.diff([r[0] for r in sv.supports])
    assert lengths.min() >= 45 and lengths.max() <= 65 and min(counts) >= 5 and max(counts) <= 11
    assert len(set(counts)) > 2 and np.ptp(lengths) > 5  # irregular indeed
    s = solve_shape(m)
    mesh = s.mesh
    cw = mesh.contact_wire_nodes
    pinned = cw[mesh.status[cw, 2] != FREE]
    design = {round(x, 9): z for x, z in sv.droppers} | {round(r[0], 9): r[1] for r in sv.supports}
    got = {round(x, 9): z for x, z in zip(s.X[pinned, 0], s.X[pinned, 2])}
    assert set(design) <= set(got)
    assert max(abs(got[x] - z) for x, z in design.items()) < 1e-6
    assert s.dropper_tension.min() > 0.0


def test_a_run_over_mixed_spans_marks_the_spans_it_passed():
    """Four spans of 45 m, then four of 65 m (coarse 1 m elements): the section spans both, the
    PSD names a peak at each span length."""
    sup = [(0.0, 5.3, 0.2, 1.2)]
    drops = []
    for k, L in enumerate([45.0] * 4 + [65.0] * 4):
        x0 = sup[-1][0]
        for p in np.linspace(4.0, L - 4.0, 7):
            drops.append((x0 + p, 5.3 - 4e-3 * L * (p / L) * (1 - p / L)))
        sup.append((x0 + L, 5.3, 0.2 * (-1) ** (k + 1), 1.2))
    m = Model(name="mixed", catenary=dataclasses.replace(Catenary(survey=Survey(tuple(sup), tuple(drops)), spans=8),
                                                         max_element_length_m=1.0))
    section = (45.0, 375.0)
    r = simulate(m, [Scenario(200 / 3.6)], device="cpu", section_m=section)
    assert r.span_lengths_m == (45.0, 65.0)
    from oclwarp.analysis.psd import find_peaks, welch_psd

    q = r.runs[0]
    inside = (q.x_m >= section[0]) & (q.x_m <= section[1])
    geo = LineGeometry.of(m.catenary, section)
    assert geo.passed_spans == (45.0, 65.0)
    peaks = find_peaks(welch_psd(q.contact_force_N[inside], r.rate_hz, q.scenario.speed_m_s), geo.passed_spans,
                       geo.dropper_interval_m, n=10)
    assert {p.near for p in peaks} >= {"span 45 m", "span 65 m"}, [(round(p.wavelength_m, 1), p.near) for p in peaks]


GOOD = ["kind,x_m,height_m,stagger_m,encumbrance_m", "support,0,5.3,0.2,1.2", "dropper,5,5.3,,",
        "dropper,25,5.28,,", "support,50,5.3,-0.2,1.2", "dropper,60,5.3,,", "support,100,5.3,0.2,1.2"]


@pytest.mark.parametrize("rows,needle", [
    ([GOOD[0], GOOD[1], GOOD[2], "dropper,55,5.3,,", GOOD[4], GOOD[5], GOOD[6]],
     "line 4 (dropper): x_m = 55 lies outside its span (0 .. 50 m, between the supports of the rows around it)"),
    ([GOOD[0], GOOD[1], GOOD[3], GOOD[2], GOOD[4], GOOD[5], GOOD[6]],
     "line 4 (dropper): x_m = 5 must be after the dropper before (x_m = 25)"),
    (["kind,x_m,stagger_m,encumbrance_m"] + [r.replace(",5.3,", ",") for r in GOOD[1:]], "missing column(s) height_m"),
    (GOOD[:3] + ["support,8,5.3,-0.2,1.2"] + GOOD[3:], "line 4 (support): x_m = 8 makes a span of 8 m"),
    (GOOD[:2] + ["dropper,5,abc,,"] + GOOD[3:], "line 3 (dropper): height_m = 'abc' is not a number"),
    (GOOD[:4] + ["support,50,12,-0.2,1.2"] + GOOD[5:], "line 5 (support): height_m = 12 is out of range"),
    (GOOD[:5] + GOOD[6:], "line 5 (support): the span after it (50 .. 100 m) has no dropper"),
])
def test_a_bad_survey_file_is_one_line_naming_the_line_and_field(tmp_path, capsys, rows, needle):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(InputFileError, match=None) as err:
        read_survey_csv(path)
    assert needle in str(err.value)
    rc = main(["shape", "--model", str(path)])
    out = capsys.readouterr()
    assert rc == 2 and needle in out.err and len(out.err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == [path]  # nothing written


def test_a_good_survey_file_reads_and_counts_spans(tmp_path):
    path = tmp_path / "good.csv"
    path.write_text("# a comment line\n" + "\n".join(GOOD) + "\n")
    m = load_model(str(path))
    c = m.catenary
    assert c.spans == 2 and c.span_length(1) == 50.0 and c.droppers_in(1) == 2 and c.droppers_in(2) == 1
    assert c.stagger(1) == -0.2 and c.dropper_height(1, 2) == 5.28
    assert m.with_spans(1).catenary.line.support_x == (0.0, 50.0)


def test_the_documented_example_survey_runs():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "examples" / "survey_two_spans.csv"
    m = load_model(str(path))
    assert m.catenary.spans == 2 and m.catenary.span_length(2) == 48.0
    s = solve_shape(m)
    assert s.converged and s.dropper_tension.min() > 0
