"""Static elasticity: linear in the probe force, softest near mid-span, stiffer at supports."""
import dataclasses
import numpy as np
import pytest

from oclwarp.equilibrium import assemble
from oclwarp.statics import (BENCHMARK_ELASTICITY_MM_PER_N, contact_wire_point_load, elasticity, static_equilibrium,
                             stiffness_lu)

from helpers import shape_of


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


@pytest.mark.parametrize("rest", ["static_contact", "design_height"])
@pytest.mark.parametrize("x0", [[20.0], [60.0, 20.0]], ids=["one pantograph", "two pantographs"])
def test_static_start_warm_from_the_healthy_line_equals_a_cold_one(rest, x0):
    """The Monte Carlo starts each defect's static contact from the healthy line's (for the
    design-height rest: one solve and the healthy secant instead of two solves). It must land on
    the same equilibrium, and the start must be an equilibrium: the wire at rest under Fc, the
    head Fc/kc into it, the pantograph's springs balancing F0 (k1 from its rest); with two
    pantographs (40 m apart) each of them."""
    from oclwarp.model import Defect, load_model
    from oclwarp.statics import static_contact

    m = load_model("en50318", 4)
    p = dataclasses.replace(m.pantograph, frame_spring_rest=rest)
    kc, k1 = p.contact_stiffness_N_per_m, p.lower_frame_stiffness_N_per_m
    x0, F0, p = np.array(x0), np.full(len(x0), 160.0), (p,) * len(x0)
    healthy = shape_of("en50318", 4)
    guess = static_contact(healthy, x0, F0, p)
    defect = shape_of("en50318", 4, (Defect(3, 2, -0.006),))
    cold = static_contact(defect, x0, F0, p)
    warm = static_contact(defect, x0, F0, p, guess)
    # chord iterations with the healthy start's factorised stiffness (the Monte Carlo's path)
    lu = stiffness_lu(healthy, guess.U, healthy.cable_force,
                      contact_wire_point_load(healthy.mesh, x0, guess.contact_force_N))
    chord = static_contact(defect, x0, F0, p, guess, lu=lu)
    assert cold.y.shape == (len(x0), 3) and cold.contact_force_N.shape == (len(x0),)
    for s in (warm, chord):
        assert np.abs(s.contact_force_N - cold.contact_force_N).max() < 1e-4
        assert np.abs(s.U - cold.U).max() < 1e-6
        assert np.abs(s.y - cold.y).max() < 1e-6
    mesh = defect.mesh
    cw = mesh.contact_wire_nodes
    X = defect.X + warm.U
    z = np.interp(x0, mesh.X_design[cw, 0], X[cw, 2]) - m.catenary.contact_wire_height_m
    assert np.abs(warm.y[:, 2] - warm.contact_force_N / kc - z).max() < 1e-7
    assert np.abs(F0 - k1 * (warm.y[:, 0] - warm.frame_rest_m) - warm.contact_force_N).max() < 1e-6
    if rest == "static_contact":
        assert np.all(warm.contact_force_N == F0)
    b = assemble(mesh, defect.X, defect.cable_l0, defect.dropper_l0, defect.cable_force, U=warm.U,
                 extra_load=contact_wire_point_load(mesh, x0, warm.contact_force_N))
    assert np.abs(b.residual.ravel()[mesh.free_dofs]).max() < 1e-3


def test_starts_at_other_set_forces_and_pantographs_are_corrections_of_the_basis_with_the_same_answer():
    """Identification runs a batch of lines that start where the basis does at other set forces
    (its speed grid) and with other pantograph data (its nuisances): with every frame spring at
    rest at the static contact the start is the wire's equilibrium under the set force alone, so
    the basis corrects it (`LineSolver.corrects`) and must land where a cold solve does; with the
    rest at the design height the pantograph enters the statics and only the basis contact is
    corrected."""
    from oclwarp.model import Defect, load_model
    from oclwarp.prepare import Contact, LineSolver, Preparation
    from oclwarp.statics import static_contact

    m = load_model("en50318", 4)
    p = m.pantograph
    prep = Preparation(m, workers=1)
    basis = Contact.of([20.0], [160.0], (p,))
    prep.basis_start(basis)
    solver = prep.solver()
    stiff = dataclasses.replace(p, head_stiffness_N_per_m=1.1 * p.head_stiffness_N_per_m)
    shape = prep.shapes_of([(Defect(3, 2, -0.004),)])[0]
    for other in (Contact.of([20.0], [168.0], (p,)), Contact.of([20.0], [160.0], (stiff,))):
        assert solver.corrects(other)
        warm = solver.start(shape, other)
        cold = static_contact(shape, np.array(other.x_start_m), np.array(other.set_force_N), other.train)
        assert np.abs(warm.U - cold.U).max() < 1e-6 and np.abs(warm.y - cold.y).max() < 1e-6
        assert np.allclose(warm.contact_force_N, cold.contact_force_N, atol=1e-9)
    assert not solver.corrects(Contact.of([25.0], [160.0], (p,)))  # the heads elsewhere
    design = dataclasses.replace(p, frame_spring_rest="design_height")
    rested = LineSolver(m, prep.mesh, prep.healthy, (Contact.of([20.0], [160.0], (design,)), prep.basis[1]))
    assert rested.corrects(Contact.of([20.0], [160.0], (design,)))
    assert not rested.corrects(Contact.of([20.0], [168.0], (design,)))


