"""Static elasticity: linear in the probe force, softest near mid-span, stiffer at supports."""
import numpy as np
import pytest

from oclwarp.equilibrium import assemble
from oclwarp.statics import contact_wire_point_load, elasticity, free_dofs, static_equilibrium

from conftest import shape_of


@pytest.fixture(scope="module")
def short():
    return shape_of("en50318", 3)


def test_no_load_stays_at_tcud_shape(short):
    X, _ = static_equilibrium(short)
    assert np.abs(X - short.X).max() < 1e-9


def test_elasticity_linear_and_softest_mid_span(short):
    e5 = np.array([p.elasticity_mm_per_N for p in elasticity(short, 2, 5.0)])
    e10 = np.array([p.elasticity_mm_per_N for p in elasticity(short, 2, 10.0)])
    assert np.abs(e10 - e5).max() / e5.max() < 0.01
    assert np.argmax(e10) == 5  # dropper 5 (points: support, droppers 1-9, support)
    assert e10[0] < e10[5] and e10[-1] < e10[5]
    assert np.abs(e10[1:10] - e10[1:10][::-1]).max() < 1e-3 * e10.max()
    assert 0.1 < e10[5] < 1.0  # mm/N: the range of real simple catenaries


def test_static_start_warm_from_the_healthy_line_equals_a_cold_one():
    """The Monte Carlo starts each defect's static contact from the healthy line's: one solve
    and the healthy secant instead of two solves. It must land on the same equilibrium, and
    the start must be an equilibrium: the wire at rest under Fc, the head Fc/kc into it."""
    from oclwarp.engine import pantograph_params
    from oclwarp.model import Defect, load_model
    from oclwarp.simulate import static_contact

    m = load_model("en50318", 4)
    p = pantograph_params(m.pantograph)
    x0, F0 = 20.0, 160.0
    healthy = shape_of("en50318", 4)
    guess = static_contact(healthy, x0, F0, p)
    defect = shape_of("en50318", 4, (Defect(3, 2, -0.006),))
    cold = static_contact(defect, x0, F0, p)
    warm = static_contact(defect, x0, F0, p, guess)
    assert abs(warm.contact_force_N - cold.contact_force_N) < 1e-4
    assert np.abs(warm.U - cold.U).max() < 1e-6
    assert np.abs(warm.y - cold.y).max() < 1e-6
    mesh = defect.mesh
    cw = mesh.contact_wire_nodes
    X = defect.X + warm.U
    z = np.interp(x0, mesh.X_design[cw, 0], X[cw, 2]) - m.catenary.contact_wire_height_m
    assert abs(warm.y[2] - warm.contact_force_N / p[9] - z) < 1e-7
    b = assemble(mesh, defect.X, defect.cable_l0, defect.truss_l0, defect.cable_force, U=warm.U,
                 extra_load=contact_wire_point_load(mesh, x0, warm.contact_force_N))
    assert np.abs(b.residual.ravel()[free_dofs(mesh)]).max() < 1e-3
