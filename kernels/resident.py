"""Instance-resident batch kernel: one thread block owns an instance for a whole output sample.

The three-launch step streams every instance's whole state through global memory at every
step (about 190 B per node-step), which bounds a large batch by memory bandwidth. Here the
block loads its instance's displacements and velocities into shared memory (Warp tiles with
shared storage) once per sample, runs the sample's steps there with the block's barrier
between the phases, and writes them back once. Each element keeps one vector in shared
memory, not its two end forces: a cable's end force at I with damping (its force on J is that
less its weight, `cable_node_forces`), a dropper's pull (`dropper_node_forces`); the weights are
constants of the instance, loaded once. Each cable's Newton warm start stays in global memory,
read and written by the thread that owns the element (a load beside the element's own chord and
length, off the step's chain). So an instance needs about 12 B a node and 16 B an element
(float32): two blocks share an SM for the 0.5 m mesh, where the two end forces and the warm
starts in shared memory (145 kB) left room for one. Per step only the read-only reference
arrays and the warm starts go to global memory, which the L2 cache holds for the resident
instances.

Order within a step and the arithmetic are those of kernels/fused.py (`cable_step`,
`dropper_tension`, `slot_force`, `slot_spans`, `span_penalty`, `pantograph_update`, `contact_load`,
`leapfrog`, `write_sample`), so the results equal the fused kernel's bitwise on the CPU.
The tile sizes are compile-time constants: one kernel per mesh size (`make`), and the mesh
must fit the block's shared memory (`shared_bytes`).
"""

import functools

import warp as wp

from . import pantograph
from .interface import CONTACT_SLOTS, OPTIONS
from .native import cluster_barrier, shared_set

MAX_PANTOGRAPHS = 4  # contacts a block keeps in shared memory (oclwarp.model.MAX_PANTOGRAPHS)
TILE_ALIGNMENT = 16  # bytes: Warp aligns every shared tile (native tile.h, tile_alignment)


