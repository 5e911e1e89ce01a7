"""One run in blocks that each step their own stretch of the line for several steps between the
blocks' barriers: the explicit step in windows of steps (temporal blocking).

The owned fused kernel (kernels/fused.py) waits at two cluster barriers a step, and its cluster
holds at most 16 SMs. In an explicit step a node's news travels at most `reach` hops (1; 2 with
bending, whose law reads the neighbouring cables), so a block that holds its stretch and
`depth` hops about it (`engine.window_shares`) can take depth / reach steps from the stretch's
state alone, its threads meeting at the block's own barrier, the state in shared memory: the
ring about the stretch goes wrong from its outer edge inwards, one reach a step, and has not
reached the stretch when the window closes. Then each block stores its own nodes (and its
cables' Newton warm starts) into the other of two state buffers, and the instance's blocks meet
at one barrier in global memory (`native.grid_barrier`; they need not be one cluster, so an
instance may have every SM); the next window loads the ring afresh from that buffer. No block
stores into the buffer a slower one still loads: that one is read again only after the next
barrier. Every node and cable has one block that stores it.

The pantograph is stepped in every block, in registers, from the block's own wire; the block
whose stretch holds the contact's first node as the window opens (the "lead") stores it. Its
copy is exact while every contact node it reads is within the hops the window leaves exact
(`node_hops`, depth - reach m at step m); a lead that reads one further (the head crossing more
elements in a window than the margin covers, an overlap's other wire out of reach) marks the
instance blown and `fault`, which the engine reports as a layout error. The others' copies may go
wrong, but a wrong contact force on a node beyond those hops cannot reach their stretch within
the window. The lead closes each sample from its registers (`close_sample`, `write_sample`'s
arithmetic), and the threads of the registration points' nodes write their uplift, so a launch
runs any number of samples with no barrier more.

On CUDA one launch runs every sample of a call. On the CPU the blocks of a launch run one after
another, so each window is a launch of its own (the host swapping the buffers).

Thread j of block k: element thread_element[k block_dim + j] (-1: none; the cables, then from a
whole warp on the droppers), its nodes' local indices element_local (i, j, and the bending
law's neighbours), its end forces at shared slots 2 j, 2 j + 1; node thread_node[...] (-1:
none) at local index j, its end forces at node_slots (node_count, in slot order: the sums of
`gathered_force`). The block's last thread carries the pantograph (one pantograph).
"""

import functools

import warp as wp

from . import pantograph
from .interface import CONTACT_SLOTS, OPTIONS
from .native import block_barrier, grid_barrier, shared_set

MAX_INCIDENCE = 4  # end forces on one node (node_slots' columns)
WARP = 32


