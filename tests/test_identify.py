"""Defect identification from a trace: its pieces against exact answers, and end to end on a
short line (a trace the identifier is not told the defect of, with noise and a speed error)."""
import json
import math

import numpy as np
import pytest

from oclwarp import identify as ident
from oclwarp.analysis.trace import Trace
from oclwarp.cli import main
from oclwarp.errors import OptionError
from oclwarp.model import Defect, load_model, model_to_toml
from oclwarp.simulate import Scenario, simulate


def test_parabola_through_three_points_is_exact():
    z = np.array([-1.0, 0.5, 2.0])
    m = 3.0 * (z - 0.7) ** 2 + 11.0
    zs, ms, a = ident._parabola_min(z, m)
    assert zs == pytest.approx(0.7, abs=1e-12) and ms == pytest.approx(11.0, abs=1e-12) and a == pytest.approx(3.0)
    # not bracketed: the best point, no curvature
    zs, ms, a = ident._parabola_min(z, -m)
    assert zs in z and math.isnan(a)


def test_bracketing_extends_toward_the_minimum_and_stops_at_the_feasible_end():
    pts = [(-2.0, 5.0, "a"), (-1.0, 7.0, "b"), (0.0, 9.0, "c")]  # falling toward lower dz
    assert ident._extend(pts, -10.0, 10.0, 1.0) == -3.0
    assert ident._extend(pts, -2.5, 10.0, 1.0) is None  # -3 is not feasible
    pts = [(-2.0, 5.0, "a"), (-1.0, 4.0, "b"), (0.0, 9.0, "c")]
    assert ident._extend(pts, -10.0, 10.0, 1.0) is None
    z, c, a, near = ident._bracketed_min(pts)
    assert -2.0 < z < 0.0 and c < 4.0 and a > 0 and [q[2] for q in near] == ["a", "b", "c"]


def test_noise_estimate_recovers_white_noise_on_a_line_with_its_own_dynamics():
    """The trace's noise is judged above 50 Hz against the healthy line: a 5 N white noise on a
    force with span and dropper content is found within 5 %, and a local defect residual does
    not move it much (median absolute deviation)."""
    rate, v = 1000.0, 320 / 3.6
    t = np.arange(0, 3.0, 1 / rate)
    x = 50 + v * t
    line = 170 + 30 * np.sin(2 * np.pi * x / 55) + 10 * np.sin(2 * np.pi * x / 5.75)
    healthy = type("Run", (), {"x_m": x, "contact_force_N": line})
    rng = np.random.default_rng(3)
    bump = 25 * np.exp(-((x - 200) / 2.0) ** 2)  # a defect's local residual
    for extra in (0.0, bump):
        tr = Trace(t, x, line + extra + rng.normal(0, 5.0, t.size), rate, v)
        assert ident._noise_rms(tr, healthy, (120.0, 280.0)) == pytest.approx(5.0, rel=0.05)


def test_the_band_keeps_what_a_defect_changes_and_weighs_its_samples():
    """White noise through the comparison band keeps the share of its variance that a 20 Hz
    low-pass keeps (2 fc / rate, within the filter's roll-off), and a step of position grid does
    not change the band of a smooth force."""
    rate, v = 1000.0, 320 / 3.6
    x = 50 + v * np.arange(0, 3.0, 1 / rate)
    band = ident._Band(x[0], x[-1], (150.0, 250.0), 0.1, 20.0 / v)
    assert band.white_gain(x) == pytest.approx(2 * 20 / rate, rel=0.25)
    f = 170 + 30 * np.sin(2 * np.pi * x / 55)
    fine = ident._Band(x[0], x[-1], (150.0, 250.0), 0.05, 20.0 / v)
    assert np.interp(band.x[band.inside], fine.x[fine.inside], fine(x, f)) == pytest.approx(band(x, f), abs=0.05)


def test_options_out_of_range_are_refused_by_name():
    with pytest.raises(OptionError, match="threshold"):
        ident.IdentifyOptions(threshold=-1.0).check()
    with pytest.raises(OptionError, match="max_defects"):
        ident.IdentifyOptions(max_defects=99).check()


SHORT = dict(spans=6, element_m=0.5, section=(165.0, 220.0))  # the 4th span searched: 9 candidates
FAST = ident.IdentifyOptions(speed_span=0.02, candidates_refined=2, max_defects=2)


def short_line():
    m = load_model("en50318", SHORT["spans"])
    return m.with_element_length(SHORT["element_m"])