def _tile(nbytes: int) -> int:
    return -(-nbytes // TILE_ALIGNMENT) * TILE_ALIGNMENT


def shared_bytes(n_nodes: int, n_cables: int, n_droppers: int, real_bytes: int, block_dim: int) -> int:
    """Shared memory of one block: u, v per node and one vector per element (vec3 each), a
    weight per element, each pantograph's contact slots (an int and two scalars each), and
    Warp's own offset slot per thread."""
    m = n_cables + n_droppers
    tiles = (2 * _tile(3 * real_bytes * n_nodes) + _tile(3 * real_bytes * m) + _tile(real_bytes * m)
             + _tile(4 * MAX_PANTOGRAPHS * CONTACT_SLOTS) + _tile(2 * real_bytes * MAX_PANTOGRAPHS * CONTACT_SLOTS))
    return tiles + 4 * block_dim


def blocks_per_sm(need: int, block_dim: int, sm_shared: int) -> int:
    """Blocks of `block_dim` threads, each needing `need` bytes of shared memory (`shared_bytes`),
    that one SM of `sm_shared` bytes holds (CUDA keeps 1 kB a block), and no more than leave
    each thread 64 registers (1024 threads an SM): the kernel's launch bound, which caps the
    registers so that they do not halve the blocks that shared memory allows."""
    return max(1, min(sm_shared // (need + 1024), 1024 // block_dim))


@functools.lru_cache(maxsize=None)
def make(dtype, block_dim: int, blocks: int, n_nodes: int, n_cables: int, n_droppers: int):
    """block_dim threads a block, `blocks` blocks an SM (`blocks_per_sm`: the launch bound)."""
    p = pantograph.make(dtype)
    vec3, Wire, Numerics, Pantograph = p["vec3"], p["Wire"], p["Numerics"], p["Pantograph"]
    State, Scratch, Samples = p["State"], p["Scratch"], p["Samples"]
    cable_step, cable_weight = p["cable_step"], p["cable_weight"]
    dropper_tension, dropper_weight = p["dropper_tension"], p["dropper_weight"]
    flexibility, slot_force = p["flexibility"], p["slot_force"]
    bending_shear, bending_chord = p["bending_shear"], p["bending_chord"]
    contact_load, leapfrog, runaway = p["contact_load"], p["leapfrog"], p["runaway"]
    pantograph_state, pantograph_update, position, write_sample = (p["pantograph_state"], p["pantograph_update"],
                                                                   p["position"], p["write_sample"])
    slot_spans, span_penalty, slot_t = p["slot_spans"], p["span_penalty"], p["slot_t"]
    train_size = p["train_size"]
    N_NODES = n_nodes
    N_CABLES = n_cables
    N_ELEMENTS = n_cables + n_droppers
    SLOTS = CONTACT_SLOTS
    N_SLOTS = MAX_PANTOGRAPHS * CONTACT_SLOTS  # tile shapes: compile-time constants of this closure
    N_CONTACT = 2 * N_SLOTS

    @wp.kernel(module="unique", module_options=OPTIONS, launch_bounds=(block_dim, blocks), enable_backward=False)
    def advance_sample(n_steps: int, dt: dtype, w: Wire, num: Numerics, train: wp.array(dtype=Pantograph),
                       s: State, sc: Scratch, out: Samples):
        b, lane = wp.tid()
        if s.active[b] == 0:  # uniform over the block: no thread is left waiting at a barrier
            return
        nt = wp.block_dim()
        u = wp.tile_zeros(shape=N_NODES, dtype=vec3, storage="shared")
        v = wp.tile_zeros(shape=N_NODES, dtype=vec3, storage="shared")
        element = wp.tile_zeros(shape=N_ELEMENTS, dtype=vec3, storage="shared")  # a cable's ft, a dropper's pull
        weight = wp.tile_zeros(shape=N_ELEMENTS, dtype=dtype, storage="shared")  # their weight terms
        contact_element = wp.tile_zeros(shape=N_SLOTS, dtype=wp.int32, storage="shared")  # each pantograph's slots
        contact = wp.tile_zeros(shape=N_CONTACT, dtype=dtype, storage="shared")  # xi, force of each slot
        for i in range(lane, N_NODES, nt):
            shared_set(u, i, s.u[b, i])
            shared_set(v, i, s.v[b, i])
        for e in range(lane, N_ELEMENTS, nt):
            if e < N_CABLES:
                shared_set(weight, e, cable_weight(w.cable_w[e], w.cable_l0[b, e]))
            else:
                d = e - N_CABLES
                shared_set(weight, e, dropper_weight(w.dropper_w[d], w.dropper_l0[b, d]))
        P = train_size(train.shape[0], s)
        p = train[b * P]  # the leading pantograph, in registers
        cluster_barrier()
        for _ in range(n_steps):
            for e in range(lane, N_ELEMENTS, nt):
                if e < N_CABLES:
                    i = w.cable_nodes[e, 0]
                    j = w.cable_nodes[e, 1]
                    # the flexibility is evaluated, not kept (shared memory holds the state instead),
                    # and so not after the last correction either (cable_step's keep_flex)
                    le = w.cable_l0[b, e]
                    ea = w.cable_EA[e]
                    we = w.cable_w[e]
                    f0 = s.cable_force[b, e]
                    l = w.cable_chord[b, e] + (u[j] - u[i])
                    dv = v[j] - v[i]
                    sb = vec3()
                    if num.bending != 0:  # as ocl.bending_force, from the shared state
                        ep = w.cable_neighbours[e, 0]
                        en = w.cable_neighbours[e, 1]
                        ip = w.cable_nodes[ep, 0]
                        jn = w.cable_nodes[en, 1]
                        sb = bending_shear(w.cable_bending[e],
                                           bending_chord(w.cable_chord[b, ep], u[i] - u[ip], v[i] - v[ip], num.beta),
                                           l + num.beta * dv,
                                           bending_chord(w.cable_chord[b, en], u[jn] - u[j], v[jn] - v[j], num.beta))
                    f, c, fd = cable_step(f0, flexibility(f0, le, ea, we), l, dv, le, ea, we, num.beta,
                                          num.newton_iters, num.axial_damping, 0)
                    s.cable_force[b, e] = f
                    shared_set(element, e, f + fd - sb)
                else:
                    d = e - N_CABLES
                    i = w.dropper_nodes[d, 0]
                    j = w.dropper_nodes[d, 1]
                    shared_set(element, e, dropper_tension(w.dropper_chord[b, d] + (u[j] - u[i]), v[j] - v[i],
                                                           w.dropper_k[d], w.dropper_l0[b, d], num.beta,
                                                           num.bilateral))
            if lane == nt - 1:  # the contacts at u_n and the pantographs' steps under them (as train_step)
                n0 = s.step[b]
                for q in range(P):
                    r = b * P + q
                    pq = p
                    if q > 0:
                        pq = train[r]
                    x = position(pq, dt, n0)
                    y, yd, fs, sums = pantograph_state(r, s)
                    c0, c1 = slot_spans(r, w, b, x, sc)  # as train_contacts, the wire from shared memory
                    cxi0, cf0 = span_penalty(c0, x, u[c0.n0][2], u[c0.n1][2], y[2], pq.kc)
                    cxi1, cf1 = span_penalty(c1, x, u[c1.n0][2], u[c1.n1][2], y[2], pq.kc)
                    shared_set(contact_element, q * SLOTS, c0.element)
                    shared_set(contact, 2 * q * SLOTS, cxi0)
                    shared_set(contact, 2 * q * SLOTS + 1, cf0)
                    shared_set(contact_element, q * SLOTS + 1, c1.element)
                    shared_set(contact, 2 * q * SLOTS + 2, cxi1)
                    shared_set(contact, 2 * q * SLOTS + 3, cf1)
                    pantograph_update(r, pq, slot_t(cf0, cf1), dt, y, yd, fs, sums, s)
                s.step[b] = n0 + 1
            cluster_barrier()
            for i in range(lane, N_NODES, nt):
                if w.moving[i] != 0:
                    F = w.dead_load[i]
                    for q in range(w.incidence_start[i], w.incidence_start[i + 1]):
                        slot = w.incidence[q]
                        F = F + slot_force(slot, element[slot >> 1], weight[slot >> 1], N_CABLES)
                    cwi = w.cw_index[i]
                    if cwi >= 0:
                        for q in range(P * SLOTS):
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
        if lane == nt - 1:
            for q in range(P * SLOTS):
                sc.contact_element[b * P * SLOTS + q] = contact_element[q]
                sc.contact_xi[b * P * SLOTS + q] = contact[2 * q]
                sc.contact_force[b * P * SLOTS + q] = contact[2 * q + 1]
            slot = write_sample(b, n_steps, num, train, dt, s, sc, out)
            for q in range(w.support_nodes.shape[0]):
                out.uplift[b, slot, q] = u[w.support_nodes[q]][2]

    return dict(advance_sample=advance_sample)
