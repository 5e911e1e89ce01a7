"""The wires' bending stiffness (oclwarp/bending.py) against the closed forms of a tensioned beam,
its Jacobian against finite differences, and the line without it against the paper's cables."""
import dataclasses

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from oclwarp import bending
from oclwarp.equilibrium import assemble, node_masses
from oclwarp.mesh import CONTACT_WIRE, FIXED, FREE, Mesh, build_mesh
from oclwarp.model import GRAVITY, Catenary, load_model
from oclwarp.simulate import Scenario, simulate
from oclwarp.tcud import solve_shape

T, EI, RHO, EA = 22000.0, 195.0, 1.35, 1.2e7  # the contact wire of en50318
SPAN = 2.0  # m: short enough that bending stiffens the fourth mode by a third


def straight_wire(elements: int, length_m: float = SPAN, weight: bool = False):
    """A wire pinned at both ends (held there, free elsewhere) along x at tension T: the mesh,
    its positions and unstrained lengths (weightless unless `weight`)."""
    n = elements + 1
    x = np.linspace(0.0, length_m, n)
    X = np.stack([x, np.zeros(n), np.zeros(n)], axis=1)
    nodes = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    h = np.diff(x)
    nb, a = bending.coefficients(h, [(0, elements, EI)])
    status = np.full((n, 3), FREE, dtype=np.int8)
    status[[0, -1]] = FIXED
    held = status == FIXED
    w = np.full(elements, RHO * GRAVITY if weight else 0.0)
    mesh = Mesh(catenary=Catenary(), X_design=X, status=status, held=held, end_load=np.zeros((n, 3)),
                end_mass=np.zeros(n), contact_wire_nodes=np.arange(n), messenger_nodes=np.zeros(0, int), stitch_nodes=np.zeros(0, int),
                cable_nodes=nodes, cable_EA=np.full(elements, EA), cable_w=w,
                cable_group=np.full(elements, CONTACT_WIRE), cable_tension_guess=np.full(elements, T),
                dropper_nodes=np.zeros((0, 2), int), dropper_k=np.zeros(0), dropper_w=np.zeros(0),
                dropper_span=np.zeros(0, int), dropper_index=np.zeros(0, int), clamp_mass=np.zeros(n),
                support_x=np.zeros(0), support_node=np.zeros(0, int), support_arm=np.zeros(0, int),
                tension_cable=np.zeros(0, int), tension_value=np.zeros(0), cable_neighbours=nb, cable_bending=a,
                contact_wire_start=np.array([0, n]), support_index=np.zeros(0, int))
    return mesh, X, h / (1.0 + T / EA)


def beam_frequencies(elements: int, modes: int) -> np.ndarray:
    """The first vertical circular frequencies of the discrete wire: the assembled tangent and
    the lumped masses of the engine (mass per unstrained length RHO)."""
    mesh, X, l0 = straight_wire(elements)
    b = assemble(mesh, X, l0, np.zeros(0))
    z = 3 * np.arange(1, elements) + 2  # vertical coordinates of the interior nodes
    K = -b.K_G[z][:, z].toarray()
    m = np.full(elements + 1, 0.0)
    np.add.at(m, mesh.cable_nodes.ravel(), np.repeat(0.5 * RHO * l0, 2))
    lam = sla.eigh(K, np.diag(m[1:-1]), eigvals_only=True, subset_by_index=[0, modes - 1])
    return np.sqrt(lam)


def closed_form(n):
    """omega_n = (n pi/L) sqrt((T + EI (n pi/L)^2)/rho A), rho A per stretched length (the
    model's mass is per unstrained length)."""
    k = n * np.pi / SPAN
    return k * np.sqrt((T + EI * k * k) * (1.0 + T / EA) / RHO)


def test_pinned_beam_frequencies_converge_to_the_closed_form_at_second_order():
    modes = np.arange(1, 5)
    exact = closed_form(modes)
    string = modes * np.pi / SPAN * np.sqrt(T / RHO)
    assert exact[-1] > 1.15 * string[-1]  # bending matters for the modes tested
    err = {n: np.abs(beam_frequencies(n, 4) / exact - 1.0) for n in (100, 200, 400)}
    assert err[400].max() < 0.005 / 10  # converged: well within 0.5 %
    order = np.log2(err[200] / err[400])
    assert np.all((order > 1.8) & (order < 2.2)), order  # the lumped-mass mesh's second order
    assert np.all(err[100] > err[200])


