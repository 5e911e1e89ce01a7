"""Several pantographs on one train: isolation of distant ones, the implicit reference, and the
train's traces through the run file, `analyse`, the rerun recording and the Monte Carlo table."""
import dataclasses
import json

import numpy as np
import pytest

from oclwarp.analysis import lowpass
from oclwarp.errors import InputFileError, OptionError
from oclwarp.model import Defect, ModelError, load_model, model_from_dict, model_to_toml
from oclwarp.results import run_plan
from oclwarp.simulate import Scenario, simulate


def _coarse(name="en50318", spans=None, element_m=1.0):
    m = load_model(name, spans)
    return m.with_element_length(element_m)


def _worst(a: dict, b: dict) -> float:
    """Largest relative difference of two runs' statistics (mean - 3 sigma judged against the std)."""
    return max(abs(b[k] - v) / abs(a["std_N"] if k == "stat_min_N" else v) for k, v in a.items()
               if k != "contact_loss_pct")


def test_a_trailing_pantograph_out_of_wave_reach_leaves_the_leading_one_alone():
    """200 m behind at 300 km/h on en50318: a transverse wave from the trailing pantograph
    closes on the leading one at c - v = 127.7 - 83.3 = 44 m/s, 184 m in the 4.1 s run, so none
    reaches it; the leading pantograph's run is the single pantograph's from the same start
    (statistics within 1 %, the trace within 2 % of the mean force; what is left comes through
    the static start and the fast axial waves)."""
    m = _coarse()
    sc, section = Scenario(300 / 3.6), (275.0, 330.0)
    train = simulate(m.with_train(2, 200.0), [sc], device="cpu", section_m=section).runs[0]
    x0 = train.x_m[0] - sc.speed_m_s / 1000.0  # the leading one starts 75 m before the section
    alone = simulate(m, [sc], device="cpu", section_m=section, lead_spans=(section[0] - x0) / 55.0).runs[0]
    assert abs(alone.x_m[0] - train.x_m[0]) < 1e-9
    assert _worst(alone.stats, train.stats) < 0.01
    n = alone.t_s.size
    assert np.abs(train.contact_force_N[:n] - alone.contact_force_N).max() < 0.02 * alone.stats["mean_N"]
    trail = train.trailing[0]
    assert trail.distance_m == 200.0 and abs(trail.x_m[0] - (train.x_m[0] - 200.0)) < 1e-9
    assert trail.stats is not None and trail.stats["mean_N"] > 0


@pytest.mark.parametrize("dt_ref,bending", [(5e-4, False), pytest.param(2.5e-4, True, marks=pytest.mark.slow)])
def test_two_pantographs_agree_with_the_implicit_reference(dt_ref, bending):
    """Two pantographs 20 m apart on 3 spans of 0.5 m elements at 300 km/h, the trailing one in
    the leading one's waves: each pantograph's statistics within 2 % of the implicit Newmark
    reference's and its 20 Hz trace correlated above 0.99. On cables with the reference's step of
    0.5 ms, by default (measured 1.5 % and 0.9990); with the wires' bending (en50318's default)
    the reference needs 0.25 ms, a long validation run: at 0.5 ms its mean - 3 sigma missed by
    2.4 % of the std (the bending stiffens the short waves that the coarse implicit step
    distorts)."""
    from oclwarp.reference import simulate_reference

    m = _coarse("en50318", 3, 0.5).with_train(2, 20.0)
    if not bending:
        m = m.with_bending(0.0, 0.0)
    sc, section = Scenario(300 / 3.6), (55.0, 110.0)
    e = simulate(m, [sc], device="cpu", section_m=section).runs[0]
    r = simulate_reference(m, sc, dt_s=dt_ref, section_m=section)
    assert len(e.pantographs) == len(r.pantographs) == 2
    for pe, pr in zip(e.pantographs, r.pantographs):
        assert pe.distance_m == pr.distance_m
        assert _worst(pe.stats, pr.stats) < 0.02, pe.distance_m
        a, b = lowpass(pe.contact_force_N, 1000.0), lowpass(pr.contact_force_N, 1000.0)
        assert np.corrcoef(a[100:], b[100:])[0, 1] > 0.99
    # the pantographs interact: the leading one is not the single pantograph's run
    alone = simulate(dataclasses.replace(m, trailing_pantographs=()), [sc], device="cpu", section_m=section,
                     lead_spans=(section[0] - e.x_m[0] + sc.speed_m_s / 1000.0) / 55.0).runs[0]
    assert _worst(alone.stats, e.stats) > 0.05


