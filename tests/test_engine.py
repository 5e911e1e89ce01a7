"""The Warp engine: rest, energy, momentum balance, quasi-static uplift, precision, batching,
divergence isolation, stability limit. Small models keep each run to seconds on the CPU."""
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from oclwarp.energy import kinetic_energy, potential_energy
from oclwarp.kernels import fused
from oclwarp.equilibrium import assemble, node_masses
from oclwarp.errors import OptionError
from oclwarp.model import Defect, load_model
from oclwarp.prepare import Preparation
from oclwarp.simulate import EngineOptions, Scenario, simulate
from oclwarp.statics import contact_wire_point_load, static_equilibrium
from oclwarp.tcud import solve_shape

from helpers import devices, shape_of

CPU = "cpu"


def _accel(shape, U):
    mesh = shape.mesh
    b = assemble(mesh, shape.X, shape.cable_l0, shape.dropper_l0, shape.cable_force, U=U, jacobian=False)
    a = b.residual / node_masses(mesh, shape.cable_l0, shape.dropper_l0)[:, None]
    a[mesh.held] = 0.0
    return a


def test_tcud_shape_stays_at_rest(device):
    m = load_model("en50318", 3)
    r = simulate(m, [Scenario(0.0)], device=device, pantograph=False, damping=False, duration_s=2.0)
    assert np.abs(r.final_v_m_s).max() < 1e-4
    assert np.abs(r.final_u_m).max() < 5e-5


@pytest.mark.parametrize("name,dt", [("en50318", 5.0e-5), ("stitched", 2.5e-5)])
def test_energy_is_conserved_without_damping(name, dt):
    """Release the wire from its static shape under a 300 N mid-span push; 1 s of free vibration
    (the wires' bending energy in it; on stitched the stitch wires' too). stitched's stable step
    is 5.1e-5 s: at 5e-5 s, 0.98 of it, the leapfrog's energy error was 1.8e-4, at 2.5e-5 s
    3.7e-5 (second order)."""
    m = load_model(name, 3)
    shape = shape_of(name, 3)
    X1, _ = static_equilibrium(shape, contact_wire_point_load(shape.mesh, 82.5, 300.0))
    U0 = X1 - shape.X
    V0 = -0.5 * dt * _accel(shape, U0)  # leapfrog start: v at t = -dt/2
    r = simulate(m, [Scenario(0.0)], device=CPU, pantograph=False, damping=False, duration_s=1.0, dt_s=dt,
                 engine=EngineOptions(start_state=(U0[None], V0[None])))
    U1 = r.final_u_m[0]
    V1 = r.final_v_m_s[0] + 0.5 * dt * _accel(shape, U1)  # v at the last full step
    E_rest = potential_energy(shape, np.zeros_like(U0))
    E0 = potential_energy(shape, U0) - E_rest
    E1 = potential_energy(shape, U1) + kinetic_energy(shape, V1) - E_rest
    assert kinetic_energy(shape, V1) > 0.2 * E0  # it did move
    assert abs(E1 - E0) / E0 < 1e-4


@pytest.fixture(scope="module")
def run250():
    m = load_model("en50318", 3)
    return simulate(m, [Scenario(250 / 3.6)], device=CPU)


def test_momentum_balance_of_the_pantograph(run250):
    """Over the whole run: mean Fc = F0 - k1 mean(y1) - c1 mean(dy1/dt) - d(momentum)/T."""
    run = run250.runs[0]
    p = load_model("en50318").pantograph
    T = run.t_s[-1]
    frame_rate = (run.frame_m[-1] - run.frame_m[0]) / T
    masses = np.array([p.lower_frame_mass_kg, p.upper_frame_mass_kg, p.head_mass_kg])
    momentum_rate = masses @ run250.final_yd_m_s[0] / T  # started at rest
    predicted = run.set_force_N - p.lower_frame_stiffness_N_per_m * run.frame_m.mean() \
        - p.lower_frame_damping_N_s_per_m * frame_rate - momentum_rate
    assert abs(run.contact_force_N.mean() - predicted) < 0.01 * predicted
    # k1 at rest at the static contact: the set force is the mean contact force
    assert abs(run.contact_force_N.mean() - run.set_force_N) < 0.02 * run.set_force_N


def test_bilateral_droppers_change_the_run():
    """Droppers that push (a sensitivity option) act in the dynamics: the contact force differs
    from the slack droppers' once the pantograph lifts the wire past a dropper's preload."""
    m = load_model("en50318", 3)
    stiff = dataclasses.replace(m, catenary=dataclasses.replace(
        m.catenary, dropper=dataclasses.replace(m.catenary.dropper, slack_in_compression=False)))
    sc = [Scenario(320 / 3.6, (), 400.0)]  # a strong push, so that droppers near the head go slack
    slack = _short(m, sc).runs[0].contact_force_N
    both = _short(stiff, sc).runs[0].contact_force_N
    assert np.abs(both - slack).max() > 1.0


