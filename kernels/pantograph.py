"""Warp kernels of the three-level lumped-mass pantograph, its penalty contact and the sampling.

Pantograph coordinates y = (y1, y2, y3): lower frame, upper frame and head displacements
from the configuration in which every spring is unloaded and the head is at the contact wire's
design height H. Parameters per instance, in `params` (B, 10):
m1, m2, m3, k1, k2, k3, c1, c2, c3, kc.
"""

import functools

import warp as wp

from . import ocl

N_PARAMS = 10


@functools.lru_cache(maxsize=None)
def make(dtype):
    vec3 = ocl.make(dtype)["vec3"]
    zero = dtype(0.0)
    one = dtype(1.0)

    @wp.func
    def contact_point(cw_x: wp.array(dtype=dtype), cw_nodes: wp.array(dtype=wp.int32),
                      cw_zeta: wp.array2d(dtype=dtype), u: wp.array2d(dtype=vec3), b: int, x: dtype, y3: dtype,
                      kc: dtype, hint: int):
        """Contact-wire element under the head at x, its shape-function share and the penalty force.

        hint: the element of the previous step (-1: none). The head moves millimetres a step, so
        walking from it takes one or two loads where a binary search takes eleven dependent ones,
        which bound the step of a single run."""
        nc = cw_x.shape[0]
        if x <= cw_x[0] or x >= cw_x[nc - 1]:
            return int(-1), zero, zero
        lo = hint
        if lo < 0 or lo > nc - 2:
            lo = int(0)  # binary search: cw_x[lo] <= x < cw_x[hi]
            hi = nc - 1
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if cw_x[mid] <= x:
                    lo = mid
                else:
                    hi = mid
        while lo > 0 and cw_x[lo] > x:
            lo -= 1
        while lo < nc - 2 and cw_x[lo + 1] <= x:
            lo += 1
        hi = lo + 1
        xi = (x - cw_x[lo]) / (cw_x[hi] - cw_x[lo])
        z = (one - xi) * (cw_zeta[b, lo] + u[b, cw_nodes[lo]][2]) + xi * (cw_zeta[b, hi] + u[b, cw_nodes[hi]][2])
        gap = z - y3
        fc = zero
        if gap < zero:  # unilateral: the spring only pushes
            fc = -kc * gap
        return lo, xi, fc

    @wp.func
    def pantograph_update(b: int, params: wp.array2d(dtype=dtype), uplift: wp.array(dtype=dtype), fc: dtype,
                          dt: dtype, y: wp.array2d(dtype=dtype), yd: wp.array2d(dtype=dtype),
                          step: wp.array(dtype=wp.int32), force_sum: wp.array(dtype=dtype),
                          y_out: wp.array2d(dtype=dtype), yd_out: wp.array2d(dtype=dtype),
                          step_out: wp.array(dtype=wp.int32), force_sum_out: wp.array(dtype=dtype)):
        """One central-difference step of the three masses under contact force fc; returns the
        new step count and head displacement."""
        y1 = y[b, 0]
        y2 = y[b, 1]
        y3 = y[b, 2]
        v1 = yd[b, 0]
        v2 = yd[b, 1]
        v3 = yd[b, 2]
        s2 = params[b, 4] * (y2 - y1) + params[b, 7] * (v2 - v1)  # upper-frame spring + damper
        s3 = params[b, 5] * (y3 - y2) + params[b, 8] * (v3 - v2)  # head suspension
        a1 = (uplift[b] - params[b, 3] * y1 - params[b, 6] * v1 + s2) / params[b, 0]
        a2 = (s3 - s2) / params[b, 1]
        a3 = (-s3 - fc) / params[b, 2]
        v1 = v1 + dt * a1
        v2 = v2 + dt * a2
        v3 = v3 + dt * a3
        yd_out[b, 0] = v1
        yd_out[b, 1] = v2
        yd_out[b, 2] = v3
        y_out[b, 0] = y1 + dt * v1
        y_out[b, 1] = y2 + dt * v2
        y_out[b, 2] = y3 + dt * v3
        force_sum_out[b] = force_sum[b] + fc
        n1 = step[b] + 1
        step_out[b] = n1
        return n1, y3 + dt * v3

    @wp.func
    def write_sample(b: int, steps_per_sample: int, chunk: int, x_start: wp.array(dtype=dtype),
                     speed: wp.array(dtype=dtype), dt: dtype, step: wp.array(dtype=wp.int32),
                     y: wp.array2d(dtype=dtype), force_sum: wp.array(dtype=dtype),
                     support_nodes: wp.array(dtype=wp.int32), u: wp.array2d(dtype=vec3),
                     blown: wp.array(dtype=wp.int32), max_force: dtype, active: wp.array(dtype=wp.int32),
                     force_out: wp.array2d(dtype=dtype), x_out: wp.array2d(dtype=dtype),
                     head_out: wp.array2d(dtype=dtype), frame_out: wp.array2d(dtype=dtype),
                     uplift_out: wp.array3d(dtype=dtype), diverged_at: wp.array(dtype=wp.int32)):
        """Close the sample that just ended: its mean force, positions, registration uplift, and
        the divergence check that takes a failed instance out of the batch."""
        slot = (step[b] / steps_per_sample - 1) % chunk
        fm = force_sum[b] / dtype(steps_per_sample)
        force_sum[b] = zero
        force_out[b, slot] = fm
        x_out[b, slot] = x_start[b] + speed[b] * (dt * dtype(step[b]))
        head_out[b, slot] = y[b, 2]
        frame_out[b, slot] = y[b, 0]
        for s in range(support_nodes.shape[0]):
            uplift_out[b, slot, s] = u[b, support_nodes[s]][2]
        if blown[b] != 0 or not (wp.abs(fm) < max_force) or not (wp.abs(y[b, 2]) < dtype(1.0)):
            diverged_at[b] = step[b]
            active[b] = 0  # this instance stops here; the others carry on

    @wp.kernel(module="unique")
    def contact(
        cw_x: wp.array(dtype=dtype),  # (nc,) reference x of the contact-wire nodes (shared)
        cw_nodes: wp.array(dtype=wp.int32),  # (nc,) node ids
        cw_zeta: wp.array2d(dtype=dtype),  # (B, nc) reference height minus H
        u: wp.array2d(dtype=vec3),
        y: wp.array2d(dtype=dtype),  # (B, 3) pantograph displacements
        x_start: wp.array(dtype=dtype),  # (B,) m
        speed: wp.array(dtype=dtype),  # (B,) m/s
        step: wp.array(dtype=wp.int32),  # (B,) steps taken
        dt: dtype,
        params: wp.array2d(dtype=dtype),
        active: wp.array(dtype=wp.int32),
        segment: wp.array(dtype=wp.int32),  # in: hint; out (B,)
        share: wp.array(dtype=dtype),  # out (B,)
        force: wp.array(dtype=dtype),  # out (B,) N, compression only
    ):
        # the contact of the start state; each step then evaluates the next one itself
        b = wp.tid()
        if active[b] == 0:
            return
        x = x_start[b] + speed[b] * (dt * dtype(step[b]))
        k, xi, fc = contact_point(cw_x, cw_nodes, cw_zeta, u, b, x, y[b, 2], params[b, 9], segment[b])
        segment[b] = k
        share[b] = xi
        force[b] = fc

    @wp.kernel(module="unique")
    def integrate_pantograph(
        params: wp.array2d(dtype=dtype),
        uplift: wp.array(dtype=dtype),  # (B,) N on the lower frame
        force: wp.array(dtype=dtype),  # (B,) contact force
        dt: dtype,
        active: wp.array(dtype=wp.int32),
        y: wp.array2d(dtype=dtype),
        yd: wp.array2d(dtype=dtype),
        step: wp.array(dtype=wp.int32),
        force_sum: wp.array(dtype=dtype),  # (B,) contact force summed over the sample's steps
        y_out: wp.array2d(dtype=dtype),  # the outputs may alias the inputs
        yd_out: wp.array2d(dtype=dtype),
        step_out: wp.array(dtype=wp.int32),
        force_sum_out: wp.array(dtype=dtype),
        cw_x: wp.array(dtype=dtype),  # for the next step's contact (see `contact`)
        cw_nodes: wp.array(dtype=wp.int32),
        cw_zeta: wp.array2d(dtype=dtype),
        u_next: wp.array2d(dtype=vec3),  # the wire after this step's node update
        x_start: wp.array(dtype=dtype),
        speed: wp.array(dtype=dtype),
        segment: wp.array(dtype=wp.int32),  # in: this step's contact; out: the next step's
        share: wp.array(dtype=dtype),
    ):
        b = wp.tid()
        if active[b] == 0:
            return
        n1, y3 = pantograph_update(b, params, uplift, force[b], dt, y, yd, step, force_sum, y_out, yd_out, step_out,
                                   force_sum_out)
        # the next step's contact, from the state this step leaves (saves a launch per step)
        x = x_start[b] + speed[b] * (dt * dtype(n1))
        k, xi, fc = contact_point(cw_x, cw_nodes, cw_zeta, u_next, b, x, y3, params[b, 9], segment[b])
        segment[b] = k
        share[b] = xi
        force[b] = fc

    @wp.kernel(module="unique")
    def sample(
        steps_per_sample: int,
        chunk: int,
        x_start: wp.array(dtype=dtype),
        speed: wp.array(dtype=dtype),
        dt: dtype,
        step: wp.array(dtype=wp.int32),
        y: wp.array2d(dtype=dtype),
        force_sum: wp.array(dtype=dtype),
        support_nodes: wp.array(dtype=wp.int32),  # (ns,)
        u: wp.array2d(dtype=vec3),
        blown: wp.array(dtype=wp.int32),
        max_force: dtype,
        active: wp.array(dtype=wp.int32),
        force_out: wp.array2d(dtype=dtype),  # (B, chunk) mean contact force of the sample
        x_out: wp.array2d(dtype=dtype),  # (B, chunk) pantograph position at the sample's end
        head_out: wp.array2d(dtype=dtype),  # (B, chunk) head displacement y3
        frame_out: wp.array2d(dtype=dtype),  # (B, chunk) lower-frame displacement y1
        uplift_out: wp.array3d(dtype=dtype),  # (B, chunk, ns) registration-point uplift
        diverged_at: wp.array(dtype=wp.int32),  # (B,) step of divergence, -1 while healthy
    ):
        b = wp.tid()
        if active[b] == 0:
            return
        write_sample(b, steps_per_sample, chunk, x_start, speed, dt, step, y, force_sum, support_nodes, u, blown,
                     max_force, active, force_out, x_out, head_out, frame_out, uplift_out, diverged_at)

    return dict(contact_point=contact_point, pantograph_update=pantograph_update, write_sample=write_sample,
                contact=contact, integrate_pantograph=integrate_pantograph, sample=sample)
