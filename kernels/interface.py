"""The kernels' interface: Warp structs shared by every kernel of one precision.

Grouping the arrays keeps launches short and makes a swapped pair of same-typed arguments a
name error rather than a silent wrong run. Arrays carry the instance index b first where they
differ between instances; the topology arrays are shared by the batch. An instance's train has
P pantographs (the same P for the whole batch): the pantograph arrays have B P rows, row
b P + q the q-th pantograph (leading first) of instance b.
"""

import functools

import warp as wp

CONTACT_SLOTS = 2  # contact wires a pantograph may touch at once: two sections' over an overlap

# module options of every kernel: one set, so that the CPU paths stay equal bit for bit
# (-O3: measured 10 % faster than the CPU's default -O2 on the fused kernel). fast_math: CUDA's
# float32 division, square root and logarithm by the hardware's approximations (float64 and the
# CPU, which ignores it, unchanged): the float32 batch kernels are bound by that arithmetic, 1.13
# and 1.20 times faster at 0.5 m and 0.22 m; statistics within 5e-5 of float64 (docs/model.md)
OPTIONS = {"optimization_level": 3, "fast_math": True}


@functools.lru_cache(maxsize=None)
def make(dtype):
    vec3 = wp.types.vector(3, dtype)
    flex_t = wp.types.vector(9, dtype)  # a cable's l(f) and stiffness K = F^-1 (six entries) at its end force f
    vec2 = wp.types.vector(2, dtype)

    @wp.struct
    class ContactSpan:
        """Where one contact slot's head meets its wire, and over which head positions that
        holds (kernels/pantograph.py, `slot_span`): element `element` of contact wire `wire` (an
        index into cw_x; -1: the wire does not span the head) for x0 < x < x1, with its nodes'
        ids and reference heights, so that a step in the same element loads only the two
        nodes' displacements."""

        wire: wp.int32
        element: wp.int32
        x0: dtype  # m: cw_x of the element's first node where element >= 0
        x1: dtype
        n0: wp.int32  # node ids of the element's ends
        n1: wp.int32
        z0: dtype  # m: their cw_zeta in this instance
        z1: dtype

    @wp.struct
    class Wire:
        """The line: topology and constants (shared), reference configuration (per instance)."""

        cable_nodes: wp.array2d(dtype=wp.int32)  # (mc, 2) nodes I, J
        cable_EA: wp.array(dtype=dtype)  # (mc,) N
        cable_w: wp.array(dtype=dtype)  # (mc,) weight per length, N/m
        cable_l0: wp.array2d(dtype=dtype)  # (B, mc) unstrained lengths, m
        cable_chord: wp.array2d(dtype=vec3)  # (B, mc) x_J - x_I of the TCUD configuration
        cable_neighbours: wp.array2d(dtype=wp.int32)  # (mc, 2) previous, next element of its wire (itself: none)
        cable_bending: wp.array(dtype=vec3)  # (mc,) its row (a_p, a_e, a_n) of the bending law, N/m
        dropper_nodes: wp.array2d(dtype=wp.int32)  # (md, 2) contact wire I, messenger J
        dropper_k: wp.array(dtype=dtype)  # (md,) N/m
        dropper_w: wp.array(dtype=dtype)  # (md,) N/m
        dropper_l0: wp.array2d(dtype=dtype)  # (B, md)
        dropper_chord: wp.array2d(dtype=vec3)  # (B, md)
        incidence_start: wp.array(dtype=wp.int32)  # (n + 1,) CSR into incidence
        incidence: wp.array(dtype=wp.int32)  # end-force slots acting on each node (2e: I, 2e+1: J)
        moving: wp.array(dtype=wp.int32)  # (n,) 1 where a coordinate of the node is free
        cw_index: wp.array(dtype=wp.int32)  # (n,) position along the contact wire, -1 elsewhere
        inv_mass: wp.array2d(dtype=vec3)  # (B, n) per coordinate, 0 where a support holds it
        dead_load: wp.array(dtype=vec3)  # (n,) clamp weight and balance-weight pull, N
        cw_x: wp.array(dtype=dtype)  # (nc,) reference x of the contact-wire nodes, wire after wire
        cw_nodes: wp.array(dtype=wp.int32)  # (nc,) their node ids
        cw_start: wp.array(dtype=wp.int32)  # (W + 1,) where each tension section's contact wire starts in cw_x
        cw_zeta: wp.array2d(dtype=dtype)  # (B, nc) reference height minus the design height H
        support_nodes: wp.array(dtype=wp.int32)  # (ns,) registration points

    @wp.struct
    class Numerics:
        """Damping, Newton corrections and the divergence limits."""

        alpha: dtype  # mass-proportional damping, 1/s
        beta: dtype  # stiffness-proportional damping, s
        newton_iters: int  # cable end-force corrections a step
        axial_damping: int  # 1: stiffness damping on the whole tangent, 0: on its transverse part
        bilateral: int  # 1: droppers push as well as pull
        bending: int  # 1: the wires have bending stiffness (Wire.cable_bending)
        max_displacement: dtype  # m: a node further from its TCUD position has diverged
        max_force: dtype  # N: a sample's contact force above this has diverged

    @wp.struct
    class Pantograph:
        """One pantograph's three-level model and its run (kernels/pantograph.py); a row per pantograph."""

        m1: dtype  # lower frame mass, kg
        m2: dtype  # upper frame mass
        m3: dtype  # head mass
        k1: dtype  # lower frame stiffness, N/m
        k2: dtype  # upper frame stiffness
        k3: dtype  # head stiffness
        c1: dtype  # lower frame damping, N s/m
        c2: dtype  # upper frame damping
        c3: dtype  # head damping
        kc: dtype  # contact (penalty) stiffness, N/m
        y1_rest: dtype  # y1 where the frame spring k1 is unloaded, m
        set_force: dtype  # constant uplift force on the lower frame, N
        x_start: dtype  # position at step 0, m
        speed: dtype  # m/s

    @wp.struct
    class State:
        """What changes in time (engine.BatchState)."""

        u: wp.array2d(dtype=vec3)  # (B, n) displacement from the TCUD configuration, m
        v: wp.array2d(dtype=vec3)  # (B, n) velocity at half steps, m/s
        cable_force: wp.array2d(dtype=vec3)  # (B, mc) end force at I: the element Newton's warm start
        cable_flex: wp.array2d(dtype=flex_t)  # (B, mc) its flexibility, where a kernel keeps it, else empty
        y: wp.array2d(dtype=dtype)  # (B P, 3) pantograph displacements y1, y2, y3
        yd: wp.array2d(dtype=dtype)  # (B P, 3)
        step: wp.array(dtype=wp.int32)  # (B,) steps taken
        force_sum: wp.array(dtype=dtype)  # (B P,) contact force summed over the sample's steps
        slot_force_sum: wp.array(dtype=dtype)  # (B P 2,) the same, of each contact slot (CONTACT_SLOTS)
        active: wp.array(dtype=wp.int32)  # (B,) 0 once an instance has diverged
        blown: wp.array(dtype=wp.int32)  # (B,) set to 1 on NaN or runaway displacement
        diverged_at: wp.array(dtype=wp.int32)  # (B,) step of divergence, -1 while healthy

    @wp.struct
    class Scratch:
        """Passed between the phases of a step."""

        end_force: wp.array2d(dtype=vec3)  # (B, 2 m) force of element e on its node I (2e), J (2e+1)
        node_force: wp.array2d(dtype=vec3)  # (B, n) dead load plus the end forces added so far, where
        # the CPU's fused kernel adds them as it goes (kernels/fused.py, cpu_sums), else empty
        bending_chord: wp.array2d(dtype=vec3)  # (B, m cables) chord plus beta times the end-velocity
        # difference, the bending law's input, where the CPU's fused kernel evaluates it in a pass
        # of its own (kernels/fused.py, cpu_sums), else empty
        bending_shear: wp.array2d(dtype=vec3)  # (B, m cables) the bending law's shear of each cable, from
        # those chords, where the same pass evaluates it, else empty
        # a pantograph's two contact slots, row (b P + q) 2 + j: slot j on the contact wire of
        # tension section contact_wire[b P + q] + j (over an overlap both wires are under the head)
        contact_wire: wp.array(dtype=wp.int32)  # (B P,) the lowest section whose contact wire spans the head
        section_span: wp.array(dtype=vec2)  # (B P,) head positions [x0, x1) over which contact_wire holds
        contact_span: wp.array(dtype=ContactSpan)  # (B P 2,) each slot's element and its span
        contact_element: wp.array(dtype=wp.int32)  # (B P 2,) contact-wire element (index into cw_x), -1: none
        contact_xi: wp.array(dtype=dtype)  # (B P 2,) xi of the contact point in it
        contact_force: wp.array(dtype=dtype)  # (B P 2,) N, upward on the wire
        shared_node: wp.array(dtype=wp.int32)  # (n,) 1 where the elements of several host threads act
        # on the node, which then gathers its end forces from end_force; with node_force, else empty
        # each host thread's share of an instance on the CPU (engine.thread_shares), with node_force,
        # else empty: runs [lo, hi) of elements and of nodes, thread t's runs from run_start[t] on
        element_run: wp.array2d(dtype=wp.int32)
        element_run_start: wp.array(dtype=wp.int32)
        node_run: wp.array2d(dtype=wp.int32)
        node_run_start: wp.array(dtype=wp.int32)
        barrier: wp.array(dtype=wp.int32)  # (2 B,) count, generation of the host threads' barrier
        # where an instance is shared by several threads on the CPU (kernels/fused.py), else empty

    @wp.struct
    class Samples:
        """`chunk` output samples of every instance (engine.SampleBuffers)."""

        chunk: int
        force: wp.array2d(dtype=dtype)  # (B P, chunk) mean contact force of the sample
        x: wp.array2d(dtype=dtype)  # (B P, chunk) pantograph position at the sample's end
        head: wp.array2d(dtype=dtype)  # (B P, chunk) head displacement y3
        frame: wp.array2d(dtype=dtype)  # (B P, chunk) lower-frame displacement y1
        uplift: wp.array3d(dtype=dtype)  # (B, chunk, ns) registration-point uplift
        slot_force: wp.array2d(dtype=dtype)  # (B P 2, chunk) mean force of each contact slot
        slot_wire: wp.array2d(dtype=wp.int32)  # (B P, chunk) the section of slot 0 at the sample's end

    return dict(vec3=vec3, vec2=vec2, ContactSpan=ContactSpan, flex_t=flex_t, Wire=Wire, Numerics=Numerics, Pantograph=Pantograph, State=State, Scratch=Scratch,
                Samples=Samples)
