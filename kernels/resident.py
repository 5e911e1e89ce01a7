"""Instance-resident batch kernel: one thread block owns an instance for a whole output sample.

The three-launch step streams every instance's whole state through global memory at every
step (about 190 B per node-step), which bounds a large batch by memory bandwidth. Here the
block loads its instance's displacements, velocities and cable warm starts into shared memory
(Warp tiles with shared storage) once per sample, runs the sample's steps there with the
block's barrier between the phases, and writes the state back once. Per step only the
instance's read-only reference arrays (chords, unstrained lengths, inverse masses) and the
shared topology are read, which the L2 cache holds for the instances resident at a time.

Order within a step and the arithmetic are those of kernels/fused.py (`cable_end_forces`,
`dropper_end_forces`, `locate`, `penalty`, `pantograph_update`, `contact_load`, `leapfrog`,
`write_sample`), so the results equal the fused kernel's bitwise on the same device.
The tile sizes are compile-time constants: one kernel per mesh size (`make`), and the mesh
must fit the block's shared memory (`shared_bytes`).
"""

import functools

import warp as wp

from . import pantograph
from .interface import OPTIONS
from .native import cluster_barrier, shared_set

MAX_PANTOGRAPHS = 4  # contacts a block keeps in shared memory (oclwarp.model.MAX_PANTOGRAPHS)


def shared_bytes(n_nodes: int, n_cables: int, n_droppers: int, real_bytes: int) -> int:
    """Shared memory of one block: u, v per node, two end forces per element, a warm start
    per cable (vec3 each), and each pantograph's contact (three scalars)."""
    return 3 * real_bytes * (2 * n_nodes + 2 * (n_cables + n_droppers) + n_cables) + 3 * 8 * MAX_PANTOGRAPHS