class _Pid:
    """A runner that tells which worker ran the job (each job 20 ms: both workers take some)."""

    def run(self, job):
        import os
        import time
        time.sleep(0.02)
        return os.getpid()


def test_one_pool_serves_a_design_and_its_tension_variant_with_the_answers_of_one_process():
    """Identification's design and tension variants share one `pool.RunnerPool`, each job naming
    its `LineSolver` (a new one where the basis changes): the pool's workers solve exactly what
    one process does, forked once whatever the solvers; a preparation leaves a pool it was given
    open; closing the pool removes its folder."""
    import os
    from oclwarp.identify import tensioned
    from oclwarp.model import Defect, load_model
    from oclwarp.pool import RunnerPool
    from oclwarp.prepare import Contact, Preparation

    m = load_model("en50318", 3)
    variant = tensioned(m, "contact_wire", 1.03)
    keys = [(Defect(2, d, dz),) for d in (2, 5, 8) for dz in (-0.004, 0.004)]
    contacts = [Contact.of([20.0], [160.0 + 4 * k], (m.pantograph,)) for k in range(len(keys))]
    pool = RunnerPool.open(2)
    assert pool is not None
    pids = set()
    for model in (m, variant, m):
        shared = Preparation(model, workers=2, pool=pool, share_starts=True)
        alone = Preparation(model, workers=1, share_starts=True)
        got, want = shared.starts_of(keys, contacts), alone.starts_of(keys, contacts)
        assert shared.basis is not None  # the starts were corrections of a basis made on the way
        for a, b in zip(shared.shapes_of(keys), alone.shapes_of(keys)):
            assert np.array_equal(a.X, b.X)
        for a, b in zip(got, want):
            assert np.array_equal(a.U, b.U) and np.array_equal(a.contact_force_N, b.contact_force_N)
        shared.close()
        pids |= set(pool.map(_Pid(), range(8)))
    assert len(pids) == 2 and os.getpid() not in pids
    folder = pool._dir
    assert os.listdir(folder)
    pool.close()
    assert not os.path.exists(folder)


def test_elasticity_of_span_5_within_5_percent_of_the_benchmark(healthy):
    """The benchmark's published static elasticity (support, droppers 1-9, support of span 5,
    quoted in the paper's Tab. 2; symmetric about mid-span). EN 50318 asks for 10 %; we hold 5 %."""
    e = np.array([p.elasticity_mm_per_N for p in elasticity(healthy, 5)])
    bench = np.array(BENCHMARK_ELASTICITY_MM_PER_N)
    assert np.abs(e / bench - 1.0).max() < 0.05


def test_messenger_fixed_along_the_track_stiffens_mid_span():
    """A messenger held in x at every support turns each span into a fixed-end sagged cable
    whose elastic stretch stiffens it: the mid-span elasticity drops by about 10 %."""
    from oclwarp.model import load_model
    from oclwarp.tcud import solve_shape

    m = load_model("en50318", 5)
    fixed = dataclasses.replace(m, catenary=dataclasses.replace(m.catenary, messenger_support="fixed"))
    e_swing = elasticity(solve_shape(m), 3)[5].elasticity_mm_per_N
    e_fixed = elasticity(solve_shape(fixed), 3)[5].elasticity_mm_per_N
    assert e_fixed < 0.93 * e_swing


def test_bilateral_droppers_push_where_slack_ones_go_slack(healthy):
    """A strong push at a dropper point: the slack law leaves that dropper at zero tension, the
    bilateral law (a sensitivity option) lets it push, which stiffens the point."""
    from oclwarp.mesh import build_mesh

    mesh = healthy.mesh
    node = mesh.dropper_nodes[mesh.dropper_element(5, 5), 0]
    load = np.zeros((mesh.n_nodes, 3))
    load[node, 2] = 600.0
    Xs, bs = static_equilibrium(healthy, load)
    c = mesh.catenary
    both_c = dataclasses.replace(c, dropper=dataclasses.replace(c.dropper, slack_in_compression=False))
    both = dataclasses.replace(healthy, mesh=dataclasses.replace(build_mesh(c), catenary=both_c))
    Xb, bb = static_equilibrium(both, load)
    k = mesh.dropper_element(5, 5)
    assert bs.dropper_tension[k] == 0.0 and bb.dropper_tension[k] < -1.0
    assert Xb[node, 2] < Xs[node, 2] - 1e-3
