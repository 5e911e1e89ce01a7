"""TCUD shape-finding: design pre-sag, defects, symmetry, equilibrium, infeasible designs."""
import numpy as np
import pytest

from oclwarp.equilibrium import assemble
from oclwarp.mesh import FREE, PRESCRIBED
from oclwarp.model import Defect, load_model
from oclwarp.tcud import HealthyLine, ShapeError, solve_shape

from helpers import shape_of


def _dropper_heights(shape):
    return shape.X[shape.mesh.dropper_nodes[:, 0], 2]


def test_converges_fast_with_small_residual(healthy):
    assert healthy.converged
    assert healthy.iterations <= 10
    assert healthy.max_residual_N < 1e-6
    h = healthy.residual_history
    assert h[-1] < 1e-6 * h[0]


def test_equilibrium_residual_recomputed(healthy):
    """Recompute the balance from scratch (no warm start): every equation < 1e-6 N, tensions held."""
    m = healthy.mesh
    b = assemble(m, healthy.X, healthy.cable_l0, healthy.dropper_l0, None, bilateral=True, jacobian=False)
    st = m.status
    kept = (st == FREE) | (st == PRESCRIBED)
    assert np.abs(b.residual[kept]).max() < 1e-6
    assert np.allclose(b.tension, m.tension_value, rtol=0, atol=1e-6)


def test_presag_equals_design(healthy):
    c = healthy.mesh.catenary
    H = c.contact_wire_height_m
    presag = H - _dropper_heights(healthy)
    design = np.asarray(c.dropper_presag_m)[healthy.mesh.dropper_index - 1]
    assert np.abs(presag - design).max() < 1e-5  # 0.01 mm
    reg = healthy.X[healthy.mesh.support_node, 2]
    assert np.abs(reg - H).max() < 1e-5


def test_all_droppers_taut(healthy):
    assert np.all(healthy.dropper_tension > 0.0)


@pytest.mark.parametrize("span,dropper,dz_mm", [(5, 5, -5.0), (5, 1, -10.0), (4, 3, 10.0)])
def test_defect_moves_only_its_dropper(healthy, span, dropper, dz_mm):
    d = Defect(span, dropper, dz_mm * 1e-3)
    s = shape_of(defects=(d,))
    dz = _dropper_heights(s) - _dropper_heights(healthy)
    k = s.mesh.dropper_element(span, dropper)
    assert abs(dz[k] - d.dz_m) < 1e-5
    others = np.delete(dz, k)
    assert np.abs(others).max() < 1e-5
    # the defect shortens (dz > 0) or lengthens its own dropper most: by dz plus the messenger's
    # own deflection under the changed dropper force
    dl = s.dropper_l0 - healthy.dropper_l0
    assert np.sign(dl[k]) == -np.sign(d.dz_m) and abs(dl[k]) > abs(d.dz_m)
    assert np.argmax(np.abs(dl)) == k


def test_symmetric_span_gives_symmetric_droppers(healthy):
    m = healthy.mesh
    for span in (5, 6):
        l0 = np.array([healthy.dropper_l0[m.dropper_element(span, i)] for i in range(1, 10)])
        assert np.abs(l0 - l0[::-1]).max() < 1e-6
        assert np.all(np.diff(l0[:5]) < 0)  # shortest at mid-span


def test_steady_arms_carry_pull_off(healthy):
    m = healthy.mesh
    f = healthy.cable_force[m.support_arm]
    assert np.all(np.linalg.norm(f, axis=1) > 10.0)


def test_infeasible_defect_names_the_dropper():
    with pytest.raises(ShapeError, match=r"dropper 5 of span 5.*dz = -10.0 mm"):
        solve_shape(load_model("en50318"), [Defect(5, 5, -0.010)])


def test_slow_but_steady_newton_goes_on_and_a_stalled_one_stops():
    """A contact wire staggered 0.05 m under its messenger's 0.2 m starts far from its shape and
    converges under the line search only after max_iter (30) iterations: Newton goes on while the
    residual falls, to a balance as exact as any (every equation recomputed from scratch). A line
    without stagger stalls, and stops at max_iter, its error naming the steep steady arm."""
    import dataclasses

    m = load_model("en50318", 2)
    c = dataclasses.replace(m.catenary, stagger_m=0.05, messenger_stagger_m=0.2)
    s = solve_shape(dataclasses.replace(m, catenary=c))
    assert s.converged and s.iterations > 30 and s.max_residual_N < 1e-6
    b = assemble(s.mesh, s.X, s.cable_l0, s.dropper_l0, None, bilateral=True, jacobian=False)
    kept = (s.mesh.status == FREE) | (s.mesh.status == PRESCRIBED)
    assert np.abs(b.residual[kept]).max() < 1e-6
    flat = dataclasses.replace(m.catenary, stagger_m=0.0, messenger_stagger_m=0.0)
    with pytest.raises(ShapeError, match=r"did not converge in 30 iterations.*give a larger stagger_m"):
        solve_shape(dataclasses.replace(m, catenary=flat))