def test_train_traces_through_run_file_analyse_and_recording(tmp_path, capsys):
    """Every pantograph's trace lands in the run file (an axis of length 2), `analyse` reports
    each with the statistics simulate gave, and the rerun recording holds a head and force
    traces per pantograph."""
    from oclwarp.analysis.trace import load_trace, pantograph_count
    from oclwarp.cli import main

    m = _coarse("en50318", 3).with_train(2, 20.0)
    res = simulate(m, [Scenario(300 / 3.6, (Defect(2, 4, -0.005),))], device="cpu", section_m=(55.0, 110.0),
                   record={0: True})
    run = res.runs[0]
    path = tmp_path / "train.npz"
    res.save(path)
    z = np.load(path)
    assert z["contact_force_N"].shape == (2, run.t_s.size) and list(z["pantograph_distance_m"]) == [0.0, 20.0]
    assert pantograph_count(str(path)) == 2
    for q, p in enumerate(run.pantographs):
        tr = load_trace(str(path), pantograph=q)
        assert np.array_equal(tr.force_N, p.contact_force_N) and np.array_equal(tr.x_m, p.x_m)
    with pytest.raises(InputFileError, match="pantograph 3 is out of range"):
        load_trace(str(path), pantograph=2)

    capsys.readouterr()
    assert main(["analyse", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert [p["distance_m"] for p in rep["pantographs"]] == [0.0, 20.0]
    for p, q in zip(rep["pantographs"], run.pantographs):
        for k, v in q.stats.items():
            assert p["stats"][k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
    assert rep["stats"] == rep["pantographs"][0]["stats"]

    rr = pytest.importorskip("rerun", reason="the recording needs rerun-sdk")
    from collections import Counter

    from oclwarp.viz.rerun_log import log_run, log_trace_npz

    rows = Counter()
    for f in (log_run(res, 0, tmp_path / "train.rrd")["path"], log_trace_npz(path, tmp_path / "trace.rrd")["path"]):
        for ch in rr.chunk.RrdReader(f).stream().to_chunks():
            rows[ch.entity_path] += ch.num_rows
    for q in (1, 2):
        assert rows[f"/ocl/pantograph_{q}/head"] == len(res.positions_t_s)
        assert rows[f"/force/pantograph_{q}/raw"] == rows[f"/pantograph/pantograph_{q}/head_height_mm"] == run.t_s.size
        assert rows[f"/pantograph_{q}/force/raw"] == run.t_s.size  # the run file's recording


def test_montecarlo_table_has_every_pantographs_statistics(tmp_path):
    """A study on a train: the leading pantograph's statistics in the plain columns, the
    trailing one's as pantograph2_*, each equal to a direct simulate of the same line."""
    import pyarrow.parquet as pq

    from oclwarp.study import StudySettings, run_study

    m = dataclasses.replace(_coarse("en50318", 4), name="train").with_train(2, 30.0)
    sets = [(Defect(3, 5, -0.006),), (Defect(3, 2, 0.004),)]
    out = tmp_path / "mc.parquet"
    run_study(m, sets, out, StudySettings(speed_m_s=300 / 3.6, batch=2, device="cpu", precision=64, workers=1,
                                          progress=False))
    t = pq.read_table(out).to_pydict()
    assert t["status"] == ["ok", "ok"]
    direct = simulate(m, [Scenario(300 / 3.6, s) for s in sets], device="cpu").runs
    for i, run in enumerate(direct):
        for k in ("mean_N", "std_N", "max_N", "max_uplift_mm"):
            assert t[k][i] == pytest.approx(run.stats[k], rel=1e-9)
            assert t[f"pantograph2_{k}"][i] == pytest.approx(run.trailing[0].stats[k], rel=1e-9)


def test_train_in_the_model_file_round_trips_and_bad_trains_are_named():
    import tomllib

    m = load_model("seed18").with_train(3, 150.0)
    assert [d for d, _ in m.train] == [0.0, 150.0, 300.0] and m.train_length_m == 300.0
    assert model_from_dict(tomllib.loads(model_to_toml(m))) == m
    # a trailing pantograph's table takes the leading one's fields where it gives none
    d = tomllib.loads("[pantograph]\nhead_mass_kg = 8.0\n[[trailing_pantographs]]\ndistance_m = 100\n"
                      "[trailing_pantographs.pantograph]\nstatic_force_N = 60.0\n")
    (_, lead), (dist, trail) = model_from_dict(d).train
    assert dist == 100 and trail.head_mass_kg == 8.0 == lead.head_mass_kg and trail.static_force_N == 60.0
    for text, match in (("[[trailing_pantographs]]\ndistance_m = 1\n", r"distance_m = 1 is out of range"),
                        ("[[trailing_pantographs]]\ndistance_m = 100\n[[trailing_pantographs]]\ndistance_m = 50\n",
                         r"trailing_pantographs\[1\].distance_m = 50 must increase"),
                        ("[[trailing_pantographs]]\n", r"trailing_pantographs\[0\].distance_m is missing"),
                        ("trailing_pantographs = 3\n", "must be a list of tables")):
        with pytest.raises(ModelError, match=match):
            model_from_dict(tomllib.loads(text))
    with pytest.raises(OptionError, match=r"pantographs 5 is out of range: allowed 1 .. 4"):
        m.with_train(5, 100.0)
    with pytest.raises(OptionError, match=r"spacing_m 600.0 m is out of range: allowed 5 .. 500 m for 3"):
        m.with_train(3, 600.0)


def test_a_train_that_does_not_fit_the_line_is_refused():
    c = load_model("en50318").catenary  # 550 m, section 220-330 m
    section, x0, duration = run_plan(c, 80.0, train_length_m=200.0)
    assert x0 == 200.0 and duration == pytest.approx((340.0 - 0.0) / 80.0)
    with pytest.raises(OptionError, match=r"does not fit before the section 220-330 m.*start at 250 m"):
        run_plan(c, 80.0, train_length_m=250.0)
    with pytest.raises(OptionError, match=r"does not fit after the section.*run to 560 m, past the last support"):
        run_plan(c, 80.0, section_m=(275.0, 330.0), train_length_m=220.0)


def test_kernels_keep_room_for_the_longest_train():
    from oclwarp.kernels import resident
    from oclwarp.model import MAX_PANTOGRAPHS

    assert resident.MAX_PANTOGRAPHS == MAX_PANTOGRAPHS
