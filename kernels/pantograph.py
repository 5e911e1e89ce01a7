"""Warp kernels of the three-level lumped-mass pantograph, its penalty contact and the sampling.

Pantograph coordinates y = (y1, y2, y3): lower frame, upper frame and head displacements
from the configuration in which every spring is unloaded and the head is at the contact wire's
design height H. Each pantograph's constants are one `Pantograph` struct (kernels/interface.py);
an instance's P pantographs are rows b P .. b P + P - 1, stepped one after the other by the
thread that carries the instance's pantographs (they are a few scalars each).
"""

import functools

import warp as wp

from . import interface, ocl
from .interface import OPTIONS


@functools.lru_cache(maxsize=None)
def make(dtype):
    k = ocl.make(dtype)
    vec3, Wire, Numerics, Pantograph = k["vec3"], k["Wire"], k["Numerics"], k["Pantograph"]
    State, Scratch, Samples = k["State"], k["Scratch"], k["Samples"]
    train_size = k["train_size"]
    SLOTS = interface.CONTACT_SLOTS
    zero = dtype(0.0)
    one = dtype(1.0)

    @wp.func
    def locate(cw_x: wp.array(dtype=dtype), x: dtype, hint: int, first: int, last: int):
        """Contact-wire element lo with cw_x[lo] <= x < cw_x[lo + 1] on the wire of nodes
        first .. last of cw_x (x inside it).

        hint: the element of the previous step (-1: none). The head moves millimetres a step, so
        walking from it takes one or two loads where a binary search takes eleven dependent ones,
        which bound the step of a single run."""
        lo = hint
        if lo < first or lo > last - 1:
            lo = first  # binary search: cw_x[lo] <= x < cw_x[hi]
            hi = last
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if cw_x[mid] <= x:
                    lo = mid
                else:
                    hi = mid
        while lo > first and cw_x[lo] > x:
            lo -= 1
        while lo < last - 1 and cw_x[lo + 1] <= x:
            lo += 1
        return lo

    @wp.func
    def lowest_wire(w: Wire, x: dtype, hint: int):
        """The lowest tension section whose contact wire reaches past x (sections by x; hint:
        the last step's). The next section's wire may span x too (an overlap): `train_contacts`."""
        W = w.cw_start.shape[0] - 1
        s = hint
        if s < 0 or s > W - 1:
            s = int(0)
        while s > 0 and w.cw_x[w.cw_start[s] - 1] > x:
            s -= 1
        while s < W - 1 and w.cw_x[w.cw_start[s + 1] - 1] <= x:
            s += 1
        return s

    @wp.func
    def penalty(x: dtype, xa: dtype, xb: dtype, za: dtype, zb: dtype, y3: dtype, kc: dtype):
        """Share xi of the contact point between wire nodes a and b (heights za, zb) and the
        unilateral penalty force of a head at y3."""
        xi = (x - xa) / (xb - xa)
        z = (one - xi) * za + xi * zb
        gap = z - y3
        fc = zero
        if gap < zero:  # the spring only pushes
            fc = -kc * gap
        return xi, fc

    @wp.func
    def contact_point(w: Wire, u: wp.array2d(dtype=vec3), b: int, x: dtype, y3: dtype, kc: dtype, hint: int,
                      wire: int):
        """Element of contact wire `wire` under the head at x, the contact point's coordinate xi
        in it and the penalty force (-1, 0, 0 where the wire does not span x or is no wire)."""
        if wire >= w.cw_start.shape[0] - 1:
            return int(-1), zero, zero
        first = w.cw_start[wire]
        last = w.cw_start[wire + 1] - 1
        if x <= w.cw_x[first] or x >= w.cw_x[last]:
            return int(-1), zero, zero
        lo = locate(w.cw_x, x, hint, first, last)
        hi = lo + 1
        xi, fc = penalty(x, w.cw_x[lo], w.cw_x[hi], w.cw_zeta[b, lo] + u[b, w.cw_nodes[lo]][2],
                         w.cw_zeta[b, hi] + u[b, w.cw_nodes[hi]][2], y3, kc)
        return lo, xi, fc

    @wp.func
    def position(p: Pantograph, dt: dtype, step: int):
        return p.x_start + p.speed * (dt * dtype(step))

    @wp.func
    def pantograph_step(p: Pantograph, fc: dtype, dt: dtype, y: vec3, yd: vec3):
        """One central-difference step of the three masses under contact force fc: new y, yd."""
        s2 = p.k2 * (y[1] - y[0]) + p.c2 * (yd[1] - yd[0])  # upper-frame spring + damper
        s3 = p.k3 * (y[2] - y[1]) + p.c3 * (yd[2] - yd[1])  # head suspension
        a1 = (p.set_force - p.k1 * (y[0] - p.y1_rest) - p.c1 * yd[0] + s2) / p.m1
        a2 = (s3 - s2) / p.m2
        a3 = (-s3 - fc) / p.m3
        v = vec3(yd[0] + dt * a1, yd[1] + dt * a2, yd[2] + dt * a3)
        return vec3(y[0] + dt * v[0], y[1] + dt * v[1], y[2] + dt * v[2]), v

    @wp.func
    def pantograph_update(r: int, p: Pantograph, fc: dtype, dt: dtype, s: State, o: State):
        """`pantograph_step` on pantograph row r's state (s to o); returns its new y3. The
        instance's step count is the caller's (`train_step`, the kernels), once for all its pantographs."""
        yn, vn = pantograph_step(p, fc, dt, vec3(s.y[r, 0], s.y[r, 1], s.y[r, 2]),
                                 vec3(s.yd[r, 0], s.yd[r, 1], s.yd[r, 2]))
        for q in range(3):
            o.yd[r, q] = vn[q]
            o.y[r, q] = yn[q]
        o.force_sum[r] = s.force_sum[r] + fc
        return yn[2]

    @wp.func
    def train_contacts(r: int, p: Pantograph, w: Wire, u: wp.array2d(dtype=vec3), b: int, x: dtype, y3: dtype,
                       sc: Scratch):
        """Pantograph row r's contacts at x with head y3 on the wire u: one slot per contact wire
        that may span x (the lowest section's and the next's), each stored in sc; returns their
        sum, the contact force."""
        sec = lowest_wire(w, x, sc.contact_wire[r])
        sc.contact_wire[r] = sec
        total = zero
        for j in range(SLOTS):
            rs = r * SLOTS + j
            kk, xi, fc = contact_point(w, u, b, x, y3, p.kc, sc.contact_element[rs], sec + j)
            sc.contact_element[rs] = kk
            sc.contact_xi[rs] = xi
            sc.contact_force[rs] = fc
            total = total + fc
        return total

    @wp.func
    def applied_contacts(r: int, s: State, o: State, sc: Scratch):
        """The contact force of pantograph row r's slots in sc, as it is applied this step: each
        slot's force added to its sum for the sample (s to o); returns their sum."""
        total = zero
        for j in range(SLOTS):
            rs = r * SLOTS + j
            o.slot_force_sum[rs] = s.slot_force_sum[rs] + sc.contact_force[rs]
            total = total + sc.contact_force[rs]
        return total

    @wp.func
    def train_step(b: int, p0: Pantograph, train: wp.array(dtype=Pantograph), w: Wire, u: wp.array2d(dtype=vec3),
                   dt: dtype, s: State, o: State, sc: Scratch):
        """Every pantograph of instance b: its contacts at the wire u and its step under them (s
        to o), then the instance's step count. p0: the leading pantograph (row b P), which the
        caller keeps in registers: a single pantograph loads nothing more a step."""
        P = train_size(train.shape[0], s)
        n0 = s.step[b]
        for q in range(P):
            r = b * P + q
            p = p0
            if q > 0:
                p = train[r]
            train_contacts(r, p, w, u, b, position(p, dt, n0), s.y[r, 2], sc)
            pantograph_update(r, p, applied_contacts(r, s, o, sc), dt, s, o)
        o.step[b] = n0 + 1

    @wp.func
    def write_sample(b: int, steps_per_sample: int, num: Numerics, train: wp.array(dtype=Pantograph), dt: dtype,
                     s: State, sc: Scratch, out: Samples):
        """Close the sample that just ended: each pantograph's mean force, position and state, and
        the divergence check that takes a failed instance out of the batch. Returns its slot (the
        caller writes the registration uplift from where it keeps the wire)."""
        slot = (s.step[b] / steps_per_sample - 1) % out.chunk
        P = train_size(train.shape[0], s)
        bad = s.blown[b] != 0
        for r in range(b * P, b * P + P):
            fm = s.force_sum[r] / dtype(steps_per_sample)
            s.force_sum[r] = zero
            for j in range(SLOTS):
                out.slot_force[r * SLOTS + j, slot] = s.slot_force_sum[r * SLOTS + j] / dtype(steps_per_sample)
                s.slot_force_sum[r * SLOTS + j] = zero
            out.slot_wire[r, slot] = sc.contact_wire[r]
            out.force[r, slot] = fm
            out.x[r, slot] = position(train[r], dt, s.step[b])
            out.head[r, slot] = s.y[r, 2]
            out.frame[r, slot] = s.y[r, 0]
            if not (wp.abs(fm) < num.max_force) or not (wp.abs(s.y[r, 2]) < dtype(1.0)):
                bad = True
        if bad:
            s.diverged_at[b] = s.step[b]
            s.active[b] = 0  # this instance stops here; the others carry on
        return slot

    @wp.func
    def write_uplift(b: int, slot: int, w: Wire, u: wp.array2d(dtype=vec3), out: Samples):
        for q in range(w.support_nodes.shape[0]):
            out.uplift[b, slot, q] = u[b, w.support_nodes[q]][2]

    @wp.kernel(module="unique", module_options=OPTIONS)
    def contact(w: Wire, train: wp.array(dtype=Pantograph), dt: dtype, s: State, sc: Scratch):
        # the contacts of the start state (dim B); each step then evaluates the next ones itself
        b = wp.tid()
        if s.active[b] == 0:
            return
        P = train_size(train.shape[0], s)
        for r in range(b * P, b * P + P):
            p = train[r]
            train_contacts(r, p, w, s.u, b, position(p, dt, s.step[b]), s.y[r, 2], sc)

    @wp.kernel(module="unique", module_options=OPTIONS)
    def integrate_pantograph(w: Wire, train: wp.array(dtype=Pantograph), dt: dtype, s: State, o: State,
                             sc: Scratch):
        # dim B: each pantograph's step under its contact force, then its next contact, from the
        # wire this step's node update left in o (saves a launch)
        b = wp.tid()
        if s.active[b] == 0:
            return
        P = train_size(train.shape[0], s)
        n1 = s.step[b] + 1
        for r in range(b * P, b * P + P):
            p = train[r]
            y3 = pantograph_update(r, p, applied_contacts(r, s, o, sc), dt, s, o)
            train_contacts(r, p, w, o.u, b, position(p, dt, n1), y3, sc)
        o.step[b] = n1

    @wp.kernel(module="unique", module_options=OPTIONS)
    def sample(w: Wire, num: Numerics, train: wp.array(dtype=Pantograph), dt: dtype, steps_per_sample: int,
               s: State, sc: Scratch, out: Samples):
        b = wp.tid()
        if s.active[b] == 0:
            return
        write_uplift(b, write_sample(b, steps_per_sample, num, train, dt, s, sc, out), w, s.u, out)

    return dict(k, locate=locate, penalty=penalty, contact_point=contact_point, position=position,
                pantograph_step=pantograph_step, pantograph_update=pantograph_update, train_step=train_step,
                train_contacts=train_contacts, applied_contacts=applied_contacts, lowest_wire=lowest_wire,
                write_sample=write_sample,
                write_uplift=write_uplift, contact=contact, integrate_pantograph=integrate_pantograph, sample=sample)