def test_stats_are_plausible(run250):
    s = run250.runs[0].stats
    assert abs(s["mean_N"] - 130.6) < 0.02 * 130.6
    assert 5.0 < s["std_N"] < 60.0
    assert s["min_N"] > 0 and s["contact_loss_pct"] == 0.0
    assert 10.0 < s["max_uplift_mm"] < 120.0


def test_slow_pantograph_lifts_wire_by_static_elasticity():
    """10 km/h from the first support to mid-span: dynamic uplift = static response within 5 %."""
    m = load_model("en50318", 2)
    m = m.with_element_length(1.0)
    shape = solve_shape(m)  # 1 m elements: the quasi-static check needs no finer mesh
    r = simulate(m, [Scenario(10 / 3.6)], device=CPU, section_m=(0.0, 40.0), lead_spans=0.0,
                 duration_s=27.5 / (10 / 3.6), preparation=Preparation(m, mesh=shape.mesh, shapes={(): shape}))
    run = r.runs[0]
    pk = m.pantograph.contact_stiffness_N_per_m
    k = int(np.argmin(np.abs(run.x_m - 27.5)))
    x, Fc = run.x_m[k], run.contact_force_N[k]
    cw = shape.mesh.contact_wire_nodes
    xs = shape.mesh.X_design[cw, 0]
    H = m.catenary.contact_wire_height_m
    uplift_dyn = (run.head_m[k] - Fc / pk) - (np.interp(x, xs, shape.X[cw, 2]) - H)
    Xs, _ = static_equilibrium(shape, contact_wire_point_load(shape.mesh, x, Fc))
    uplift_static = np.interp(x, xs, Xs[cw, 2] - shape.X[cw, 2])
    assert uplift_static > 0.02
    assert abs(uplift_dyn - uplift_static) < 0.05 * uplift_static


@pytest.mark.parametrize("pantographs", [1, 2])
def test_float32_matches_float64(device, pantographs):
    """Every pantograph's statistics within 0.5 % (a train of two 20 m apart on the 55-110 m
    section); on CUDA float32 is compiled with fast math (kernels/interface.py), float64 not."""
    m = load_model("en50318", 3).with_train(pantographs, 20.0)
    prep, section = Preparation(m), ((55.0, 110.0) if pantographs > 1 else None)
    r64 = simulate(m, [Scenario(320 / 3.6)], device=device, precision=64, preparation=prep, section_m=section).runs[0]
    r32 = simulate(m, [Scenario(320 / 3.6)], device=device, precision=32, preparation=prep, section_m=section).runs[0]
    for p64, p32 in zip(r64.pantographs, r32.pantographs):
        for key in ("mean_N", "std_N", "max_N", "min_N", "stat_max_N", "max_uplift_mm"):
            assert abs(p32.stats[key] - p64.stats[key]) < 0.005 * abs(p64.stats[key]), key


def _short(m, scenarios, device=CPU, **kw):
    return simulate(m, scenarios, device=device, duration_s=0.25, section_m=(27.5, 137.5), **kw)


def test_identical_instances_identical_results(device):
    m = load_model("en50318", 3)
    r = _short(m, [Scenario(300 / 3.6, (Defect(2, 5, -0.005),))] * 3, device)
    f = np.stack([q.contact_force_N for q in r.runs])
    assert np.array_equal(f[0], f[1]) and np.array_equal(f[0], f[2])
    assert np.array_equal(r.final_u_m[0], r.final_u_m[2])


def test_mixed_batch_equals_single_runs():
    m = load_model("en50318", 3)
    prep = Preparation(m)
    sc = [Scenario(250 / 3.6), Scenario(320 / 3.6, (Defect(2, 3, -0.005),)), Scenario(280 / 3.6, (), 150.0)]
    batch = _short(m, sc, preparation=prep)
    for b, s in enumerate(sc):
        single = _short(m, [s], preparation=prep)
        assert np.array_equal(single.runs[0].contact_force_N, batch.runs[b].contact_force_N)
        assert np.array_equal(single.final_u_m[0], batch.final_u_m[b])
    assert not np.array_equal(batch.runs[0].contact_force_N, batch.runs[1].contact_force_N)


@pytest.fixture
def cpu_blocks():
    """CPU blocks of several threads (fibers that switch at each barrier): a barrier missing
    from the fused kernel lets a thread run ahead and read its neighbours' stale nodes."""
    import warp as wp

    old = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    yield
    wp.config.enable_cpu_blocks = old


# layouts (kernel, block_dim, parts) per device: the fused kernel with one thread, strided fibers
# and owned (a thread per element and node) on the CPU, in one block and in clusters, strided and
# owned, on CUDA (sm_90+); the resident kernel with one thread and with fibers on the CPU, with
# its block sizes on CUDA
LAYOUTS = {"cpu": (("fused", 1, 1), ("fused", 8, 1), ("fused", 800, 1), ("resident", 1, 1), ("resident", 8, 1)),
           "cuda": (("fused", 256, 1), ("fused", 1024, 1), ("fused", 64, 8), ("fused", 128, 8), ("fused", 64, 16),
                    ("resident", 256, 1), ("resident", 512, 1), ("resident", 1024, 1))}