def test_seed18_converges():
    s = shape_of("seed18")
    assert s.converged and s.max_residual_N < 1e-6
    assert s.mesh.catenary.spans == 18


@pytest.mark.parametrize("ends", [("weight", "weight"), ("anchor", "weight"), ("anchor", "anchor")])
def test_wire_ends_carry_the_design_tension(ends):
    """Balance weights: the end's x equilibrium under the weight's pull sets the tension, so the
    horizontal end force of each weighted wire equals the design tension; fixed anchors: Eq. (9)
    holds |f| at the first anchor. Either way the design pre-sag is met."""
    import dataclasses

    m = load_model("en50318", 3)
    m = dataclasses.replace(m, catenary=dataclasses.replace(m.catenary, contact_wire_ends=ends, messenger_ends=ends))
    s = solve_shape(m)
    mesh, c = s.mesh, m.catenary
    n_w = mesh.contact_wire_nodes.size - 1
    for first, T in ((0, c.contact_wire.tension_N), (n_w, c.messenger.tension_N)):
        last = first + n_w - 1
        f_first = s.cable_force[first]
        if ends[0] == "weight":
            assert abs(-f_first[0] - T) < 1e-6
        elif ends[1] == "anchor":
            assert abs(np.linalg.norm(f_first) - T) < 1e-6
        if ends[1] == "weight":  # at node J of the last element the wire pulls with -f
            assert abs(-s.cable_force[last, 0] - T) < 1e-6
    held_x = np.flatnonzero(mesh.held[:, 0] & (mesh.status[:, 0] == 3))
    mid = mesh.support_node[len(mesh.support_node) // 2]
    if ends == ("weight", "weight"):  # the midpoint anchor
        assert mid in held_x and mesh.messenger_nodes[np.flatnonzero(mesh.contact_wire_nodes == mid)[0]] in held_x
    presag = c.contact_wire_height_m - _dropper_heights(s)
    assert np.abs(presag - np.asarray(c.dropper_presag_m)[mesh.dropper_index - 1]).max() < 1e-5


@pytest.mark.parametrize("defects", [
    (Defect(5, 4, -0.003),),  # inside a span
    (Defect(4, 1, 0.010),),  # beside a support: its steady arm turns
    (Defect(1, 9, -0.004), Defect(6, 2, 0.005)),  # two, one in the end span
])
def test_correction_of_the_healthy_line_equals_the_full_solve(healthy, defects):
    """A defect line solved as a correction of the factorised healthy line: the same shape as
    the full Newton from the design to 1e-6 mm, lengths to 1e-9 m, and fewer factorisations."""
    model = load_model("en50318")
    full = solve_shape(model, defects, mesh=healthy.mesh)
    near = solve_shape(model, defects, mesh=healthy.mesh, healthy=HealthyLine(healthy))
    assert near.max_residual_N <= 1e-7
    assert np.abs(near.X - full.X).max() < 1e-9
    assert np.abs(near.cable_l0 - full.cable_l0).max() < 1e-9
    assert np.abs(near.dropper_l0 - full.dropper_l0).max() < 1e-9
    assert np.abs(near.dropper_tension - full.dropper_tension).max() < 1e-6


def test_correction_reports_an_infeasible_defect_like_the_full_solve(healthy):
    with pytest.raises(ShapeError, match=r"dropper 5 of span 5.*dz = -10.0 mm"):
        solve_shape(load_model("en50318"), [Defect(5, 5, -0.010)], mesh=healthy.mesh, healthy=HealthyLine(healthy))


def test_healthy_line_pickles_without_its_factorisation(healthy):
    import pickle

    h = HealthyLine(healthy)
    h.lu  # factorised here
    back = pickle.loads(pickle.dumps(h))
    assert back._lu is None and back.lu is not None
