"""Tension sections joined by an overlap: both sections' shapes, the pantograph passing from one
contact wire to the other (static shares, every kernel layout, the implicit reference), and bad
section data."""
import dataclasses

import numpy as np
import pytest

from oclwarp.errors import ModelError
from oclwarp.mesh import FREE
from oclwarp.model import Catenary, Model, Overlap, model_from_dict
from oclwarp.prepare import Preparation
from oclwarp.simulate import EngineOptions, Scenario, simulate
from oclwarp.statics import shared_static_contact
from oclwarp.tcud import solve_shape

from helpers import shape_of  # noqa: F401 - the suite's shared helpers


def two_sections(element_m=1.0, spans=5, sections=(3, 4), overlap_spans=2):
    """Sections of 3 and 4 spans of en50318 (55 m) joined by a 2-span overlap over supports 1-3."""
    c = dataclasses.replace(Catenary(), spans=spans, tension_sections=sections, overlap=Overlap(spans=overlap_spans),
                            max_element_length_m=element_m)
    return Model(name="overlap", catenary=c)


@pytest.fixture(scope="module")
def shape():
    return solve_shape(two_sections())


def test_both_sections_hold_their_design_heights_and_the_outgoing_wire_rises(shape):
    mesh = shape.mesh
    c = mesh.catenary
    assert len(mesh.contact_wires) == 2 and c.overlaps == ((1, 3),)
    for cw in mesh.contact_wires:
        pinned = cw[mesh.status[cw, 2] != FREE]
        assert np.abs(shape.X[pinned, 2] - mesh.X_design[pinned, 2]).max() < 1e-9
    a, b = mesh.contact_wires
    z_at = lambda cw, x: np.interp(x, mesh.X_design[cw, 0], shape.X[cw, 2])  # noqa: E731
    H, rise = c.contact_wire_height_m, c.overlap.rise_m
    assert abs(z_at(a, 110.0) - H) < 1e-6 and abs(z_at(b, 110.0) - H) < 1e-6  # both working at the middle
    assert abs(z_at(a, 165.0) - (H + rise)) < 1e-6 and abs(z_at(b, 55.0) - (H + rise)) < 1e-6
    assert shape.dropper_tension.min() > 0.0
    # the droppers of an overlap span are numbered on from the earlier section's
    assert c.droppers_in(2) == 18 and c.droppers_in(1) == 9


def test_the_static_contact_shares_sum_to_the_force_and_change_continuously(shape):
    xs = np.arange(100.0, 121.0, 1.0)
    shares = np.array([shared_static_contact(shape, x, 160.0, 50000.0).force_N for x in xs])
    assert np.abs(shares.sum(axis=1) - 160.0).max() < 1e-6
    assert shares[0, 0] == pytest.approx(160.0) and shares[-1, 1] == pytest.approx(160.0)  # from A, onto B
    assert np.abs(np.diff(shares[:, 0])).max() < 0.35 * 160.0  # no jump: the share moves over metres
    assert np.any((shares[:, 0] > 10.0) & (shares[:, 1] > 10.0))  # both wires carry the head somewhere


def test_a_run_reports_its_sections_and_overlap_apart():
    r = simulate(two_sections(), [Scenario(300 / 3.6)], device="cpu", section_m=(10.0, 265.0), lead_spans=0.0)
    q = r.runs[0]
    zones = {z["zone"]: z for z in q.zone_stats}
    assert list(zones) == ["section 1", "overlap 1-2", "section 2"]
    assert zones["overlap 1-2"]["x_m"] == [55.0, 165.0] and zones["section 1"]["x_m"] == [10.0, 55.0]
    assert zones["overlap 1-2"]["stats"]["std_N"] != zones["section 2"]["stats"]["std_N"]


def run_over(m, kernel=None, block_dim=None, threads=None, **kw):
    return simulate(m, [Scenario(300 / 3.6)], device="cpu", section_m=(70.0, 150.0), lead_spans=0.2,
                    engine=EngineOptions(kernel=kernel, block_dim=block_dim, threads=threads), **kw)


def test_a_run_passes_from_one_wire_to_the_other_in_every_layout():
    m = two_sections()
    prep = Preparation(m)
    steps = run_over(m, "steps", preparation=prep)
    q = steps.runs[0]
    wf = q.wire_force_N
    assert wf.shape[0] == 2 and np.abs(wf.sum(axis=0) - q.contact_force_N).max() < 1e-9
    x = q.x_m
    assert wf[1, x < 90].max() == 0.0 and wf[0, x > 135].max() == 0.0  # A before, B after
    # the fused kernel's run cut along the line among 2 and 3 host threads too: over the overlap
    # each thread's stretch holds runs of four wires and their droppers (engine.thread_shares)
    for kernel, block_dim, threads in (("fused", 1, 1), ("fused", 1, 2), ("fused", 1, 3), ("fused", 8, 1),
                                       ("resident", 1, 1), ("resident", 8, 1)):
        one = run_over(m, kernel, block_dim, threads, preparation=prep)
        assert np.array_equal(one.runs[0].contact_force_N, q.contact_force_N), (kernel, block_dim, threads)
        assert np.array_equal(one.runs[0].wire_force_N, wf), (kernel, block_dim, threads)