@functools.lru_cache(maxsize=None)
def make(dtype, block_dim: int, parts: int):
    p = pantograph.make(dtype)
    vec3, vec2, Wire, Numerics, Pantograph = p["vec3"], p["vec2"], p["Wire"], p["Numerics"], p["Pantograph"]
    ContactSpan = p["ContactSpan"]
    State, Scratch, Samples = p["State"], p["Scratch"], p["Samples"]
    flex_t, slot_t = p["flex_t"], p["slot_t"]
    flexibility, cable_end_forces, dropper_end_forces = p["flexibility"], p["cable_end_forces"], p["dropper_end_forces"]
    bending_shear, bending_chord, owned_element = p["bending_shear"], p["bending_chord"], p["owned_element"]
    owned_node = p["owned_node"]
    contact_load, leapfrog, runaway = p["contact_load"], p["leapfrog"], p["runaway"]
    pantograph_state, pantograph_step, position = p["pantograph_state"], p["pantograph_step"], p["position"]
    lowest_wire, section_span, current_span = p["lowest_wire"], p["section_span"], p["current_span"]
    span_penalty = p["span_penalty"]
    slots_t = wp.types.vector(MAX_INCIDENCE, wp.int32)
    SLOTS = CONTACT_SLOTS
    N_FORCES = 2 * block_dim
    N_CONTACT = 2 * SLOTS
    zero = dtype(0.0)

    @wp.func
    def span_local(kb: int, element: int, n0: int, n1: int, local_of: wp.array2d(dtype=wp.int32),
                   node_hops: wp.array(dtype=wp.int32), block: int):
        """A contact span's two nodes in block kb: their local indices (0 where the span is none
        or a node is not in the block, so that the load stays in the block's tile) and the farther
        one's hops from the block's stretch (0: no span; a large number where a node is not in the
        block, which fails the lead's check)."""
        a = int(0)
        c = int(0)
        h = int(0)
        if element >= 0:
            a = local_of[kb, n0]
            c = local_of[kb, n1]
            if a < 0 or c < 0:
                h = int(1 << 20)
                a = wp.max(a, 0)
                c = wp.max(c, 0)
            else:
                h = wp.max(node_hops[kb * block + a], node_hops[kb * block + c])
        return a, c, h

    @wp.func
    def head_spans(w: Wire, b: int, x: dtype, sec: int, span: vec2, c0: ContactSpan, c1: ContactSpan):
        """The pantograph's section (and the head positions it holds for) and its two slots at x,
        from the last ones (`slot_spans`' arithmetic, kept in registers): the lowest section's
        contact wire and the next one's."""
        if not (span[0] <= x and x < span[1]):
            sec = lowest_wire(w, x, sec)
            span = section_span(w, sec)
        return sec, span, current_span(c0, w, b, x, sec), current_span(c1, w, b, x, sec + 1)

    @wp.func
    def sample_slot(n0: int, n_win: int, n_steps: int, chunk: int):
        """The output slot of the sample that ends after the window from step n0 (`write_sample`'s)."""
        return ((n0 + n_win) / n_steps - 1) % chunk

    @wp.func
    def n0_of(b: int, odd: int, s: State, o: State):
        """The step count at the window's start, from the buffer the window read."""
        n0 = s.step[b]
        if odd != 0:
            n0 = o.step[b]
        return n0

    @wp.func
    def close_sample(b: int, n_steps: int, step: int, fs: dtype, sums: slot_t, y: vec3, sec: int, pp: Pantograph,
                     dt: dtype, num: Numerics, s: State, out: Samples):
        """`write_sample` of the one pantograph from the lead's registers (force sums fs, sums at
        `step`, the sample's last); returns the sums for the next sample (zero). The instance's
        blown flag by an atomic, which any block may have set: the divergence check takes it out
        of the batch at its next launch, the first divergence's step kept."""
        slot = sample_slot(step, 0, n_steps, out.chunk)
        fm = fs / dtype(n_steps)
        for j in range(SLOTS):
            out.slot_force[b * SLOTS + j, slot] = sums[j] / dtype(n_steps)
        out.slot_wire[b, slot] = sec
        out.force[b, slot] = fm
        out.x[b, slot] = position(pp, dt, step)
        out.head[b, slot] = y[2]
        out.frame[b, slot] = y[0]
        bad = wp.atomic_add(s.blown, b, 0) != 0
        if not (wp.abs(fm) < num.max_force) or not (wp.abs(y[2]) < dtype(1.0)):
            bad = True
        if bad and s.diverged_at[b] < 0:
            s.diverged_at[b] = step
            s.active[b] = 0
        return zero, slot_t()

    @wp.func
    def store_pantograph(b: int, y: vec3, yd: vec3, fs: dtype, sums: slot_t, step: int, o: State):
        """The pantograph of instance b (one) and the instance's step count, into o."""
        for q in range(3):
            o.y[b, q] = y[q]
            o.yd[b, q] = yd[q]
        o.force_sum[b] = fs
        o.slot_force_sum[b * SLOTS] = sums[0]
        o.slot_force_sum[b * SLOTS + 1] = sums[1]
        o.step[b] = step

    @wp.kernel(module="unique", module_options=OPTIONS, launch_bounds=block_dim, enable_backward=False)
    def advance_windows(n_steps: int, dt: dtype, windows: int, w_first: int, w_count: int, depth: int,
                        reach: int, w: Wire, num: Numerics, train: wp.array(dtype=Pantograph), s: State, o: State,
                        sc: Scratch, out: Samples, counter: wp.array(dtype=wp.int32),
                        block_span: wp.array(dtype=ContactSpan), block_wire: wp.array(dtype=wp.int32),
                        block_range: wp.array(dtype=vec2), thread_element: wp.array(dtype=wp.int32),
                        element_local: wp.array2d(dtype=wp.int32), element_primary: wp.array(dtype=wp.int32),
                        thread_node: wp.array(dtype=wp.int32), node_slots: wp.array2d(dtype=wp.int32),
                        node_count: wp.array(dtype=wp.int32), node_store: wp.array(dtype=wp.int32),
                        node_hops: wp.array(dtype=wp.int32), node_support: wp.array(dtype=wp.int32),
                        local_of: wp.array2d(dtype=wp.int32),
                        owner: wp.array(dtype=wp.int32), fault: wp.array(dtype=wp.int32)):
        # windows: a sample's windows; this launch runs windows w_first .. w_first + w_count - 1 of
        # the run's count from its start (those of several samples: window k of a sample is wi %
        # windows), the first from s to o, the next from o to s, and so on. block_span, block_wire,
        # block_range: each block's own contact spans (2 a block), the head's section and its span
        # (`head_spans`' hints, which depend on the head's position only)
        block, lane = wp.tid()
        b = block / parts
        kb = block % parts
        g = kb * wp.block_dim() + lane
        if s.active[b] == 0:  # uniform over the instance: no thread is left waiting at a barrier
            return
        U = wp.tile_zeros(shape=block_dim, dtype=vec3, storage="shared")  # the block's nodes' state
        V = wp.tile_zeros(shape=block_dim, dtype=vec3, storage="shared")
        force = wp.tile_zeros(shape=N_FORCES, dtype=vec3, storage="shared")  # the end forces
        contact_element = wp.tile_zeros(shape=SLOTS, dtype=wp.int32, storage="shared")
        contact = wp.tile_zeros(shape=N_CONTACT, dtype=dtype, storage="shared")  # xi, force of each slot
        mc = w.cable_nodes.shape[0]
        # this thread's element, loaded once (as the owned fused kernel's)
        e = thread_element[g]
        li = element_local[g, 0]
        lj = element_local[g, 1]
        lip = element_local[g, 2]
        ljn = element_local[g, 3]
        kind, le, ea, we, kd, chord, chord_p, chord_n, bend = owned_element(b, e, w, num)
        f = vec3()
        c = flex_t()
        # this thread's node
        n = thread_node[g]
        store = node_store[g]
        support = node_support[g]  # the registration point whose uplift this thread writes (-1: none)
        nq = node_count[g]
        own, m_inv, load, cwi = owned_node(b, n, w)
        slots = slots_t()
        if own == 1:
            for q in range(wp.static(MAX_INCIDENCE)):
                slots[q] = node_slots[g, q]
        un = vec3()
        vn = vec3()
        pan = lane == wp.block_dim() - 1
        pp = train[b]
        for wi in range(w_first, w_first + w_count):
            k_win = wi % windows
            n_win = (n_steps * (k_win + 1)) / windows - (n_steps * k_win) / windows
            closes = k_win == windows - 1  # the sample ends with this window
            odd = (wi - w_first) % 2  # this window reads o (and writes s)
            if n >= 0:
                if odd == 0:
                    un = s.u[b, n]
                    vn = s.v[b, n]
                else:
                    un = o.u[b, n]
                    vn = o.v[b, n]
                shared_set(U, lane, un)
                shared_set(V, lane, vn)
            if kind == 1:
                if odd == 0:
                    f = s.cable_force[b, e]
                else:
                    f = o.cable_force[b, e]
                c = flexibility(f, le, ea, we)
            y = vec3()
            yd = vec3()
            fs = zero
            sums = slot_t()
            sec = int(-1)
            span = vec2()
            c0 = ContactSpan()
            c1 = ContactSpan()
            xi0 = zero
            f0 = zero
            xi1 = zero
            f1 = zero
            lead = int(-1)  # the block that stores the pantograph (the pantograph's thread's)
            exact = int(1)
            n0 = n0_of(b, odd, s, o)
            if pan:
                if odd == 0:
                    y, yd, fs, sums = pantograph_state(b, s)
                else:
                    y, yd, fs, sums = pantograph_state(b, o)
                sec = block_wire[block]
                span = block_range[block]
                sec, span, c0, c1 = head_spans(w, b, position(pp, dt, n0), sec, span, block_span[block * SLOTS],
                                               block_span[block * SLOTS + 1])
                lead = int(0)
                if c0.element >= 0:
                    lead = owner[c0.n0]
            block_barrier()
            for m in range(n_win):
                if kind == 1:
                    ui = U[li]
                    uj = U[lj]
                    vi = V[li]
                    vj = V[lj]
                    l = chord + (uj - ui)
                    dv = vj - vi
                    sb = vec3()
                    if num.bending != 0:
                        sb = bending_shear(bend, bending_chord(chord_p, ui - U[lip], vi - V[lip], num.beta),
                                           l + num.beta * dv,
                                           bending_chord(chord_n, U[ljn] - uj, V[ljn] - vj, num.beta))
                    f, c, fi, fj = cable_end_forces(f, c, l, dv, sb, le, ea, we, num.beta, num.newton_iters,
                                                    num.axial_damping, 0)
                    shared_set(force, 2 * lane, fi)
                    shared_set(force, 2 * lane + 1, fj)
                elif kind == 2:
                    ui = U[li]
                    vi = V[li]
                    fi, fj = dropper_end_forces(chord + (U[lj] - ui), V[lj] - vi, kd, le, we, num.beta, num.bilateral)
                    shared_set(force, 2 * lane, fi)
                    shared_set(force, 2 * lane + 1, fj)
                if pan:  # the contacts at u_n and the pantograph's step under them (`train_step`)
                    x = position(pp, dt, n0 + m)
                    sec, span, c0, c1 = head_spans(w, b, x, sec, span, c0, c1)
                    a0, b0, h0 = span_local(kb, c0.element, c0.n0, c0.n1, local_of, node_hops, wp.block_dim())
                    a1, b1, h1 = span_local(kb, c1.element, c1.n0, c1.n1, local_of, node_hops, wp.block_dim())
                    if wp.max(h0, h1) > depth - reach * m:  # beyond the hops still exact at this step
                        exact = 0
                    xi0, f0 = span_penalty(c0, x, U[a0][2], U[b0][2], y[2], pp.kc)
                    xi1, f1 = span_penalty(c1, x, U[a1][2], U[b1][2], y[2], pp.kc)
                    shared_set(contact_element, 0, c0.element)
                    shared_set(contact, 0, xi0)
                    shared_set(contact, 1, f0)
                    shared_set(contact_element, 1, c1.element)
                    shared_set(contact, 2, xi1)
                    shared_set(contact, 3, f1)
                    fc = (zero + f0) + f1  # as pantograph_update, slot by slot
                    sums = slot_t(sums[0] + f0, sums[1] + f1)
                    y, yd = pantograph_step(pp, fc, dt, y, yd)
                    fs = fs + fc
                block_barrier()
                if own == 1:
                    F = load
                    for q in range(wp.static(MAX_INCIDENCE)):
                        F = wp.where(q < nq, F + force[wp.max(slots[q], 0)], F)
                    Fc = vec3()  # as contact_loads: the slots' loads summed, then added
                    if cwi >= 0:
                        for q in range(wp.static(SLOTS)):
                            Fc = Fc + contact_load(cwi, contact_element[q], contact[2 * q], contact[2 * q + 1])
                    un, vn = leapfrog(F + Fc, un, vn, m_inv, num.alpha, dt)
                    shared_set(U, lane, un)
                    shared_set(V, lane, vn)
                    if store != 0 and runaway(un, num):
                        s.blown[b] = 1
                if kind == 1:  # the next step's flexibility (cable_step with keep_flex)
                    c = flexibility(f, le, ea, we)
                block_barrier()
            if pan and lead == kb and closes:  # the sample, from the lead's registers (`write_sample`)
                fs, sums = close_sample(b, n_steps, n0 + n_win, fs, sums, y, sec, pp, dt, num, s, out)
            if store != 0 and support >= 0 and closes:
                out.uplift[b, sample_slot(n0, n_win, n_steps, out.chunk), support] = un[2]
            if store != 0:
                if odd == 0:
                    o.u[b, n] = un
                    o.v[b, n] = vn
                else:
                    s.u[b, n] = un
                    s.v[b, n] = vn
            if kind == 1 and element_primary[g] != 0:
                if odd == 0:
                    o.cable_force[b, e] = f
                else:
                    s.cable_force[b, e] = f
            if pan:
                block_wire[block] = sec
                block_range[block] = span
                block_span[block * SLOTS] = c0
                block_span[block * SLOTS + 1] = c1
                if lead == kb:
                    if odd == 0:
                        store_pantograph(b, y, yd, fs, sums, n0 + n_win, o)
                    else:
                        store_pantograph(b, y, yd, fs, sums, n0 + n_win, s)
                    sc.contact_wire[b] = sec
                    sc.section_span[b] = span
                    sc.contact_span[b * SLOTS] = c0
                    sc.contact_span[b * SLOTS + 1] = c1
                    if n_win > 0:
                        sc.contact_element[b * SLOTS] = c0.element
                        sc.contact_xi[b * SLOTS] = xi0
                        sc.contact_force[b * SLOTS] = f0
                        sc.contact_element[b * SLOTS + 1] = c1.element
                        sc.contact_xi[b * SLOTS + 1] = xi1
                        sc.contact_force[b * SLOTS + 1] = f1
                    if exact == 0:
                        s.blown[b] = 1
                        fault[b] = 1
            # stored: the next window may load (and no block stores into what a slower one still
            # loads: that is the buffer it reads next, after this barrier)
            grid_barrier(counter, b, parts)

    @wp.kernel(module="unique", module_options=OPTIONS, enable_backward=False)
    def copy_state(s: State, o: State):
        # dim (B, max(nodes, cables)): o's stepped state (one pantograph) into s, in one launch
        b, i = wp.tid()
        if i < s.u.shape[1]:
            s.u[b, i] = o.u[b, i]
            s.v[b, i] = o.v[b, i]
        if i < s.cable_force.shape[1]:
            s.cable_force[b, i] = o.cable_force[b, i]
        if i < 3:
            s.y[b, i] = o.y[b, i]
            s.yd[b, i] = o.yd[b, i]
        if i < SLOTS:
            s.slot_force_sum[b * SLOTS + i] = o.slot_force_sum[b * SLOTS + i]
        if i == 0:
            s.step[b] = o.step[b]
            s.force_sum[b] = o.force_sum[b]

    return dict(advance_windows=advance_windows, copy_state=copy_state)
