"""One output sample of every instance in one launch: the persistent form of the explicit step.

A single run is bound by launch latency, not by work: three launches a step cost more than the
step's arithmetic. Here one thread block owns one instance and loops over the sample's steps;
its threads stride over the elements, then over the nodes, with a block barrier between the
phases. The arithmetic is the same `element_force`, `node_update`, `contact_point`,
`pantograph_update` and `write_sample` the three-launch step uses.

Order within a step (the same as the three-launch step): phase A evaluates the elements from
u_n and, on the block's last thread, the contact at u_n and the pantograph's step under it;
phase B updates the nodes with that contact force. Launch with `wp.launch_tiled(dim=[B],
block_dim=...)`; on the CPU a block of one thread does all of it in order.
"""

import functools

import warp as wp

from . import ocl, pantograph


@wp.func_native("WP_TILE_SYNC();")
def block_barrier():
    """__syncthreads on CUDA; a fiber switch on the CPU when blocks have several threads."""
    ...


@functools.lru_cache(maxsize=None)
def make(dtype):
    k = ocl.make(dtype)
    p = pantograph.make(dtype)
    vec3 = k["vec3"]
    element_force, node_update = k["element_force"], k["node_update"]
    contact_point, pantograph_update, write_sample = p["contact_point"], p["pantograph_update"], p["write_sample"]

    @wp.kernel(module="unique")
    def advance_sample(
        n_steps: int,
        chunk: int,
        dt: dtype,
        # the wire (see ocl.eval_elements and ocl.integrate_nodes)
        cable_nodes: wp.array2d(dtype=wp.int32),
        cable_EA: wp.array(dtype=dtype),
        cable_w: wp.array(dtype=dtype),
        cable_l0: wp.array2d(dtype=dtype),
        cable_chord: wp.array2d(dtype=vec3),
        truss_nodes: wp.array2d(dtype=wp.int32),
        truss_k: wp.array(dtype=dtype),
        truss_w: wp.array(dtype=dtype),
        truss_l0: wp.array2d(dtype=dtype),
        truss_chord: wp.array2d(dtype=vec3),
        incidence_start: wp.array(dtype=wp.int32),
        incidence: wp.array(dtype=wp.int32),
        moving: wp.array(dtype=wp.int32),
        cw_index: wp.array(dtype=wp.int32),
        inv_mass: wp.array2d(dtype=dtype),
        weight: wp.array(dtype=dtype),
        alpha: dtype,
        beta: dtype,
        newton_iters: int,
        max_displacement: dtype,
        # the pantograph and its contact (see pantograph.integrate_pantograph)
        cw_x: wp.array(dtype=dtype),
        cw_nodes: wp.array(dtype=wp.int32),
        cw_zeta: wp.array2d(dtype=dtype),
        x_start: wp.array(dtype=dtype),
        speed: wp.array(dtype=dtype),
        params: wp.array2d(dtype=dtype),
        uplift: wp.array(dtype=dtype),
        support_nodes: wp.array(dtype=wp.int32),
        max_force: dtype,
        # state, advanced in place
        u: wp.array2d(dtype=vec3),
        v: wp.array2d(dtype=vec3),
        cable_force: wp.array2d(dtype=vec3),
        y: wp.array2d(dtype=dtype),
        yd: wp.array2d(dtype=dtype),
        step: wp.array(dtype=wp.int32),
        force_sum: wp.array(dtype=dtype),
        active: wp.array(dtype=wp.int32),
        blown: wp.array(dtype=wp.int32),
        diverged_at: wp.array(dtype=wp.int32),
        # scratch shared between the phases
        tension: wp.array2d(dtype=dtype),
        end_force: wp.array2d(dtype=vec3),
        segment: wp.array(dtype=wp.int32),
        share: wp.array(dtype=dtype),
        contact_force: wp.array(dtype=dtype),
        # the sample buffers (see pantograph.sample)
        force_out: wp.array2d(dtype=dtype),
        x_out: wp.array2d(dtype=dtype),
        head_out: wp.array2d(dtype=dtype),
        frame_out: wp.array2d(dtype=dtype),
        uplift_out: wp.array3d(dtype=dtype),
    ):
        b, lane = wp.tid()
        if active[b] == 0:  # uniform over the block: no thread is left waiting at a barrier
            return
        bd = wp.block_dim()
        n_elem = cable_nodes.shape[0] + truss_nodes.shape[0]
        n_nodes = moving.shape[0]
        for s in range(n_steps):
            for e in range(lane, n_elem, bd):
                element_force(b, e, cable_nodes, cable_EA, cable_w, cable_l0, cable_chord, truss_nodes, truss_k,
                              truss_w, truss_l0, truss_chord, u, v, beta, newton_iters, cable_force, cable_force,
                              tension, end_force)
            if lane == bd - 1:  # the last thread has the fewest elements: it carries the pantograph
                x = x_start[b] + speed[b] * (dt * dtype(step[b]))
                kseg, xi, fc = contact_point(cw_x, cw_nodes, cw_zeta, u, b, x, y[b, 2], params[b, 9], segment[b])
                segment[b] = kseg
                share[b] = xi
                contact_force[b] = fc
                pantograph_update(b, params, uplift, fc, dt, y, yd, step, force_sum, y, yd, step, force_sum)
            block_barrier()
            for i in range(lane, n_nodes, bd):
                node_update(b, i, incidence_start, incidence, moving, cw_index, inv_mass, weight, alpha, dt, segment,
                            share, contact_force, end_force, u, v, u, v, blown, max_displacement)
            block_barrier()
        if lane == 0:
            write_sample(b, n_steps, chunk, x_start, speed, dt, step, y, force_sum, support_nodes, u, blown, max_force,
                         active, force_out, x_out, head_out, frame_out, uplift_out, diverged_at)

    return dict(advance_sample=advance_sample)