@pytest.mark.slow
def test_an_overlap_run_agrees_with_the_implicit_reference():
    """0.5 m elements, 300 km/h over the whole overlap (a long validation run: the reference
    takes minutes): statistics within 2 % (mean - 3 sigma against the std) and the 20 Hz traces
    correlated. On 1 m elements the contact leaves the wire in the overlap (1.7 %) and the
    minimum (20.7 N against 18.6 N) misses by 10 %, the other statistics within 0.6 %."""
    from oclwarp.analysis import lowpass
    from oclwarp.reference import simulate_reference

    m = two_sections(element_m=0.5)
    sc = Scenario(300 / 3.6)
    e = simulate(m, [sc], device="cpu", section_m=(55.0, 165.0)).runs[0]
    r = simulate_reference(m, sc, dt_s=2.5e-4, section_m=(55.0, 165.0))
    print({k: (round(v, 3), round(r.stats[k], 3)) for k, v in e.stats.items()})
    worst = max(abs(r.stats[k] - v) / abs(e.stats["std_N"] if k == "stat_min_N" else v)
                for k, v in e.stats.items() if k != "contact_loss_pct")
    a, b = lowpass(e.contact_force_N, 1000.0), lowpass(r.contact_force_N, 1000.0)
    assert worst < 0.02, worst
    assert np.corrcoef(a[100:], b[100:])[0, 1] > 0.99


@pytest.mark.parametrize("sections,spans,needle", [
    ((2, 4), 4, r"tension_sections\[0\] = 2 spans is shorter than its overlap of catenary.overlap.spans = 2"),
    ((3, 4), 6, r"covers 5 spans \(overlaps of 2 counted once\), the line 6"),
    ((7,), 7, r"must list the spans of 2 or more tension sections"),
])
def test_bad_sections_are_one_line_errors(sections, spans, needle):
    data = {"catenary": {"spans": spans, "tension_sections": list(sections), "overlap": {"spans": 2}}}
    with pytest.raises(ModelError, match=needle):
        model_from_dict(data)


def test_the_recording_and_the_run_file_carry_the_sections_and_overlaps(tmp_path):
    from oclwarp.analysis.trace import load_trace

    r = simulate(two_sections(), [Scenario(300 / 3.6)], device="cpu", section_m=(70.0, 150.0), lead_spans=0.2,
                 record={0: True})
    r.save(tmp_path / "run.npz")
    assert load_trace(str(tmp_path / "run.npz")).geometry.overlaps_m == ((55.0, 165.0),)
    rr = pytest.importorskip("rerun", reason="the recording needs rerun-sdk")
    from oclwarp.viz.rerun_log import log_run

    log_run(r, [0], tmp_path / "run.rrd")
    paths = {ch.entity_path for ch in rr.chunk.RrdReader(tmp_path / "run.rrd").stream().to_chunks()}
    assert {"/ocl/section_1/contact_wire", "/ocl/section_2/contact_wire", "/ocl/overlaps", "/force/section_1",
            "/force/section_2"} <= paths


def test_float32_matches_float64_over_an_overlap():
    m = two_sections()
    prep = Preparation(m)
    r64, r32 = (simulate(m, [Scenario(300 / 3.6)], device="cpu", precision=p, preparation=prep,
                         section_m=(55.0, 165.0)).runs[0] for p in (64, 32))
    for key in ("mean_N", "std_N", "max_N", "stat_max_N", "max_uplift_mm"):
        assert abs(r32.stats[key] - r64.stats[key]) < 0.005 * abs(r64.stats[key]), key
    assert np.abs(r32.wire_force_N - r64.wire_force_N).max() < 0.02 * r64.stats["max_N"]


def test_a_defect_builds_on_either_section_and_in_the_overlap():
    from oclwarp.model import Defect

    m = two_sections()
    healthy = solve_shape(m)
    mesh = healthy.mesh
    for d in (Defect(4, 3, -0.005), Defect(2, 12, 0.005), Defect(1, 5, 0.004)):  # B's plain span, B in the overlap, A
        s = solve_shape(m, (d,))
        node = mesh.dropper_nodes[mesh.dropper_element(d.span, d.dropper), 0]
        assert abs((s.X[node, 2] - healthy.X[node, 2]) - d.dz_m) < 1e-9


