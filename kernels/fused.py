"""One output sample of every instance in one launch: the persistent form of the explicit step.

A single run is bound by latency, not by work: three launches a step cost more than the step's
arithmetic. Here `parts` thread blocks own one instance and loop over the sample's steps; their
threads take the elements, then the nodes, with a barrier between the phases: the block's own
when parts = 1, else the cluster's (CUDA thread-block clusters, sm_90 and later: the blocks of
a cluster are resident together, so they may wait on each other; measured, a spin barrier on
counters in global memory was slower, docs/performance.md). The arithmetic is the same
`cable_end_forces`, `dropper_end_forces`, `leapfrog`, `train_contacts`, `pantograph_update` and
`write_sample` that the three-launch step uses; the instance's pantographs (one to four) are
stepped by its last thread (`train_step`).

`owned`: every thread has at most one element and one node (parts x block_dim covers both,
`owned_threads`: the droppers' threads start a warp of their own),
so it loads their topology and constants once, keeps the element's Newton warm start and its
node's state in registers, and per step only reads its neighbours' displacements and the end
forces. Otherwise the threads stride over elements and nodes, reading all of it every step.

On the CPU one run can take several cores: `threaded`, the instance cut along the line among
host threads (each a stretch, both wires and their droppers: engine.thread_shares) that meet at
a spin barrier (a batch of several instances is shared out whole instances a thread instead,
with no barrier: engine.FusedKernel).

Order within a step (the same as the three-launch step): phase A evaluates the elements from
u_n and, on the instance's last thread, the contact at u_n and the pantograph's step under it;
phase B updates the nodes with that contact force. Launch with `wp.launch_tiled(dim=[B parts],
block_dim=...)`; on the CPU a block of one thread does all of it in order.
"""

import functools

import warp as wp

from . import pantograph
from .interface import OPTIONS
from .native import cluster_arrive, cluster_barrier, cluster_wait, thread_barrier

MAX_INCIDENCE = 4  # end forces on one node that an owning thread keeps in registers
WARP = 32