@pytest.mark.parametrize("pantographs", [1, 2])
def test_sample_kernels_equal_three_launch_steps(cpu_blocks, device, pantographs):
    """The same arithmetic every way: bit for bit on the CPU; on CUDA within rounding, where the
    compiler may order a few operations differently. With a train of two pantographs (15 m
    apart) every pantograph's force and state too."""
    import warp as wp

    m = load_model("en50318", 3).with_train(pantographs, 15.0)
    # 0.55 m elements: 800 threads own every element and node; 716 cables, so the owned kernel's
    # droppers take the threads from 736 on (a warp of their own: fused.dropper_thread)
    m = m.with_element_length(0.55)
    prep = Preparation(m)
    sc = [Scenario(320 / 3.6, (Defect(2, 3, -0.005),)), Scenario(250 / 3.6)]
    steps = _short(m, sc, device, preparation=prep, engine=EngineOptions(kernel="steps"))
    assert steps.kernel["kernel"] == "steps"
    cuda = wp.get_device(device).is_cuda
    mesh = steps.shapes[0].mesh
    assert fused.dropper_thread(mesh.n_cables) == 736 > mesh.n_cables
    n_owned = fused.owned_threads(mesh.n_cables, mesh.n_droppers, mesh.n_nodes)
    for kernel, block_dim, parts in LAYOUTS["cuda" if cuda else "cpu"]:
        if parts > 1 and wp.get_device(device).arch < 90:
            continue  # thread-block clusters need sm_90
        one = _short(m, sc, device, preparation=prep,
                     engine=EngineOptions(kernel=kernel, block_dim=block_dim, parts=parts))
        assert one.kernel["kernel"] == kernel
        assert one.kernel["owned"] == (kernel == "fused" and block_dim * parts >= n_owned)
        tol = 1e-9 * steps.runs[0].contact_force_N.max() if cuda else 0.0
        for a, b in zip(steps.runs, one.runs):
            assert len(a.pantographs) == len(b.pantographs) == pantographs
            for pa, pb in zip(a.pantographs, b.pantographs):
                assert np.abs(pa.contact_force_N - pb.contact_force_N).max() <= tol, (kernel, block_dim, parts)
            assert np.abs(a.uplift_support_m - b.uplift_support_m).max() <= (1e-12 if cuda else 0.0)
        assert np.abs(steps.final_u_m - one.final_u_m).max() <= (1e-12 if cuda else 0.0)
        assert np.abs(steps.final_y_m - one.final_y_m).max() <= (1e-12 if cuda else 0.0)


def test_window_kernel_equals_three_launch_step(cpu_blocks, device, monkeypatch):
    """The window kernel (each block its stretch of the line and the hops about it, several steps
    between the instance's barriers): the three-launch step's forces and state, bit for
    bit on the CPU (every window a launch, the blocks one after another), within rounding on
    CUDA in 8 and 16 blocks; the head crosses from block to block. A diverging instance is
    taken out alone. A block holding fewer hops than its window's steps reach gives other
    numbers, or the lead's fault."""
    import warp as wp

    from oclwarp import engine

    m = load_model("en50318", 3).with_element_length(1.0)
    prep = Preparation(m)
    sc = [Scenario(320 / 3.6, (Defect(2, 3, -0.005),)), Scenario(250 / 3.6)]
    steps = _short(m, sc, device, preparation=prep, engine=EngineOptions(kernel="steps"))
    dev = wp.get_device(device)
    if dev.is_cuda and dev.arch < 90:
        pytest.skip("the window kernel's grid barrier has run on sm_90 devices only")
    cuda = dev.is_cuda
    n_sub = round(1.0 / (steps.rate_hz * steps.dt_s))
    assert n_sub == 5
    monkeypatch.setattr(engine, "WINDOW_STEPS", n_sub)  # a sample a window: the hops held as few as may be
    for parts in ((8, 16) if cuda else (1, 8)):
        one = _short(m, sc, device, preparation=prep, engine=EngineOptions(kernel="window", parts=parts))
        assert one.kernel["layout"].startswith("window:") and one.kernel["parts"] == parts
        assert one.kernel["window_steps"] == n_sub
        tol = 1e-9 * steps.runs[0].contact_force_N.max() if cuda else 0.0
        for a, b in zip(steps.runs, one.runs):
            assert np.abs(a.contact_force_N - b.contact_force_N).max() <= tol, parts
            assert np.abs(a.uplift_support_m - b.uplift_support_m).max() <= (1e-12 if cuda else 0.0)
        assert np.abs(steps.final_u_m - one.final_u_m).max() <= (1e-12 if cuda else 0.0)
        assert np.abs(steps.final_y_m - one.final_y_m).max() <= (1e-12 if cuda else 0.0)
    # a diverging instance (its start NaN) is taken out, the other one's numbers as before
    poisoned = _short(m, sc, device, preparation=prep, engine=EngineOptions(kernel="window", parts=8, poison=(0,)))
    assert poisoned.runs[0].diverged_at_s is not None and poisoned.runs[1].diverged_at_s is None
    assert np.abs(poisoned.runs[1].contact_force_N - steps.runs[1].contact_force_N).max() <= tol
    # three hops short of the window's reach: the stretch's edge reads wrong nodes
    monkeypatch.setattr(engine, "WINDOW_MARGIN", -3)
    try:
        short = _short(m, sc[:1], device, preparation=prep, engine=EngineOptions(kernel="window", parts=8))
    except OptionError as exc:
        assert "beyond the hops" in str(exc)
    else:
        assert np.abs(steps.final_u_m[:1] - short.final_u_m).max() > 1e-9


