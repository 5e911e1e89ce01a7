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
    vec2, ContactSpan = k["vec2"], k["ContactSpan"]
    SLOTS = interface.CONTACT_SLOTS
    assert SLOTS == 2  # slot_spans and pantograph_state name both slots
    slot_t = wp.types.vector(SLOTS, dtype)  # a pantograph's slots' forces
    zero = dtype(0.0)
    one = dtype(1.0)
    FAR = dtype(1.0e30)  # m: the open end of a span past the line's ends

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
    def section_span(w: Wire, s: int):
        """Head positions [x0, x1) over which `lowest_wire` from hint s stays at s: from the end
        of section s-1's contact wire to the end of its own (open at the line's ends)."""
        W = w.cw_start.shape[0] - 1
        x0 = -FAR
        x1 = FAR
        if s > 0:
            x0 = w.cw_x[w.cw_start[s] - 1]
        if s < W - 1:
            x1 = w.cw_x[w.cw_start[s + 1] - 1]
        return vec2(x0, x1)

    @wp.func
    def head_section(r: int, w: Wire, x: dtype, sc: Scratch):
        """Pantograph row r's lowest section at x: the last step's while x is in its span, else
        `lowest_wire` from it, stored with its span."""
        sec = sc.contact_wire[r]
        span = sc.section_span[r]
        if not (span[0] <= x and x < span[1]):
            sec = lowest_wire(w, x, sec)
            sc.contact_wire[r] = sec
            sc.section_span[r] = section_span(w, sec)
        return sec

    @wp.func
    def slot_span(w: Wire, b: int, x: dtype, wire: int, hint: int):
        """Contact wire `wire` (any index; past the last: no wire) under the head at x of
        instance b, as a ContactSpan; hint: the slot's last element, for `locate`."""
        c = ContactSpan()
        c.wire = wire
        c.element = -1
        c.x0 = -FAR
        c.x1 = FAR
        if wire < w.cw_start.shape[0] - 1:
            first = w.cw_start[wire]
            last = w.cw_start[wire + 1] - 1
            if x <= w.cw_x[first]:  # before the wire: none until it starts
                c.x1 = w.cw_x[first]
            elif x >= w.cw_x[last]:  # past it: none from its end on
                c.x0 = w.cw_x[last]
            else:
                lo = locate(w.cw_x, x, hint, first, last)
                c.element = lo
                c.x0 = w.cw_x[lo]
                c.x1 = w.cw_x[lo + 1]
                c.n0 = w.cw_nodes[lo]
                c.n1 = w.cw_nodes[lo + 1]
                c.z0 = w.cw_zeta[b, lo]
                c.z1 = w.cw_zeta[b, lo + 1]
        return c

    @wp.func
    def current_span(c: ContactSpan, w: Wire, b: int, x: dtype, wire: int):
        """c while it holds (the same wire, x inside its open span), else `slot_span` afresh.
        Both give the same element: `locate`'s answer does not depend on its hint."""
        if c.wire == wire and c.x0 < x and x < c.x1:
            return c
        return slot_span(w, b, x, wire, c.element)

    @wp.func
    def slot_spans(r: int, w: Wire, b: int, x: dtype, sc: Scratch):
        """Pantograph row r's two slots at head position x (instance b): the spans of the
        lowest section's contact wire and of the next one's, stored for the next step.

        A step of a single run waits on its head's contact: the spans are loaded before
        anything is stored (one round trip to memory with the caller's own loads) and, while
        the head stays in its element, only the two nodes' displacements follow, where finding
        the element walked a chain of a dozen dependent loads."""
        c0 = sc.contact_span[r * SLOTS]
        c1 = sc.contact_span[r * SLOTS + 1]
        sec = head_section(r, w, x, sc)
        c0 = current_span(c0, w, b, x, sec)
        c1 = current_span(c1, w, b, x, sec + 1)
        sc.contact_span[r * SLOTS] = c0
        sc.contact_span[r * SLOTS + 1] = c1
        return c0, c1

    @wp.func
    def span_penalty(c: ContactSpan, x: dtype, ua: dtype, ub: dtype, y3: dtype, kc: dtype):
        """`penalty` of a head at y3 on span c, its nodes displaced ua, ub upward (loaded by the
        caller whatever c is: a span that is no contact names node 0); 0, 0 where c is none."""
        xi = zero
        fc = zero
        if c.element >= 0:
            xi, fc = penalty(x, c.x0, c.x1, c.z0 + ua, c.z1 + ub, y3, kc)
        return xi, fc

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
    def pantograph_state(r: int, s: State):
        """Pantograph row r's y, yd, its sample's force sum and its slots' sums, loaded by the
        kernels before a step stores anything, so that they travel with its other loads."""
        return (vec3(s.y[r, 0], s.y[r, 1], s.y[r, 2]), vec3(s.yd[r, 0], s.yd[r, 1], s.yd[r, 2]), s.force_sum[r],
                slot_t(s.slot_force_sum[r * SLOTS], s.slot_force_sum[r * SLOTS + 1]))

    @wp.func
    def pantograph_update(r: int, p: Pantograph, fcs: slot_t, dt: dtype, y: vec3, yd: vec3, force_sum: dtype,
                          slot_sums: slot_t, o: State):
        """Pantograph row r (state y, yd, sums: `pantograph_state`) stepped under its slots'
        contact forces fcs, into o, each slot's force added to its sum; returns the new y3. The
        instance's step count is the caller's (`train_step`, the kernels), once for all its
        pantographs."""
        fc = zero
        for j in range(SLOTS):
            o.slot_force_sum[r * SLOTS + j] = slot_sums[j] + fcs[j]
            fc = fc + fcs[j]
        yn, vn = pantograph_step(p, fc, dt, y, yd)
        for q in range(3):
            o.yd[r, q] = vn[q]
            o.y[r, q] = yn[q]
        o.force_sum[r] = force_sum + fc
        return yn[2]

    @wp.func
    def train_contacts(r: int, p: Pantograph, w: Wire, u: wp.array2d(dtype=vec3), b: int, x: dtype, y3: dtype,
                       sc: Scratch):
        """Pantograph row r's contacts at x with head y3 on the wire u: one slot per contact wire
        that may span x (the lowest section's and the next's: `slot_spans`), each stored in sc;
        returns their forces."""
        c0, c1 = slot_spans(r, w, b, x, sc)
        xi0, f0 = span_penalty(c0, x, u[b, c0.n0][2], u[b, c0.n1][2], y3, p.kc)
        xi1, f1 = span_penalty(c1, x, u[b, c1.n0][2], u[b, c1.n1][2], y3, p.kc)
        rs = r * SLOTS
        sc.contact_element[rs] = c0.element
        sc.contact_xi[rs] = xi0
        sc.contact_force[rs] = f0
        sc.contact_element[rs + 1] = c1.element
        sc.contact_xi[rs + 1] = xi1
        sc.contact_force[rs + 1] = f1
        return slot_t(f0, f1)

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
            y, yd, fs, sums = pantograph_state(r, s)
            fcs = train_contacts(r, p, w, u, b, position(p, dt, n0), y[2], sc)
            pantograph_update(r, p, fcs, dt, y, yd, fs, sums, o)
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
            y, yd, fs, sums = pantograph_state(r, s)
            fcs = slot_t(sc.contact_force[r * SLOTS], sc.contact_force[r * SLOTS + 1])
            y3 = pantograph_update(r, p, fcs, dt, y, yd, fs, sums, o)
            train_contacts(r, p, w, o.u, b, position(p, dt, n1), y3, sc)
        o.step[b] = n1

    @wp.kernel(module="unique", module_options=OPTIONS)
    def sample(w: Wire, num: Numerics, train: wp.array(dtype=Pantograph), dt: dtype, steps_per_sample: int,
               s: State, sc: Scratch, out: Samples):
        b = wp.tid()
        if s.active[b] == 0:
            return
        write_uplift(b, write_sample(b, steps_per_sample, num, train, dt, s, sc, out), w, s.u, out)

    return dict(k, locate=locate, penalty=penalty, position=position, pantograph_step=pantograph_step,
                pantograph_state=pantograph_state, pantograph_update=pantograph_update, train_step=train_step,
                train_contacts=train_contacts, slot_spans=slot_spans, span_penalty=span_penalty, slot_t=slot_t,
                lowest_wire=lowest_wire, section_span=section_span, current_span=current_span, write_sample=write_sample,
                write_uplift=write_uplift, contact=contact, integrate_pantograph=integrate_pantograph, sample=sample)