def dropper_thread(n_cables: int) -> int:
    """The owned kernel's thread of the first dropper: the cables' threads rounded up to whole
    warps, so that no warp runs both a cable's path and a dropper's one after the other (the
    warp that did was the step's slowest, by an H200's clocks: docs/performance.md). The kernel
    finds the same thread from its wire's cable count."""
    return WARP * -(-n_cables // WARP)


def owned_threads(n_cables: int, n_droppers: int, n_nodes: int) -> int:
    """Threads an instance needs for the owned kernel: one for every element (the droppers from
    `dropper_thread` on) and every node."""
    return max(dropper_thread(n_cables) + n_droppers, n_nodes)


def cpu_sums(block_dim: int, parts: int, owned: bool, threaded: bool) -> bool:
    """Whether the kernel of this layout is the CPU's (one thread an instance, or `threaded`),
    which adds the end forces to Scratch.node_force as it goes and evaluates the bending law in
    passes of its own, into Scratch.bending_chord and bending_shear (see `make`)."""
    return threaded or (parts * block_dim == 1 and not owned)


@functools.lru_cache(maxsize=None)
def make(dtype, block_dim: int, parts: int = 1, owned: bool = False, cached: bool = False, threaded: bool = False):
    """block_dim: the launch's threads per block, a bound the CUDA compiler fits registers to
    (the kernel is large; unbounded, 1024 threads would ask for more registers than an SM has).
    parts: blocks per instance, one cluster. owned: see the module's docstring. cached: the
    strided threads carry each cable's flexibility in State.cable_flex (owning threads keep
    theirs in registers). threaded: on the CPU, `parts` host threads share one instance, each
    launched alone on its `part` (block_dim 1): the elements and then the nodes of its stretch of
    the line, as runs of consecutive indices (Scratch.element_run, node_run: `engine.thread_shares`;
    one thread, one run of each), a spin barrier between the phases and after the sample's
    closing (`native.thread_barrier`), so that each thread may launch the next sample at once.
    Cut along the line, a node's end forces come from its own thread's elements but at the cuts,
    and a thread updates the nodes its elements touched (a cut by the numbering, which goes wire
    by wire, would leave the contact wire's dropper nodes taking their droppers' forces from the
    other core at every step).

    On the CPU each element adds its end forces to its nodes' Scratch.node_force as it goes,
    and each node takes its sum and leaves its dead load for the next step: no gather through
    the incidence (30 % of a one-thread step was the node update). The slots are in element
    order at every node (engine._incidence), so the sums are those of the gather, bit for bit.
    Threaded, a node on which the elements of two threads act (Scratch.shared_node: the nodes
    at the cuts, `engine.thread_shares`) has its end forces kept in their slots and gathered
    instead, in the same order; each thread takes its runs in index order, so every node's sum
    is in element order and every result is the one thread's.

    On the CPU the bending law's inputs, every cable's chord with beta times its end-velocity
    difference, are evaluated in a pass of their own before the elements (`cpu_sums`;
    Scratch.bending_chord), each once, where the other layouts evaluate three a cable, and from
    them each cable's shear in a second pass (Scratch.bending_shear), which the element loop
    reads: the cable law's loop, whose values fill the CPU's registers, keeps none of the bending
    law's; run by run, a neighbour outside the run evaluated where it is read (no barrier). A
    pass that carried the neighbours' chords from one cable to the next kept more values live
    than the CPU's registers hold: a step 1.3 times the cables' alone, against 1.1 times with the
    pass (docs/performance.md). The CPU's node loop adds the heads' contact loads only to the
    contact-wire nodes between the elements under them (`contact_range`), where the other layouts
    take every node's slots through selects: the other nodes' sums are the same, bit for bit."""
    p = pantograph.make(dtype)
    vec3, Wire, Numerics, Pantograph = p["vec3"], p["Wire"], p["Numerics"], p["Pantograph"]
    State, Scratch, Samples = p["State"], p["Scratch"], p["Samples"]
    slots_t = wp.types.vector(MAX_INCIDENCE, wp.int32)
    flex_t = p["flex_t"]
    zero = dtype(0.0)
    element_force, store_end_forces, gathered_force = p["element_force"], p["store_end_forces"], p["gathered_force"]
    node_update, node_advance, contact_range = p["node_update"], p["node_advance"], p["contact_range"]
    cpu = cpu_sums(block_dim, parts, owned, threaded)
    cable_end_forces, dropper_end_forces, flexibility = p["cable_end_forces"], p["dropper_end_forces"], p["flexibility"]
    owned_element, owned_node = p["owned_element"], p["owned_node"]
    bending_shear, bending_chord, cable_update = p["bending_shear"], p["bending_chord"], p["cable_update"]
    contact_loads, leapfrog, train_size, train_step = p["contact_loads"], p["leapfrog"], p["train_size"], p["train_step"]
    runaway = p["runaway"]
    write_sample, write_uplift = p["write_sample"], p["write_uplift"]

    @wp.func
    def damped_chord(b: int, e: int, w: Wire, num: Numerics, s: State):
        """Cable e of instance b: its chord with beta times its end-velocity difference
        (`bending_chord`), what the bending law of its neighbours reads."""
        i = w.cable_nodes[e, 0]
        j = w.cable_nodes[e, 1]
        return bending_chord(w.cable_chord[b, e], s.u[b, j] - s.u[b, i], s.v[b, j] - s.v[b, i], num.beta)

    @wp.func
    def store_bending_chords(b: int, lo: int, hi: int, w: Wire, num: Numerics, s: State, sc: Scratch):
        """`damped_chord` of cables lo .. hi-1 of instance b, into Scratch.bending_chord."""
        for e in range(lo, hi):
            sc.bending_chord[b, e] = damped_chord(b, e, w, num, s)

    @wp.func
    def add_end_force(b: int, slot: int, i: int, f: vec3, sc: Scratch):
        """A CPU layout's end force f of slot `slot` on node i: added to the node's running sum
        where one thread's elements alone act on it, else kept in its slot for the node's gather
        (Scratch.shared_node)."""
        if sc.shared_node[i] != 0:
            sc.end_force[b, slot] = f
        else:
            sc.node_force[b, i] = sc.node_force[b, i] + f

    @wp.func
    def neighbour_chord(b: int, e: int, lo: int, hi: int, w: Wire, num: Numerics, s: State, sc: Scratch):
        """Cable e's `damped_chord`: stored where e is in lo .. hi-1 (`store_bending_chords`),
        else evaluated here."""
        if e >= lo and e < hi:
            return sc.bending_chord[b, e]
        return damped_chord(b, e, w, num, s)

    @wp.func
    def store_bending_shears(b: int, lo: int, hi: int, w: Wire, num: Numerics, s: State, sc: Scratch):
        """`bending_shear` of cables lo .. hi-1 of instance b, into Scratch.bending_shear, from their
        chords in Scratch.bending_chord (`store_bending_chords`) and their neighbours'."""
        for e in range(lo, hi):
            sc.bending_shear[b, e] = bending_shear(w.cable_bending[e],
                                                   neighbour_chord(b, w.cable_neighbours[e, 0], lo, hi, w, num, s, sc),
                                                   sc.bending_chord[b, e],
                                                   neighbour_chord(b, w.cable_neighbours[e, 1], lo, hi, w, num, s, sc))

    @wp.func
    def cable_force(b: int, e: int, w: Wire, num: Numerics, s: State, sc: Scratch, cached: int):
        """`element_force` of cable e, its bending shear from Scratch.bending_shear
        (`store_bending_shears`): the same arithmetic bit for bit."""
        i = w.cable_nodes[e, 0]
        j = w.cable_nodes[e, 1]
        l = w.cable_chord[b, e] + (s.u[b, j] - s.u[b, i])
        dv = s.v[b, j] - s.v[b, i]
        sb = vec3()
        if num.bending != 0:
            sb = sc.bending_shear[b, e]
        fi, fj = cable_update(b, e, l, dv, sb, w, num, s, s, cached)
        return i, j, fi, fj

    @wp.kernel(module="unique", module_options=OPTIONS, launch_bounds=block_dim, enable_backward=False,
               cluster_dim=parts)
    def advance_sample(n_steps: int, dt: dtype, parts: int, first: int, part: int, yield_fn: wp.uint64, w: Wire,
                       num: Numerics, train: wp.array(dtype=Pantograph), s: State, sc: Scratch, out: Samples):
        # parts: thread blocks per instance, one cluster (threaded: host threads); first: this
        # launch's first instance; part: the host thread's (threaded); the state s advances in place
        block, lane = wp.tid()
        b = first + block / parts
        t = (block % parts) * wp.block_dim() + lane
        if wp.static(threaded):
            t = part
        if s.active[b] == 0:  # uniform over the instance: no thread is left waiting at a barrier
            return
        nt = parts * wp.block_dim()  # threads of the instance
        mc = w.cable_nodes.shape[0]
        n_elem = mc + w.dropper_nodes.shape[0]
        n_nodes = w.moving.shape[0]
        P = train_size(train.shape[0], s)
        p = train[b * P]  # the leading pantograph, in registers
        if wp.static(owned):
            # this thread's element and node t, loaded once: cable t, or dropper t - d0 (element
            # mc + t - d0), the droppers' threads from a whole warp on (`dropper_thread`'s d0)
            d0 = (mc + wp.static(WARP - 1)) / wp.static(WARP) * wp.static(WARP)
            e = int(-1)  # the element, its end forces' slots 2 e and 2 e + 1
            if t < mc:
                e = t
            elif t >= d0 and t - d0 < n_elem - mc:
                e = mc + t - d0
            kind, le, ea, we, kd, chord, chord_p, chord_n, bend = owned_element(b, e, w, num)
            i = int(0)
            j = int(0)
            ip = int(0)  # the bending law's neighbour nodes
            jn = int(0)
            f = vec3()
            c = flex_t()
            if kind == 1:
                i = w.cable_nodes[e, 0]
                j = w.cable_nodes[e, 1]
                f = s.cable_force[b, e]
                c = flexibility(f, le, ea, we)
                if num.bending != 0:
                    ip = w.cable_nodes[w.cable_neighbours[e, 0], 0]
                    jn = w.cable_nodes[w.cable_neighbours[e, 1], 1]
            elif kind == 2:
                i = w.dropper_nodes[e - mc, 0]
                j = w.dropper_nodes[e - mc, 1]
            nq = int(0)
            slots = slots_t()
            un = vec3()
            vn = vec3()
            own, m_inv, load, cwi = owned_node(b, wp.where(t < n_nodes, t, -1), w)
            if own == 1:
                q0 = w.incidence_start[t]
                nq = w.incidence_start[t + 1] - q0
                for q in range(nq):
                    slots[q] = w.incidence[q0 + q]
                un = s.u[b, t]
                vn = s.v[b, t]
        for _ in range(n_steps):
            if wp.static(owned):
                if kind == 1:
                    l = chord + (s.u[b, j] - s.u[b, i])
                    dv = s.v[b, j] - s.v[b, i]
                    sb = vec3()
                    if num.bending != 0:
                        sb = bending_shear(bend,
                                           bending_chord(chord_p, s.u[b, i] - s.u[b, ip], s.v[b, i] - s.v[b, ip], num.beta),
                                           l + num.beta * dv,
                                           bending_chord(chord_n, s.u[b, jn] - s.u[b, j], s.v[b, jn] - s.v[b, j], num.beta))
                    # the flexibility at the new force, the next step's, after the barrier's arrival
                    f, c, fi, fj = cable_end_forces(f, c, l, dv, sb, le, ea, we, num.beta, num.newton_iters,
                                                    num.axial_damping, 0)
                    sc.end_force[b, 2 * e] = fi
                    sc.end_force[b, 2 * e + 1] = fj
                elif kind == 2:
                    fi, fj = dropper_end_forces(chord + (s.u[b, j] - s.u[b, i]), s.v[b, j] - s.v[b, i], kd, le, we,
                                                num.beta, num.bilateral)
                    sc.end_force[b, 2 * e] = fi
                    sc.end_force[b, 2 * e + 1] = fj
            elif wp.static(cpu):
                # this thread's runs of elements, each with its cables' chords for the bending law
                # first; a neighbour outside the run is evaluated where it is read (no barrier)
                for k in range(sc.element_run_start[t], sc.element_run_start[t + 1]):
                    e0 = sc.element_run[k, 0]
                    e1 = sc.element_run[k, 1]
                    c0 = wp.min(e0, mc)
                    c1 = wp.min(e1, mc)
                    if num.bending != 0:
                        store_bending_chords(b, c0, c1, w, num, s, sc)
                        store_bending_shears(b, c0, c1, w, num, s, sc)
                    for e in range(e0, e1):
                        i = int(0)
                        j = int(0)
                        fi = vec3()
                        fj = vec3()
                        if e < mc:
                            i, j, fi, fj = cable_force(b, e, w, num, s, sc, wp.static(int(cached)))
                        else:
                            i, j, fi, fj = element_force(b, e, w, num, s, s, wp.static(int(cached)))
                        add_end_force(b, 2 * e, i, fi, sc)
                        add_end_force(b, 2 * e + 1, j, fj, sc)
            else:
                for e in range(t, n_elem, nt):
                    store_end_forces(b, e, w, num, s, s, sc, wp.static(int(cached)))
            if t == nt - 1:  # the last thread has the fewest elements: it carries the pantographs
                train_step(b, p, train, w, s.u, dt, s, s, sc)
            if wp.static(threaded):
                thread_barrier(sc.barrier, b, nt, yield_fn)
            elif wp.static(owned):
                # the next step's flexibility (cable_step with keep_flex, the same arithmetic) between
                # the barrier's halves: off the step's chain while the other blocks arrive
                cluster_arrive()
                if kind == 1:
                    c = flexibility(f, le, ea, we)
                cluster_wait()
            else:
                cluster_barrier()
            if wp.static(owned):
                if own == 1:
                    F = load
                    for q in range(wp.static(MAX_INCIDENCE)):  # unrolled, every load unconditional (a
                        # slot past nq names slot 0): they go out together, not one round trip each
                        F = wp.where(q < nq, F + sc.end_force[b, slots[q]], F)
                    F = F + contact_loads(cwi, b, P, sc)
                    un, vn = leapfrog(F, un, vn, m_inv, num.alpha, dt)
                    s.u[b, t] = un
                    s.v[b, t] = vn
                    if runaway(un, num):
                        s.blown[b] = 1
            elif wp.static(cpu):
                # the heads load a few contact-wire nodes: the others skip the slots' selects (5.9 %
                # of a one-thread run's kernel instructions)
                c_lo, c_hi = contact_range(b, P, sc)
                for k in range(sc.node_run_start[t], sc.node_run_start[t + 1]):
                    for i in range(sc.node_run[k, 0], sc.node_run[k, 1]):
                        F = sc.node_force[b, i]
                        if sc.shared_node[i] != 0:
                            F = gathered_force(b, i, w, sc)
                        sc.node_force[b, i] = w.dead_load[i]
                        if w.moving[i] != 0:
                            cwi = w.cw_index[i]
                            if cwi >= c_lo and cwi <= c_hi:
                                F = F + contact_loads(cwi, b, P, sc)
                            node_advance(b, i, F, w, num, dt, s, s)
            else:
                for i in range(t, n_nodes, nt):
                    node_update(b, i, P, gathered_force(b, i, w, sc), w, num, dt, s, s, sc)
            if wp.static(threaded):
                thread_barrier(sc.barrier, b, nt, yield_fn)
            else:
                cluster_barrier()
        if wp.static(owned):
            if kind == 1:
                s.cable_force[b, t] = f
        if t == 0:
            write_uplift(b, write_sample(b, n_steps, num, train, dt, s, sc, out), w, s.u, out)
        if wp.static(threaded):  # the sample closed before any thread starts the next one's launch
            thread_barrier(sc.barrier, b, nt, yield_fn)

    return dict(advance_sample=advance_sample)