def test_point_load_deflection_of_a_tensioned_beam_is_the_sinh_cosh_solution():
    """Newton on the assembled balance under 100 N at mid-span, against
    w(x) = P/(2T) [x - sinh(kx)/(k cosh(kL/2))], k = sqrt(T/EI), for x <= L/2."""
    elements, P = 400, 100.0
    mesh, X, l0 = straight_wire(elements)
    load = np.zeros_like(X)
    load[elements // 2, 2] = -P
    U = np.zeros_like(X)
    free = mesh.free_dofs
    f = None
    for _ in range(20):
        b = assemble(mesh, X, l0, np.zeros(0), f, U=U, extra_load=load)
        f = b.cable_force
        r = b.residual.ravel()[free]
        if np.abs(r).max() < 1e-7:  # N, of forces of 22 kN
            break
        du = spla.spsolve(b.K_G[free][:, free].tocsc(), -r)
        U.ravel()[free] += du
    assert np.abs(r).max() < 1e-7
    Th = -f[0, 0]  # the horizontal tension the deflection leaves
    k = np.sqrt(Th / EI)
    x = X[: elements // 2 + 1, 0]
    w = -P / (2 * Th) * (x - np.sinh(k * x) / (k * np.cosh(k * SPAN / 2)))
    mid_string = -P * SPAN / (4 * Th)
    assert abs(w[-1] / mid_string - 1) > 0.04  # the beam is measurably stiffer than the string
    assert np.abs(U[: elements // 2 + 1, 2] - w).max() < 1e-3 * abs(w[-1])


def test_bending_energy_gradient_and_stiffness_against_finite_differences():
    """On a 2-span en50318 line as meshed (uneven elements at the stations): the shear is the
    energy's gradient and the assembled Jacobian its derivative."""
    m = load_model("en50318", 2)
    mesh = build_mesh(m.catenary)
    rng = np.random.default_rng(3)
    X = mesh.X_design + rng.normal(scale=1e-2, size=mesh.X_design.shape)
    l = X[mesh.cable_nodes[:, 1]] - X[mesh.cable_nodes[:, 0]]
    a, nb = mesh.cable_bending, mesh.cable_neighbours
    assert np.count_nonzero(a[:, 1]) == 2 * (mesh.contact_wire_nodes.size - 1)  # both wires, no arms
    H = bending.chord_matrix(a, nb)
    assert abs(H - H.T).max() < 1e-9 * abs(H).max()
    dl = rng.normal(size=l.shape)
    h = 1e-6
    fd = (bending.energy(a, nb, l + h * dl) - bending.energy(a, nb, l - h * dl)) / (2 * h)
    assert abs(fd - np.sum(bending.shear(a, nb, l) * dl)) < 1e-7 * abs(fd)
    K = mesh.bending_stiffness
    F = lambda Y: -(K @ Y.ravel())  # noqa: E731
    s = bending.shear(a, nb, l)
    F_direct = np.zeros_like(X)
    np.add.at(F_direct, mesh.cable_nodes[:, 0], s)
    np.add.at(F_direct, mesh.cable_nodes[:, 1], -s)
    assert np.abs(F(X) - F_direct.ravel()).max() < 1e-8 * np.abs(F_direct).max()
    # a straight wire, uniformly stretched from its reference lengths, in any direction, bends nothing
    h = np.linalg.norm(mesh.X_design[mesh.cable_nodes[:, 1]] - mesh.X_design[mesh.cable_nodes[:, 0]], axis=1)
    t = np.array([np.cos(0.3), np.sin(0.3) * 0.6, np.sin(0.3) * 0.8])
    ls = 1.002 * h[:, None] * t
    assert np.abs(bending.shear(a, nb, ls)).max() < 1e-9 * np.abs(a).max()


def test_tcud_holds_the_design_heights_with_bending_and_the_wire_is_smoother():
    m = load_model("en50318", 3)
    cable = m.with_bending(0.0, 0.0)
    s_b, s_c = solve_shape(m), solve_shape(cable)
    mesh = s_b.mesh
    cw = mesh.contact_wire_nodes
    pinned = cw[mesh.status[cw, 2] != FREE]
    assert np.abs(s_b.X[pinned, 2] - mesh.X_design[pinned, 2]).max() < 1e-9
    # the clamp's kink in the contact wire: smaller with bending
    def kink(s):
        z = s.X[cw, 2]
        x = s.X[cw, 0]
        slope = np.diff(z) / np.diff(x)
        return np.abs(np.diff(slope)).max()
    assert kink(s_b) < 0.9 * kink(s_c)
    assert not cable.catenary.contact_wire.bending_stiffness_N_m2 and not build_mesh(cable.catenary).has_bending


def test_without_bending_the_run_is_the_cable_line_to_rounding():
    """EI = 0 switches the law off in the kernels: the run equals one whose bending rows are
    zero but present (the law evaluated, adding nothing)."""
    m = load_model("en50318", 3).with_bending(0.0, 0.0)
    r0 = simulate(m, [Scenario(250 / 3.6)], device="cpu", duration_s=0.3)
    assert not r0.shapes[0].mesh.has_bending
    tiny = m.with_bending(1e-12, 1e-12)
    r1 = simulate(tiny, [Scenario(250 / 3.6)], device="cpu", duration_s=0.3)
    assert r1.shapes[0].mesh.has_bending
    f0, f1 = r0.runs[0].contact_force_N, r1.runs[0].contact_force_N
    assert np.abs(f0 - f1).max() < 1e-9 * np.abs(f0).max()
    r2 = simulate(load_model("en50318", 3), [Scenario(250 / 3.6)], device="cpu", duration_s=0.3)
    assert np.abs(r2.runs[0].contact_force_N - f0).max() > 0.05  # and the real stiffness does change it


@pytest.mark.parametrize("field,value", [("contact_wire", -1.0), ("messenger", 2e4)])
def test_bad_bending_stiffness_names_the_field(field, value):
    from oclwarp.errors import ModelError

    c = Catenary()
    with pytest.raises(ModelError, match=f"{field}.bending_stiffness_N_m2 = .* allowed 0.0 .. 10000.0"):
        from oclwarp.model import validate

        bad = dataclasses.replace(c, **{field: dataclasses.replace(getattr(c, field), bending_stiffness_N_m2=value)})
        validate(bad)