def test_window_shares_hold_every_node_and_its_reach():
    """`engine.window_shares`: every node stored by one block, every cable's warm start by one;
    a block holds each node within `depth` hops of its stretch, at its hop count, and each
    element whose nodes (the bending law's neighbours too) it holds, its end forces at the
    shared slots of the element's thread in slot order; a block too small, a train, or the CPU
    without Warp's CPU blocks is a clear error."""
    from oclwarp.engine import WINDOW_MARGIN, _incidence, bending_reach, window_shares
    from oclwarp.kernels import window

    m = load_model("en50318", 3).with_element_length(1.0)
    mesh = Preparation(m).mesh
    start, incidence = _incidence(mesh)
    mc = mesh.n_cables
    for parts, steps in ((1, 8), (4, 8), (8, 4)):
        h = window_shares(mesh, parts, steps)
        bd = h["block_dim"]
        assert h["depth"] == bending_reach(mesh) * steps + WINDOW_MARGIN and bending_reach(mesh) == 2
        te, tn = h["thread_element"].reshape(parts, bd), h["thread_node"].reshape(parts, bd)
        stored = tn[h["node_store"].reshape(parts, bd) != 0]
        assert sorted(stored) == list(range(mesh.n_nodes))
        primary = te[(h["element_primary"].reshape(parts, bd) != 0) & (te >= 0) & (te < mc)]
        assert sorted(primary) == list(range(mc))
        for k in range(parts):
            assert te[k, -1] == -1 and tn[k, -1] == -1  # the last thread carries the pantograph
            held = tn[k][tn[k] >= 0]
            assert (h["local_of"][k][held] == np.arange(len(held))).all()
            own = np.flatnonzero(h["owner"] == k)
            # hops by breadth-first search over the elements' connections
            ends = np.concatenate([mesh.cable_nodes, mesh.dropper_nodes])
            hops = np.full(mesh.n_nodes, -1)
            hops[own] = 0
            for d in range(1, h["depth"] + 1):
                nxt = np.zeros(mesh.n_nodes, bool)
                for a, b in ((0, 1), (1, 0)):
                    nxt[ends[hops[ends[:, a]] == d - 1, b]] = True
                hops[nxt & (hops < 0)] = d
            assert sorted(held) == sorted(np.flatnonzero(hops >= 0))
            assert (h["node_hops"].reshape(parts, bd)[k, :len(held)] == hops[held]).all()
            for j in np.flatnonzero(tn[k] >= 0):
                i, row = tn[k, j], k * bd + j
                want = [q for q in incidence[start[i]:start[i + 1]] if (q >> 1) in set(te[k].tolist())]
                got = h["node_slots"][row, :h["node_count"][row]]
                assert [2 * te[k, q >> 1] + (q & 1) for q in got] == want
                if hops[i] <= h["depth"] - 2:  # a node the window steps: all its elements held
                    assert len(want) == start[i + 1] - start[i]
            for j in np.flatnonzero(te[k] >= 0):
                e = te[k, j]
                nodes = ends[e].tolist()
                if e < mc:
                    nodes += [mesh.cable_nodes[mesh.cable_neighbours[e, 0], 0],
                              mesh.cable_nodes[mesh.cable_neighbours[e, 1], 1]]
                assert (h["local_of"][k][nodes] >= 0).all()
                assert (tn[k][h["element_local"][k * bd + j]] == np.r_[nodes, nodes[:2]][:4]).all()
            d0 = window.WARP * -(-(te[k][(te[k] >= 0) & (te[k] < mc)].size) // window.WARP)
            assert (te[k][d0:][te[k][d0:] >= 0] >= mc).all()  # the droppers from a whole warp on
    with pytest.raises(OptionError, match="block_dim 64 is out of range for the window kernel in 4 blocks"):
        window_shares(mesh, 4, 8, block_dim=64)
    with pytest.raises(OptionError, match="the window kernel runs one pantograph, not 2"):
        _short(m.with_train(2, 15.0), [Scenario(80.0)], engine=EngineOptions(kernel="window", parts=4))
    with pytest.raises(OptionError, match=r"parts \(blocks per instance\) 2000 is out of range: allowed 1 .. 1024"):
        _short(m, [Scenario(80.0)], engine=EngineOptions(kernel="window", block_dim=64, parts=2000))
    import warp as wp

    if not wp.config.enable_cpu_blocks:  # a block of several threads on the CPU needs Warp's CPU blocks
        with pytest.raises(OptionError, match="needs Warp's CPU blocks"):
            _short(m, [Scenario(80.0)], engine=EngineOptions(kernel="window", parts=4))


def test_fused_clusters_taken_in_turns_equal_the_three_launch_step(device):
    """A batch of more fused clusters than the SMs hold at once, which they take in turns
    (`layouts.fused_layouts`), gives every instance the three-launch step's forces and state."""
    import warp as wp

    dev = wp.get_device(device)
    if not dev.is_cuda or dev.arch < 90:
        pytest.skip("thread-block clusters need CUDA sm_90")
    m = load_model("en50318", 3).with_element_length(0.5)
    prep = Preparation(m)
    B = dev.sm_count // 16 + 1  # one cluster of 16 blocks more than the SMs take at once
    sc = [Scenario((250 + 10 * k) / 3.6, (Defect(2, 3, -0.005),) if k % 2 else ()) for k in range(B)]
    steps = _short(m, sc, device, preparation=prep, engine=EngineOptions(kernel="steps"))
    turns = _short(m, sc, device, preparation=prep, engine=EngineOptions(kernel="fused", block_dim=64, parts=16))
    assert turns.kernel["owned"] and len(turns.runs) == B
    tol = 1e-9 * max(r.contact_force_N.max() for r in steps.runs)
    for a, b in zip(steps.runs, turns.runs):
        assert np.abs(a.contact_force_N - b.contact_force_N).max() <= tol
    assert np.abs(steps.final_u_m - turns.final_u_m).max() <= 1e-12


def test_fused_candidates_while_their_clusters_fit_a_few_turns(monkeypatch):
    """On an sm_90 device of 132 SMs at the default mesh (16 blocks of 352 threads, or 8 of 704,
    own an instance): the fused kernel is measured while the SMs take the batch's clusters in at
    most MAX_FUSED_TURNS turns, and the layout without a measurement is fused only while they take
    them at once; the window kernel while each instance of one pantograph may have 16 SMs."""
    from types import SimpleNamespace

    from oclwarp import engine, layouts
    from oclwarp.mesh import build_mesh

    gpu = SimpleNamespace(is_cuda=True, arch=90, sm_count=132, name="sm_90 stand-in",
                          max_shared_memory_per_block=232448)
    monkeypatch.setattr(layouts.wp, "get_device", lambda d: d)  # the stand-ins pass as they are
    mesh = build_mesh(load_model("en50318").catenary)
    assert 8 * 704 >= fused.owned_threads(mesh.n_cables, mesh.n_droppers, mesh.n_nodes) > 8 * 672

    def clusters(B, **kw):
        return [(c.parts, c.block_dim) for c in layouts.fused_layouts(mesh, B, gpu, **kw)]

    assert clusters(1) == clusters(8) == [(16, 352), (8, 704)]
    assert clusters(9, turns=1) == [(8, 704)] and clusters(17, turns=1) == []
    assert clusters(49) == [(16, 352), (8, 704)]  # 49 clusters of 16 blocks: 784 blocks, 6 turns of 132 SMs
    assert clusters(50) == [(8, 704)] and clusters(99) == [(8, 704)] and clusters(100) == []
    monkeypatch.setattr(layouts, "resident_fits", lambda *a: True)
    assert layouts.default_layout(mesh, 8, 32, gpu).kernel == "fused"
    assert layouts.default_layout(mesh, 24, 32, gpu).kernel == "resident"
    assert any(c.kernel == "fused" for c in layouts.candidate_layouts(mesh, 24, 32, gpu))
    # the window kernel for one pantograph while each instance may have 16 SMs: a power of two of them
    def windows(B, **kw):
        return [(c.parts, c.block_dim) for c in layouts.candidate_layouts(mesh, B, 32, gpu, **kw) if c.kernel == "window"]

    assert windows(1) == [(128, 160)] and windows(2) == [(64, 192)] and windows(8) == [(16, 448)]
    assert windows(9) == [] and windows(1, pantographs=2) == []
    cpu = SimpleNamespace(is_cuda=False, arch=0, sm_count=0, name="cpu stand-in")
    one_thread = engine.Layout("fused", 1, 1)
    assert layouts.default_layout(mesh, 24, 64, cpu) == layouts.default_layout(mesh, 1, 64, cpu) == one_thread


@pytest.mark.parametrize("pantographs", [1, 2])
def test_cpu_threads_give_the_one_thread_run_bit_for_bit(pantographs):
    """The CPU's host threads: one run split among 2 and 3 threads (more threads than this
    machine's cores: the barrier yields), and a batch of three shared out in whole instances,
    give the one thread's forces, uplifts and final state bit for bit; a run that diverges
    while split is flagged and ends (no thread left at the barrier)."""
    m = load_model("en50318", 3).with_train(pantographs, 15.0)
    prep = Preparation(m)

    def run(sc, **engine):  # 0.1 s: the suite runs it beside another worker, the threads on one core
        return simulate(m, sc, device=CPU, duration_s=0.1, section_m=(27.5, 137.5), preparation=prep,
                        engine=EngineOptions(**engine))

    one = [Scenario(320 / 3.6, (Defect(2, 3, -0.005),))]
    three = one + [Scenario(250 / 3.6), Scenario(280 / 3.6, (), 150.0)]
    for sc, counts in ((one, (2, 3)), (three, (2,))):
        base = run(sc, threads=1)
        assert base.kernel["threads"] == 1 and base.runs[0].contact_force_N.size == 100
        assert base.runs[0].contact_force_N.min() > 50.0  # in contact throughout
        for n in counts:
            got = run(sc, threads=n)
            assert got.kernel["threads"] == n
            for a, b in zip(base.runs, got.runs):
                for pa, pb in zip(a.pantographs, b.pantographs):
                    assert np.array_equal(pa.contact_force_N, pb.contact_force_N), (len(sc), n)
                assert np.array_equal(a.uplift_support_m, b.uplift_support_m)
            for field in ("final_u_m", "final_v_m_s", "final_y_m"):
                assert np.array_equal(getattr(base, field), getattr(got, field)), (len(sc), n, field)
    bad = run(one, threads=2, poison=(0,))
    assert bad.runs[0].diverged_at_s is not None
    with pytest.raises(OptionError, match="threads 0 is out of range"):
        run(one, threads=0)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="needs a process affinity (Linux)")