def test_the_head_finds_its_contact_wherever_it_moves(shape):
    """train_contacts, which keeps each slot's element and the range of head positions over which
    it holds (kernels/pantograph.py, slot_spans), against a search from scratch at every position:
    small steps along both wires and the overlap, landing exactly on nodes and section ends,
    jumps back and forth, before the line and past it."""
    import warp as wp

    from oclwarp import engine
    from oclwarp.kernels import pantograph

    m = two_sections()
    mesh = shape.mesh
    bm = engine.BatchModel.build(mesh, [shape], pantographs=[m.pantograph], frame_rest=[0.0], x_start=[0.0],
                                 speed=[80.0], set_force=[150.0])
    solver = engine.ExplicitSolver(bm, engine.Layout("fused", 1, 1))
    k = pantograph.make(wp.float64)
    train_contacts, vec3 = k["train_contacts"], k["vec3"]

    @wp.kernel(module="unique")
    def walk(w: k["Wire"], train: wp.array(dtype=k["Pantograph"]), u: wp.array2d(dtype=vec3), xs: wp.array(dtype=wp.float64),
             y3: wp.float64, sc: k["Scratch"], element: wp.array2d(dtype=int), xi: wp.array2d(dtype=wp.float64),
             force: wp.array2d(dtype=wp.float64), section: wp.array(dtype=int)):
        p = train[0]
        for i in range(xs.shape[0]):  # in order, as the steps of one head
            train_contacts(0, p, w, u, 0, xs[i], y3, sc)
            section[i] = sc.contact_wire[0]
            for j in range(2):
                element[i, j] = sc.contact_element[j]
                xi[i, j] = sc.contact_xi[j]
                force[i, j] = sc.contact_force[j]

    cw_x = mesh.X_design[mesh.contact_wire_nodes, 0]
    starts = mesh.contact_wire_start
    ends = cw_x[starts[1:] - 1]
    rng = np.random.default_rng(5)
    xs = [np.arange(-1.0, ends[-1] + 1.0, 0.013)]  # small steps over both wires
    xs.append(np.repeat(cw_x[::7], 2) + np.tile([-0.004, 0.0], cw_x[::7].size))  # onto nodes and wire ends
    xs.append(rng.uniform(-5.0, ends[-1] + 5.0, 300))  # jumps
    xs.append(np.repeat(ends, 3) + np.tile([-1e-3, 0.0, 1e-3], ends.size))  # across the section ends
    xs = np.concatenate(xs)
    U = np.zeros((1, mesh.n_nodes, 3))
    U[0, :, 2] = rng.uniform(-0.02, 0.02, mesh.n_nodes)
    y3, kc = 0.01, m.pantograph.contact_stiffness_N_per_m
    out = dict(element=wp.zeros((xs.size, 2), dtype=int), xi=wp.zeros((xs.size, 2), dtype=wp.float64),
               force=wp.zeros((xs.size, 2), dtype=wp.float64), section=wp.zeros(xs.size, dtype=int))
    wp.launch(walk, dim=1, device="cpu", inputs=[bm.wire, bm.train, wp.array(U, dtype=vec3), wp.array(xs, dtype=wp.float64),
                                                 y3, solver.scratch, *out.values()])
    got = {name: a.numpy() for name, a in out.items()}

    zeta = bm.wire.cw_zeta.numpy()[0]
    z = zeta + U[0, mesh.contact_wire_nodes, 2]
    W = len(starts) - 1
    for i, x in enumerate(xs):
        sec = min(int(np.searchsorted(ends, x, side="right")), W - 1)  # the lowest wire reaching past x
        assert got["section"][i] == sec, (i, x)
        for j in range(2):
            el, f_ref, xi_ref = -1, 0.0, 0.0
            if sec + j < W:
                first, last = starts[sec + j], starts[sec + j + 1] - 1
                if cw_x[first] < x < cw_x[last]:
                    el = first + int(np.searchsorted(cw_x[first:last + 1], x, side="right")) - 1
                    xi_ref = (x - cw_x[el]) / (cw_x[el + 1] - cw_x[el])
                    f_ref = max(0.0, -kc * ((1 - xi_ref) * z[el] + xi_ref * z[el + 1] - y3))
            assert got["element"][i, j] == el, (i, x, j)
            assert got["xi"][i, j] == pytest.approx(xi_ref, abs=1e-12) and got["force"][i, j] == pytest.approx(
                f_ref, rel=1e-12, abs=1e-9), (i, x, j)
    assert (got["force"] > 0).any(axis=0).all() and (got["element"][:, 1] >= 0).any()  # both slots in contact