@functools.lru_cache(maxsize=None)
def make(dtype, block_dim: int, n_nodes: int, n_cables: int, n_droppers: int):
    p = pantograph.make(dtype)
    vec3, Wire, Numerics, Pantograph = p["vec3"], p["Wire"], p["Numerics"], p["Pantograph"]
    State, Scratch, Samples = p["State"], p["Scratch"], p["Samples"]
    cable_end_forces, dropper_end_forces, flexibility = p["cable_end_forces"], p["dropper_end_forces"], p["flexibility"]
    contact_load, leapfrog, locate, penalty, runaway = (p["contact_load"], p["leapfrog"], p["locate"], p["penalty"],
                                                        p["runaway"])
    pantograph_update, position, write_sample = p["pantograph_update"], p["position"], p["write_sample"]
    train_size = p["train_size"]
    zero = dtype(0.0)
    N_NODES = n_nodes
    N_CABLES = n_cables
    N_ELEMENTS = n_cables + n_droppers
    N_ENDS = 2 * N_ELEMENTS
    N_PANTOGRAPHS = MAX_PANTOGRAPHS  # tile shapes: compile-time constants of this closure
    N_CONTACT = 2 * MAX_PANTOGRAPHS

    @wp.kernel(module="unique", module_options=OPTIONS, launch_bounds=block_dim, enable_backward=False)
    def advance_sample(n_steps: int, dt: dtype, w: Wire, num: Numerics, train: wp.array(dtype=Pantograph),
                       s: State, sc: Scratch, out: Samples):
        b, lane = wp.tid()
        if s.active[b] == 0:  # uniform over the block: no thread is left waiting at a barrier
            return
        nt = wp.block_dim()
        u = wp.tile_zeros(shape=N_NODES, dtype=vec3, storage="shared")
        v = wp.tile_zeros(shape=N_NODES, dtype=vec3, storage="shared")
        end_force = wp.tile_zeros(shape=N_ENDS, dtype=vec3, storage="shared")
        warm = wp.tile_zeros(shape=N_CABLES, dtype=vec3, storage="shared")
        contact_element = wp.tile_zeros(shape=N_PANTOGRAPHS, dtype=wp.int32, storage="shared")
        contact = wp.tile_zeros(shape=N_CONTACT, dtype=dtype, storage="shared")  # xi, force of each
        for i in range(lane, N_NODES, nt):
            shared_set(u, i, s.u[b, i])
            shared_set(v, i, s.v[b, i])
        for e in range(lane, N_CABLES, nt):
            shared_set(warm, e, s.cable_force[b, e])
        P = train_size(train.shape[0], s)
        p = train[b * P]  # the leading pantograph, in registers
        nc = w.cw_x.shape[0]
        if lane == nt - 1:
            for q in range(P):
                shared_set(contact_element, q, sc.contact_element[b * P + q])
        cluster_barrier()
        for _ in range(n_steps):
            for e in range(lane, N_ELEMENTS, nt):
                if e < N_CABLES:
                    i = w.cable_nodes[e, 0]
                    j = w.cable_nodes[e, 1]
                    # the flexibility is evaluated, not kept: shared memory holds the state instead
                    le = w.cable_l0[b, e]
                    ea = w.cable_EA[e]
                    we = w.cable_w[e]
                    f0 = warm[e]
                    f, c, fi, fj = cable_end_forces(f0, flexibility(f0, le, ea, we), w.cable_chord[b, e] + (u[j] - u[i]),
                                                    v[j] - v[i], le, ea, we, num.beta, num.newton_iters,
                                                    num.axial_damping)
                    shared_set(warm, e, f)
                    shared_set(end_force, 2 * e, fi)
                    shared_set(end_force, 2 * e + 1, fj)
                else:
                    d = e - N_CABLES
                    i = w.dropper_nodes[d, 0]
                    j = w.dropper_nodes[d, 1]
                    fi, fj = dropper_end_forces(w.dropper_chord[b, d] + (u[j] - u[i]), v[j] - v[i], w.dropper_k[d],
                                                w.dropper_l0[b, d], w.dropper_w[d], num.beta, num.bilateral)
                    shared_set(end_force, 2 * e, fi)
                    shared_set(end_force, 2 * e + 1, fj)
            if lane == nt - 1:  # the contacts at u_n and the pantographs' steps under them (as fused.py)
                n0 = s.step[b]
                for q in range(P):
                    r = b * P + q
                    pq = p
                    if q > 0:
                        pq = train[r]
                    x = position(pq, dt, n0)
                    kk = int(-1)
                    xi = zero
                    fc = zero
                    if x > w.cw_x[0] and x < w.cw_x[nc - 1]:
                        kk = locate(w.cw_x, x, contact_element[q])
                        xi, fc = penalty(x, w.cw_x[kk], w.cw_x[kk + 1], w.cw_zeta[b, kk] + u[w.cw_nodes[kk]][2],
                                         w.cw_zeta[b, kk + 1] + u[w.cw_nodes[kk + 1]][2], s.y[r, 2], pq.kc)
                    shared_set(contact_element, q, kk)
                    shared_set(contact, 2 * q, xi)
                    shared_set(contact, 2 * q + 1, fc)
                    pantograph_update(r, pq, fc, dt, s, s)
                s.step[b] = n0 + 1
            cluster_barrier()
            for i in range(lane, N_NODES, nt):
                if w.moving[i] != 0:
                    F = w.dead_load[i]
                    for q in range(w.incidence_start[i], w.incidence_start[i + 1]):
                        F = F + end_force[w.incidence[q]]
                    cwi = w.cw_index[i]
                    if cwi >= 0:
                        for q in range(P):
                            F = F + contact_load(cwi, contact_element[q], contact[2 * q], contact[2 * q + 1])
                    un, vn = leapfrog(F, u[i], v[i], w.inv_mass[b, i], num.alpha, dt)
                    shared_set(u, i, un)
                    shared_set(v, i, vn)
                    if runaway(un, num):
                        s.blown[b] = 1
            cluster_barrier()
        for i in range(lane, N_NODES, nt):
            s.u[b, i] = u[i]
            s.v[b, i] = v[i]
        for e in range(lane, N_CABLES, nt):
            s.cable_force[b, e] = warm[e]
        if lane == nt - 1:
            for q in range(P):
                sc.contact_element[b * P + q] = contact_element[q]
                sc.contact_xi[b * P + q] = contact[2 * q]
                sc.contact_force[b * P + q] = contact[2 * q + 1]
            slot = write_sample(b, n_steps, num, train, dt, s, out)
            for q in range(w.support_nodes.shape[0]):
                out.uplift[b, slot, q] = u[w.support_nodes[q]][2]

    return dict(advance_sample=advance_sample)