def test_a_process_pinned_to_one_core_starts_one_worker_and_one_thread():
    """The host workers (pool.host_workers), a study's (all but one, at least one) and the CPU
    engine's threads (engine.cpu_threads) count the cores the process may use, not the
    machine's: a process pinned to one core asks for one of each."""
    code = ("import os; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}); "
            "from oclwarp.pool import host_workers, usable_cores; from oclwarp import engine; "
            "from oclwarp.study.run import StudySettings; "
            "print(usable_cores(), host_workers(None), engine.cpu_threads(), StudySettings(88.9).host_workers())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["1", "1", "1", "1"]


def test_thread_shares_cut_the_line_and_share_only_the_nodes_at_the_cuts():
    """engine.thread_shares: each host thread a stretch of the line, both wires and their
    droppers (every element and node in one run of one thread, a thread's runs in index order,
    the threads' element counts within 2 % of each other, each thread's elements and nodes at x
    within its stretch); its shared_node against a walk over the elements: a node is shared
    exactly where elements of two threads act on it; one thread shares none, and a split line
    only the few nodes at its cuts (the wires' and the dropper's there)."""
    from oclwarp.engine import thread_shares

    mesh = Preparation(load_model("en50318", 3), workers=1).mesh
    ends = np.concatenate([mesh.cable_nodes, mesh.dropper_nodes])
    x = mesh.X_design[:, 0]
    assert not thread_shares(mesh, 1)["shared_node"].any()
    for threads in (2, 3):
        sh = thread_shares(mesh, threads)
        owner = {}
        for kind, n in (("element", len(ends)), ("node", mesh.n_nodes)):
            own = np.full(n, -1)
            runs, first = sh[f"{kind}_run"], sh[f"{kind}_run_start"]
            assert first[0] == 0 and first[-1] == len(runs)
            for t in range(threads):
                mine = runs[first[t]:first[t + 1]]
                assert np.all(mine[1:, 0] >= mine[:-1, 1])
                for lo, hi in mine:
                    assert (own[lo:hi] == -1).all()
                    own[lo:hi] = t
            assert (own >= 0).all()
            owner[kind] = own
        counts = np.bincount(owner["element"], minlength=threads)
        assert counts.max() - counts.min() <= 0.02 * len(ends), counts
        xe = 0.5 * (x[ends[:, 0]] + x[ends[:, 1]])
        for t in range(threads - 1):
            assert xe[owner["element"] == t].max() <= xe[owner["element"] == t + 1].min()
            assert x[owner["node"] == t].max() <= x[owner["node"] == t + 1].min()
        touched = [set() for _ in range(mesh.n_nodes)]
        for e, (i, j) in enumerate(ends):
            touched[i].add(owner["element"][e])
            touched[j].add(owner["element"][e])
        want = np.array([len(o) > 1 for o in touched])
        got = sh["shared_node"]
        assert got.dtype == np.int32 and np.array_equal(got.astype(bool), want), threads
        assert 0 < want.sum() <= 3 * (threads - 1), want.sum()


def test_resident_instance_fits_two_blocks_an_sm_at_half_metre_elements():
    """The resident kernel's shared memory (one vector and a weight an element, u and v a node):
    two blocks of en50318 at 0.5 m in float32 share an H100's SM (228 kB; 145 kB a block before,
    with both end forces and the warm starts in shared memory, left room for one); 1024 threads
    get one block (64 registers a thread); float64 and the default 0.22 m mesh in float32 fit
    one block; float64 on the default mesh does not fit."""
    from oclwarp.kernels import resident
    from oclwarp.mesh import build_mesh

    sm, block_max = 228 * 1024, 227 * 1024
    for element_m, word, fits, blocks in ((0.5, 4, True, {256: 2, 512: 2, 1024: 1}),
                                          (0.5, 8, True, {256: 1, 512: 1, 1024: 1}),
                                          (None, 4, True, {256: 1, 512: 1, 1024: 1}),
                                          (None, 8, False, None)):
        m = load_model("en50318")
        mesh = build_mesh((m.with_element_length(element_m) if element_m else m).catenary)
        for bd in (256, 512, 1024):
            need = resident.shared_bytes(mesh.n_nodes, mesh.n_cables, mesh.n_droppers, word, bd)
            # u, v: 2 n vec3; one vec3 and one scalar an element; Warp's offset slot a thread
            assert need >= word * (6 * mesh.n_nodes + 4 * (mesh.n_cables + mesh.n_droppers)) + 4 * bd
            assert (need <= block_max) == fits, (element_m, word, bd, need)
            if fits:
                assert resident.blocks_per_sm(need, bd, sm) == blocks[bd], (element_m, word, bd, need)


def test_measured_layout_is_the_fastest_candidate_and_kept(monkeypatch, tmp_path, caplog):
    """choose_layout times the candidates on the batch itself and keeps the winner per device,
    mesh, batch class and precision: a candidate made slower on purpose (50 ms added to each of
    its samples) loses, and a second call measures nothing. The machine's record keeps it for
    the next process: one that starts afresh takes the recorded layout without a measurement,
    even where its own timing would rank the candidates the other way; another set of
    candidates is measured and recorded beside it; an unreadable record is measured again and
    rewritten; a folder that cannot be written leaves each process its own measurement."""
    import time

    from oclwarp import engine, layouts

    m = load_model("en50318", 3)
    shape = shape_of("en50318", 3)

    def batch(n):  # n copies of the instance
        return engine.BatchModel.build(shape.mesh, [shape] * n, pantographs=[m.pantograph] * n, frame_rest=[0.0] * n,
                                       x_start=[1.0] * n, speed=[80.0] * n, set_force=[150.0] * n)

    bm = batch(1)
    state = bm.initial_state()
    fast, slow = engine.Layout("fused", 1, 1), engine.Layout("resident", 1, 1)
    runner = engine.ExplicitSolver.sample_runner
    trials, slower = [], ["resident"]

    def timed(solver, *args):
        run = runner(solver, *args)
        trials.append(solver.layout.kernel)
        if solver.layout.kernel in slower:
            return lambda samples=1: (run(samples), time.sleep(0.05 * samples))
        return run

    monkeypatch.setattr(engine.ExplicitSolver, "sample_runner", timed)
    record = layouts.MeasuredLayouts(tmp_path / "cache" / layouts.MeasuredLayouts.FILE)

    def choose(b, cands, rec=record):
        return layouts.choose_layout(b, b.initial_state(), 5e-5, 20, candidates=cands, record=rec)

    layouts._MEASURED.clear()
    best = layouts.choose_layout(bm, state, 5e-5, 20, candidates=[slow, fast], record=record)
    assert best == fast
    times = best.measured_ms_per_sample
    assert times["0"] > 50 > times["1"]  # the slow one's 50 ms a sample, measured
    assert choose(bm, [slow, fast]) is best  # kept
    assert trials == ["resident", "fused"]
    # a batch of another size in the same class (a study's next batch, fewer of it feasible) takes it
    # too; a class of its own, or a kept layout not among the batch's candidates, is measured
    assert [layouts.batch_class(b) for b in (1, 2, 3, 4, 5, 208, 250, 256, 257)] == [1, 2, 4, 4, 8, 256, 256, 256, 512]
    bm3, bm4 = batch(3), batch(4)
    best3 = choose(bm3, [slow, fast])
    assert trials == ["resident", "fused"] * 2 and best3 is not best
    assert choose(bm4, [slow, fast]) is best3
    other = engine.Layout("steps")
    again = choose(bm4, [slow, other])
    assert trials == ["resident", "fused"] * 2 + ["resident", "steps"] and again == other
    # the next process (the process's choices gone) with the fused kernel now the slow one: the record's
    layouts._MEASURED.clear()
    slower[:] = ["fused"]
    assert choose(bm, [slow, fast]) == fast and choose(bm4, [slow, other]) == other
    assert len(trials) == 6
    table = json.loads(record.path.read_text())
    assert len(table) == 3 and {e["kernel"] for e in table.values()} == {"fused", "steps"}
    # another set of candidates: measured (the resident one wins now) and recorded beside the others
    layouts._MEASURED.clear()
    assert choose(bm, [fast, slow]) == slow and len(json.loads(record.path.read_text())) == 4
    # an unreadable record: measured again, rewritten whole
    layouts._MEASURED.clear()
    record.path.write_text("{not json")
    with caplog.at_level("WARNING", logger="oclwarp.layouts"):
        assert choose(bm, [slow, fast]) == slow
    assert "unreadable" in caplog.text and len(json.loads(record.path.read_text())) == 1
    # a folder that cannot be written (a file where it should be): measured, said once, nothing written
    layouts._MEASURED.clear()
    (tmp_path / "blocked").write_text("")
    stuck = layouts.MeasuredLayouts(tmp_path / "blocked" / layouts.MeasuredLayouts.FILE)
    monkeypatch.setattr(layouts.MeasuredLayouts, "_warned", False)
    caplog.clear()
    with caplog.at_level("WARNING", logger="oclwarp.layouts"):
        assert choose(bm, [slow, fast], stuck) == slow
        layouts._MEASURED.clear()
        assert choose(bm, [slow, fast], stuck) == slow
    assert len(trials) == 6 + 2 + 2 + 4 and caplog.text.count("cannot be kept") == 1
    layouts._MEASURED.clear()


def test_devices_agree():
    """CUDA against the CPU: the same kernels, float64 statistics within 0.5 %, traces within
    1e-3 of the peak force."""
    if len(devices()) < 2:
        pytest.skip("needs a CUDA device beside the CPU")
    m = load_model("en50318", 3)
    prep = Preparation(m)
    sc = [Scenario(320 / 3.6), Scenario(250 / 3.6, (Defect(2, 5, -0.005),))]
    cpu = simulate(m, sc, device="cpu", preparation=prep)
    gpu = simulate(m, sc, device=devices()[1], preparation=prep)
    for a, b in zip(cpu.runs, gpu.runs):
        for k, v in a.stats.items():
            assert abs(b.stats[k] - v) <= 0.005 * abs(v) + 1e-9, k
        assert np.abs(a.contact_force_N - b.contact_force_N).max() < 1e-3 * a.contact_force_N.max()


def test_float32_batch_of_identical_instances(device):
    m = load_model("en50318", 3)
    r = _short(m, [Scenario(300 / 3.6)] * 8, device, precision=32)
    f = np.stack([q.contact_force_N for q in r.runs])
    assert np.array_equal(f[0], f[7]) and all(q.diverged_at_s is None for q in r.runs)


@pytest.mark.parametrize("pantographs, precision", [(1, 64), (2, 64), (1, 32)])
def test_nan_instance_is_flagged_and_isolated(device, pantographs, precision):
    """A NaN start is flagged and leaves its batch's other instances as they run alone; in
    float32 too, which CUDA compiles with fast math (kernels/interface.py): its approximations
    must keep the NaN that the divergence check looks for."""
    m = load_model("en50318", 3).with_train(pantographs, 15.0)
    prep = Preparation(m)
    sc = [Scenario(300 / 3.6)] * 3
    clean = _short(m, sc, device, preparation=prep, precision=precision)
    poisoned = _short(m, sc, device, preparation=prep, precision=precision, engine=EngineOptions(poison=(1,)))
    assert poisoned.runs[1].diverged_at_s is not None
    assert np.isnan(poisoned.runs[1].contact_force_N[-1])
    assert all(np.isnan(p.contact_force_N[-1]) for p in poisoned.runs[1].pantographs)
    for b in (0, 2):
        assert poisoned.runs[b].diverged_at_s is None
        for p, q in zip(poisoned.runs[b].pantographs, clean.runs[b].pantographs):
            assert np.array_equal(p.contact_force_N, q.contact_force_N)


def test_a_coarse_mesh_runs_clean_at_its_default_step():
    """1 m elements at 320 km/h: one Newton correction a step let this run diverge at 1.74 s
    (docs/model.md); the engine gives elements over 0.5 m two, and the run stays clean and equal
    in its statistics to the same run at half the step."""
    m = load_model("en50318").with_element_length(1.0)
    full = simulate(m, [Scenario(320 / 3.6)], device=CPU, workers=1)
    assert full.runs[0].diverged_at_s is None and full.dt_s == pytest.approx(2.0e-4)
    half = simulate(m, [Scenario(320 / 3.6)], device=CPU, workers=1, dt_s=1.0e-4).runs[0]
    assert abs(full.runs[0].stats["std_N"] - half.stats["std_N"]) < 0.01 * half.stats["std_N"]


def test_step_above_stability_limit_is_refused():
    m = load_model("en50318", 2)
    with pytest.raises(OptionError, match=r"stability limit \d\.\d+e-0\d s"):
        simulate(m, [Scenario(80.0)], device=CPU, dt_s=1e-3, duration_s=0.01)


def test_bad_scenario_values():
    m = load_model("en50318", 2)
    with pytest.raises(OptionError, match="speed"):
        simulate(m, [Scenario(-1.0)], device=CPU)
    with pytest.raises(OptionError, match="precision"):
        simulate(m, [Scenario(50.0)], device=CPU, precision=16, duration_s=0.01)
    for n in (0, 9):
        with pytest.raises(OptionError, match=f"newton_iters {n} is out of range: allowed 1 .. 8"):
            simulate(m, [Scenario(50.0)], device=CPU, duration_s=0.01, engine=EngineOptions(newton_iters=n))


def test_float32_keeps_a_1km_section_at_rest():
    """seed18 spans 990 m (1010 m anchor to anchor): in float32 the TCUD shape must stay put to well
    under a millimetre. Absolute float32 positions would round chords 1 km from the origin by
    6e-5 m, i.e. forces of kN on 0.5 m elements."""
    m = load_model("seed18")
    r = simulate(m, [Scenario(0.0)], device=CPU, precision=32, pantograph=False, duration_s=0.2)
    assert r.runs[0].diverged_at_s is None
    assert np.abs(r.final_u_m).max() < 1e-4