def synthetic(model, defect_sets, speed_error, seed=0, section=SHORT["section"]):
    """Traces the identifier is not told about: 5 N white noise, a reported speed off by
    `speed_error`, positions exact and a time axis rebuilt from the reported speed."""
    v = 320 / 3.6
    res = simulate(model, [Scenario(v, d) for d in defect_sets], device="cpu", section_m=section, workers=2)
    rng = np.random.default_rng(seed)
    out = []
    for run, e in zip(res.runs, speed_error):
        vr = v * (1 + e)
        f = run.contact_force_N + rng.normal(0, 5.0, run.contact_force_N.shape)
        out.append(Trace((run.x_m - run.x_m[0]) / vr, run.x_m.copy(), f, res.rate_hz, vr, section))
    return res, out


def save_trace(trace, path):
    np.savez(path, t_s=trace.t_s, x_m=trace.x_m, contact_force_N=trace.force_N, speed_m_s=trace.speed_m_s,
             section_m=np.array(trace.section_m))


# the lines of the end-to-end test: 3 spans in the default run (the middle one searched, the run
# starting at the first support a span before it), the 6 of SHORT as a long validation run
LINES = [pytest.param(dict(spans=3, element_m=0.5, section=(55.0, 110.0)), 2, id="3-spans"),
         pytest.param(SHORT, 4, id="6-spans", marks=pytest.mark.slow)]


@pytest.mark.parametrize("line,span", LINES)
def test_identifies_a_lowered_dropper_and_clears_a_healthy_line(tmp_path, capsys, line, span):
    """A dropper lowered 5 mm (its trace with 5 N noise and a speed reported 1 % high) is found
    exactly, dz within 1 mm and inside three of its sigmas, the speed within 0.3 %; the healthy
    line's trace (speed reported 1 % low), through `oclwarp identify --json`, gives an empty
    defects list and the speed within 0.3 %."""
    model = load_model("en50318", line["spans"]).with_element_length(line["element_m"])
    true = Defect(span, 6, -0.005)
    _, (faulty, healthy) = synthetic(model, [(true,), ()], [0.01, -0.01], section=line["section"])
    got = ident.identify(faulty, model, device="cpu", workers=2, options=FAST)
    assert [(d.span, d.dropper) for d in got.defects] == [(span, 6)]
    d = got.defects[0]
    assert abs(d.dz_m - true.dz_m) <= 1e-3 and abs(d.dz_m - true.dz_m) <= 3 * d.dz_sigma_m
    assert got.speed_m_s == pytest.approx(320 / 3.6, rel=3e-3)
    assert got.chi2_final < 0.1 * got.chi2_healthy
    (tmp_path / "model.toml").write_text(model_to_toml(model))
    save_trace(healthy, tmp_path / "healthy.npz")
    assert main(["identify", str(tmp_path / "healthy.npz"), "--model", str(tmp_path / "model.toml"), "--device", "cpu",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["defects"] == [] and rep["speed_kmh"] == pytest.approx(320, rel=3e-3)
    assert rep["reported_speed_kmh"] == pytest.approx(320 * 0.99) and len(rep["candidates"]) == 9
    assert rep["chi2_healthy"] - rep["candidates"][0]["chi2"] < ident.IdentifyOptions().threshold


@pytest.mark.slow
def test_identifies_two_defects_far_apart():
    model = short_line()
    true = {(4, 2): 0.006, (4, 8): -0.004}
    _, traces = synthetic(model, [tuple(Defect(s, d, z) for (s, d), z in true.items())], [0.01])
    got = ident.identify(traces[0], model, device="cpu", workers=2, options=FAST)
    assert {(d.span, d.dropper) for d in got.defects} == set(true)
    for d in got.defects:
        assert abs(d.dz_m - true[(d.span, d.dropper)]) <= 1e-3


def test_cli_reads_a_run_and_refuses_what_it_cannot_use(tmp_path, capsys):
    """identify on a run file that does not cover the searched section names what it needs;
    a bad speed is refused by name (exit 2, nothing written)."""
    model = short_line()
    path = tmp_path / "model.toml"
    path.write_text(model_to_toml(model))
    res = simulate(model, [Scenario(320 / 3.6)], device="cpu", section_m=(55.0, 110.0), workers=1, duration_s=0.5)
    res.save(tmp_path / "run.npz")
    assert main(["identify", str(tmp_path / "run.npz"), "--model", str(path), "--section", "165", "220",
                 "--device", "cpu"]) == 2
    assert "the trace covers" in capsys.readouterr().err
    assert main(["identify", str(tmp_path / "run.npz"), "--model", str(path), "--speed", "-5", "--device", "cpu"]) == 2
    assert "--speed -5 km/h is out of range" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.toml", "run.npz"]
