"""Stitched catenaries: the stitch wire as model data, its TCUD shape, its purpose (a more uniform
elasticity along the span), the engine at rest on it, and bad stitch data."""
import dataclasses

import numpy as np
import pytest

from oclwarp.errors import ModelError
from oclwarp.mesh import FREE, STITCH_WIRE, build_mesh
from oclwarp.model import load_model, model_from_dict, model_to_toml
from oclwarp.simulate import Scenario, simulate
from oclwarp.statics import elasticity
from oclwarp.tcud import solve_shape

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib


def uniformity(model, span):
    v = np.array([p.elasticity_mm_per_N for p in elasticity(solve_shape(model), span)])
    return (v.max() - v.min()) / (v.max() + v.min())


def test_tcud_holds_every_design_height_and_the_stitch_tension():
    m = load_model("stitched", 3)
    s = solve_shape(m)
    mesh = s.mesh
    cw = mesh.contact_wire_nodes
    pinned = cw[mesh.status[cw, 2] != FREE]
    assert np.abs(s.X[pinned, 2] - mesh.X_design[pinned, 2]).max() < 1e-9
    st = m.catenary.stitch
    stitch_el = np.flatnonzero(mesh.cable_group == STITCH_WIRE)
    assert stitch_el.size and np.all(np.isin(mesh.tension_cable[-4:], stitch_el))  # 4 supports, one wire each
    assert np.allclose(np.linalg.norm(s.cable_force[mesh.tension_cable[-4:]], axis=1), st.tension_N, rtol=1e-9)
    # each stitch dropper hangs from its stitch wire and pulls (none pushes)
    hang = np.isin(mesh.dropper_nodes[:, 1], mesh.stitch_nodes)
    assert hang.sum() == 4 * 2 * len(st.dropper_offsets_m)
    assert s.dropper_tension.min() > 0.0
    # the stitch wire hangs below the messenger and above the contact wire
    z = s.X[mesh.stitch_nodes, 2]
    assert np.all(z < m.catenary.contact_wire_height_m + m.catenary.encumbrance_m)
    assert np.all(z > m.catenary.contact_wire_height_m + 0.3)


def test_the_stitch_wire_makes_the_elasticity_more_uniform():
    stitched, simple = load_model("stitched", 6), load_model("en50318", 6)
    u_st, u_si = uniformity(stitched, 3), uniformity(simple, 3)
    assert u_st < 0.5 * u_si, (u_st, u_si)


def test_a_stitched_line_stays_at_rest_in_the_engine():
    r = simulate(load_model("stitched", 3), [Scenario(0.0)], device="cpu", pantograph=False, damping=False,
                 duration_s=1.0)
    assert np.abs(r.final_v_m_s).max() < 1e-4
    assert np.abs(r.final_u_m).max() < 5e-5


def test_a_stitched_run_is_the_same_in_the_cpu_layout_that_carries_the_chords():
    """The CPU's one-thread layout carries each cable's bending chords along its wire (the stitch
    wires' among them); the three-launch step reads all three: the same run bit for bit."""
    from oclwarp.engine import EngineOptions

    m = load_model("stitched", 3).with_element_length(0.5)
    sc = [Scenario(320 / 3.6)]
    runs = [simulate(m, sc, device="cpu", duration_s=0.2, section_m=(27.5, 137.5), workers=1,
                     engine=EngineOptions(kernel=k, block_dim=1)) for k in ("steps", "fused")]
    assert runs[1].kernel["kernel"] == "fused" and not runs[1].kernel["owned"]
    assert np.array_equal(runs[0].runs[0].contact_force_N, runs[1].runs[0].contact_force_N)
    assert np.array_equal(runs[0].final_u_m, runs[1].final_u_m)


def test_stitch_data_survives_the_toml_round_trip():
    m = load_model("stitched")
    back = model_from_dict(tomllib.loads(model_to_toml(m)))
    assert back == m
    assert back.catenary.droppers_in(3) == 10
    assert not load_model("en50318").catenary.stitch.present


@pytest.mark.parametrize("change,message", [
    (dict(length_m=30.0), r"stitch.length_m = 30.0 is out of range: allowed 0 \(none\) or up to 20 m \(shorter "
                          r"than its span"),
    (dict(dropper_offsets_m=(2.5, 9.5)), r"stitch.dropper_offsets_m\[1\] = 9.5 must increase strictly within "
                                         r"\(0, length_m/2 = 9\) m"),
    (dict(dropper_offsets_m=(2.5,)), r"stitch.dropper_offsets_m and catenary.stitch.dropper_presag_m must have "
                                     r"the same length"),
    (dict(tension_N=-1.0), r"stitch.tension_N = -1.0 is out of range: allowed 100.0 .. 20000.0"),
    (dict(bending_stiffness_N_m2=-5.0), r"stitch.bending_stiffness_N_m2 = -5.0 is out of range"),
])
def test_bad_stitch_data_is_a_one_line_error_naming_the_field(change, message):
    c = load_model("stitched").catenary
    data = {"catenary": {"stitch": {**dataclasses.asdict(c.stitch), **change},
                         "dropper_positions_m": list(c.dropper_positions_m),
                         "dropper_presag_m": list(c.dropper_presag_m)}}
    data["catenary"]["stitch"] = {k: list(v) if isinstance(v, tuple) else v
                                  for k, v in data["catenary"]["stitch"].items()}
    with pytest.raises(ModelError, match=message):
        model_from_dict(data)


def test_an_own_dropper_under_the_stitch_wire_is_refused():
    c = load_model("stitched").catenary
    data = {"catenary": {"stitch": {"length_m": 18.0}, "dropper_positions_m": [5.0] + list(c.dropper_positions_m[1:]),
                         "dropper_presag_m": [0.0] * len(c.dropper_positions_m)}}
    with pytest.raises(ModelError, match=r"dropper_positions_m\[0\] = 5.0 lies under a stitch wire"):
        model_from_dict(data)


def test_the_mesh_of_a_stitched_line_has_its_wires_and_none_by_default():
    mesh = build_mesh(load_model("stitched", 3).catenary)
    assert mesh.stitch_nodes.size > 0 and mesh.has_bending
    assert build_mesh(load_model("en50318", 3).catenary).stitch_nodes.size == 0


def test_the_study_draws_the_stitch_droppers_too():
    from oclwarp.study.draw import DzDistribution, sample_defects

    m = load_model("stitched")
    sets = sample_defects(m, 400, seed=1, dz=DzDistribution.parse("uniform:2:6"))
    droppers = {d.dropper for s in sets for d in s}
    assert droppers == set(range(1, 11))  # ten a span: four of them the stitch wire's
    assert {m.catenary.on_stitch(d.span, d.dropper) for s in sets for d in s} == {True, False}
