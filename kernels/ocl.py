"""Warp kernels of the overhead contact line: element forces and the explicit node update.

`make(dtype)` builds the kernels for one precision (wp.float32 or wp.float64) from this one
source, on the structs of kernels/interface.py.
The cable law is the same stable form as oclwarp/elements.py (see its docstring).
"""

import functools

import warp as wp

from . import interface
from .interface import OPTIONS


@functools.lru_cache(maxsize=None)
def make(dtype):
    api = interface.make(dtype)
    SLOTS = interface.CONTACT_SLOTS
    vec3, Wire, Numerics, State, Scratch = api["vec3"], api["Wire"], api["Numerics"], api["State"], api["Scratch"]
    flex_t = api["flex_t"]
    zero = dtype(0.0)
    one = dtype(1.0)
    two = dtype(2.0)
    half = dtype(0.5)

    @wp.func
    def log1p_ratio(a: dtype):
        # ln(1 + a)/a; the series keeps it exact where the log would cancel. Its terms in pairs
        # (Estrin's scheme): three dependent steps, not Horner's five, on the cable law's chain
        if wp.abs(a) < dtype(1.0e-2):
            a2 = a * a
            return ((one - half * a) + a2 * ((dtype(1.0 / 3.0) - dtype(0.25) * a)
                                             + a2 * (dtype(0.2) - dtype(1.0 / 6.0) * a)))
        return wp.log(one + a) / a

    @wp.func
    def cable_flex(f: vec3, l0: dtype, EA: dtype, w: dtype):
        """Chord l(f) and the symmetric flexibility F = dl/df (as 6 entries) of paper Eqs. (1)-(2).

        Each denominator is inverted once and multiplied where it recurs: divisions are the
        slowest of its operations."""
        f1 = f[0]
        f2 = f[1]
        f3 = f[2]
        s = w * l0
        h2 = f1 * f1 + f2 * f2
        Ti = wp.sqrt(h2 + f3 * f3)
        f6 = s - f3
        Tj = wp.sqrt(h2 + f6 * f6)
        r_Ti_m = one / (Ti - f3)  # 1/(Ti - f3), without the cancellation where f3 > 0
        if f3 > zero:
            r_Ti_m = (Ti + f3) / h2
        r_Tj_p = one / (Tj + f6)
        if f6 < zero:
            r_Tj_p = (Tj - f6) / h2
        r_TiTj = one / (Ti * Tj)
        r_Tj = Ti * r_TiTj
        q = (s - two * f3) / (Ti + Tj)
        c = one + q
        Gw = l0 * c * log1p_ratio(s * c * r_Ti_m) * r_Ti_m
        e = l0 / EA
        l = vec3(-f1 * (e + Gw), -f2 * (e + Gw), -f3 * e + half * s * e + l0 * q)
        P = l0 * ((two * f3 - s) + f3 * q - Tj) * (r_TiTj * r_Tj_p * r_Ti_m)
        Q = l0 * q * r_TiTj
        F00 = -e - Gw - f1 * f1 * P
        F11 = -e - Gw - f2 * f2 * P
        F22 = -e - l0 * r_Tj - f3 * Q
        F01 = -f1 * f2 * P
        F02 = -f1 * Q
        F12 = -f2 * Q
        return l, F00, F11, F22, F01, F02, F12

    @wp.func
    def flexibility(f: vec3, l0: dtype, EA: dtype, w: dtype):
        """l(f) and the stiffness K = F^-1 (`cable_flex`, inverted by cofactors: F is definite)
        packed as one flex_t: l, then K00, K11, K22, K01, K02, K12."""
        l, F00, F11, F22, F01, F02, F12 = cable_flex(f, l0, EA, w)
        C00 = F11 * F22 - F12 * F12
        C01 = F02 * F12 - F01 * F22
        C02 = F01 * F12 - F02 * F11
        r = one / (F00 * C00 + F01 * C01 + F02 * C02)
        return flex_t(l[0], l[1], l[2], C00 * r, (F00 * F22 - F02 * F02) * r, (F00 * F11 - F01 * F01) * r, C01 * r,
                      C02 * r, (F01 * F02 - F00 * F12) * r)

    @wp.func
    def flex_solve(c: flex_t, r: vec3):
        """F^-1 r = K r."""
        return vec3(c[3] * r[0] + c[6] * r[1] + c[7] * r[2],
                    c[6] * r[0] + c[4] * r[1] + c[8] * r[2],
                    c[7] * r[0] + c[8] * r[1] + c[5] * r[2])

    @wp.func
    def cable_damping(c: flex_t, l: vec3, dv: vec3, beta: dtype, axial_damping: int):
        """Stiffness-proportional damping force beta K (v_J - v_I) of a cable of chord l and
        stiffness K (in c). Without axial_damping, on the element's transverse motion only
        (P K P, P the projection off the chord, x - l (l.x)/(l.l)): the mesh-scale axial modes
        that it would overdamp set the explicit step (docs/model.md)."""
        if axial_damping != 0:
            return beta * flex_solve(c, dv)
        r_ll = one / wp.dot(l, l)
        fd = flex_solve(c, dv - l * (wp.dot(l, dv) * r_ll))
        return beta * (fd - l * (wp.dot(l, fd) * r_ll))

    @wp.func
    def cable_step(f: vec3, c: flex_t, l: vec3, dv: vec3, le: dtype, ea: dtype, we: dtype, beta: dtype,
                   newton_iters: int, axial_damping: int, keep_flex: int):
        """End force at I for chord l (warm-started Newton on Eq. 1), its flexibility and its
        damping force. c: the flexibility at the warm start f (`flexibility`; a kernel that
        carries it has it from the last step's end).

        keep_flex: the kernel carries the flexibility to the next step, so it is evaluated at
        the new end force; else the last correction is not followed by one (the next step
        evaluates it from its warm start, the same value) and the c returned is the one before
        the last correction, which the caller drops. Either way newton_iters evaluations a step.

        The damping takes the stiffness of the warm start, the last step's chord: one step
        behind, as the velocity it multiplies is half a step behind. It leaves the catenary
        law, the step's longest chain of dependent operations, to the next step's warm start
        alone (a CPU run about 1.2 times faster, docs/performance.md)."""
        fd = cable_damping(c, l, dv, beta, axial_damping)
        for it in range(newton_iters):
            df = flex_solve(c, l - vec3(c[0], c[1], c[2]))
            # a cable cannot push: never let one step flip the end force (squares: no roots unless capped)
            if wp.dot(df, df) > dtype(0.25) * wp.dot(f, f):
                T = wp.length(f)
                step = wp.length(df)
                if step > half * T:
                    df = df * (half * T / step)
            f = f + df
            if keep_flex != 0 or it + 1 < newton_iters:
                c = flexibility(f, le, ea, we)
        return f, c, fd

    @wp.func
    def cable_weight(w: dtype, l0: dtype):
        """A cable's weight w l0 (N), which its node J carries less (`cable_node_forces`)."""
        return w * l0

    @wp.func
    def cable_node_forces(ft: vec3, weight: dtype):
        """A cable's forces on its nodes I and J from its end force at I with damping, ft, and
        its weight w l0: the element's equilibrium (J carries ft less the weight)."""
        return -ft, ft - vec3(zero, zero, weight)

    @wp.func
    def bending_shear(a: vec3, qp: vec3, q: vec3, qn: vec3):
        """A cable's bending shear (+ on node I, - on node J) from its row a = (a_p, a_e, a_n)
        of the bending law and the chords q of its previous element, itself and its next, each
        with beta times its end-velocity difference added: Rayleigh damping of a linear law
        (oclwarp/bending.py)."""
        return a[1] * q - a[0] * qp - a[2] * qn

    @wp.func
    def bending_chord(chord: vec3, du: vec3, dv: vec3, beta: dtype):
        """A neighbour's chord (reference chord plus its end-displacement difference du) with beta
        times its end-velocity difference dv: what `bending_shear` takes for it."""
        return chord + du + beta * dv

    @wp.func
    def bending_force(b: int, e: int, i: int, j: int, q: vec3, w: Wire, num: Numerics, s: State):
        """`bending_shear` of cable e (nodes i, j; q its chord plus beta times its velocity
        difference) of instance b, its neighbours' chords from state s; zero without bending."""
        if num.bending == 0:
            return vec3()
        ep = w.cable_neighbours[e, 0]
        en = w.cable_neighbours[e, 1]
        ip = w.cable_nodes[ep, 0]
        jn = w.cable_nodes[en, 1]
        qp = bending_chord(w.cable_chord[b, ep], s.u[b, i] - s.u[b, ip], s.v[b, i] - s.v[b, ip], num.beta)
        qn = bending_chord(w.cable_chord[b, en], s.u[b, jn] - s.u[b, j], s.v[b, jn] - s.v[b, j], num.beta)
        return bending_shear(w.cable_bending[e], qp, q, qn)

    @wp.func
    def cable_end_forces(f: vec3, c: flex_t, l: vec3, dv: vec3, sb: vec3, le: dtype, ea: dtype, we: dtype,
                         beta: dtype, newton_iters: int, axial_damping: int, keep_flex: int):
        """Cable element: its new end force at I and flexibility (the Newton's next warm start,
        where keep_flex: `cable_step`) and the forces it puts on its nodes I and J, damping and
        the bending shear sb included."""
        f, c, fd = cable_step(f, c, l, dv, le, ea, we, beta, newton_iters, axial_damping, keep_flex)
        fi, fj = cable_node_forces(f + fd - sb, cable_weight(we, le))
        return f, c, fi, fj

    @wp.func
    def owned_element(b: int, e: int, w: Wire, num: Numerics):
        """Element e of instance b (the cables, then the droppers; -1: none), as a thread that owns
        it keeps it in registers (kernels/fused.py, window.py): kind (0 none, 1 cable, 2 dropper),
        rest length, EA, weight per length, dropper stiffness, chord, and a cable's bending law's
        neighbour chords and stiffness (where the mesh bends)."""
        mc = w.cable_nodes.shape[0]
        kind = int(0)
        le = zero
        ea = zero
        we = zero
        kd = zero
        chord = vec3()
        chord_p = vec3()
        chord_n = vec3()
        bend = vec3()
        if e >= 0 and e < mc:
            kind = 1
            le = w.cable_l0[b, e]
            ea = w.cable_EA[e]
            we = w.cable_w[e]
            chord = w.cable_chord[b, e]
            if num.bending != 0:
                chord_p = w.cable_chord[b, w.cable_neighbours[e, 0]]
                chord_n = w.cable_chord[b, w.cable_neighbours[e, 1]]
                bend = w.cable_bending[e]
        elif e >= mc:
            kind = 2
            d = e - mc
            le = w.dropper_l0[b, d]
            kd = w.dropper_k[d]
            we = w.dropper_w[d]
            chord = w.dropper_chord[b, d]
        return kind, le, ea, we, kd, chord, chord_p, chord_n, bend

    @wp.func
    def owned_node(b: int, n: int, w: Wire):
        """Node n of instance b (-1: none) as a thread that owns it keeps it in registers: whether
        it moves, its inverse masses, dead load and contact-wire index (-1: not one)."""
        own = int(0)
        m_inv = vec3()
        load = vec3()
        cwi = int(-1)
        if n >= 0:
            if w.moving[n] != 0:
                own = 1
                m_inv = w.inv_mass[b, n]
                load = w.dead_load[n]
                cwi = w.cw_index[n]
        return own, m_inv, load, cwi

    @wp.func
    def dropper_tension(l: vec3, dv: vec3, k: dtype, l0: dtype, beta: dtype, bilateral: int):
        """A dropper's pull on contact wire I, toward messenger J (t n), damping included."""
        L = wp.length(l)
        n = l * (one / L)
        t = k * (L - l0)
        if t < zero and bilateral == 0:  # slack: a dropper carries no compression, and no damping force
            t = zero
        else:
            t = t + beta * k * wp.dot(n, dv)
        return t * n

    @wp.func
    def dropper_weight(w: dtype, l0: dtype):
        """The vertical load of half a dropper's weight, which each of its ends carries (N, < 0)."""
        return -half * w * l0

    @wp.func
    def dropper_node_forces(tn: vec3, weight: dtype):
        """A dropper's forces on its nodes I and J from its pull tn (`dropper_tension`) and the
        half weight of `dropper_weight`."""
        wt = vec3(zero, zero, weight)
        return tn + wt, -tn + wt

    @wp.func
    def dropper_end_forces(l: vec3, dv: vec3, k: dtype, l0: dtype, w: dtype, beta: dtype, bilateral: int):
        """Dropper (truss) from contact wire I to messenger J: forces on I and J."""
        fi, fj = dropper_node_forces(dropper_tension(l, dv, k, l0, beta, bilateral), dropper_weight(w, l0))
        return fi, fj

    @wp.func
    def slot_force(slot: int, g: vec3, weight: dtype, n_cables: int):
        """The force at end-force slot `slot` (2e: node I, 2e+1: node J of element e; cables
        first) of an element kept as one vector g (a cable's ft, a dropper's pull) and its
        weight term: what `cable_end_forces` or `dropper_end_forces` would have stored there,
        bit for bit."""
        fi = vec3()
        fj = vec3()
        if (slot >> 1) < n_cables:
            fi, fj = cable_node_forces(g, weight)
        else:
            fi, fj = dropper_node_forces(g, weight)
        if (slot & 1) == 1:
            return fj
        return fi

    @wp.func
    def contact_load(c: int, k: int, xi: dtype, fc: dtype):
        """Upward share of the contact force on contact-wire node c (k: element under the head).
        Selects, no branches: a node's loads of its slots then go out together (`contact_loads`)."""
        on = c >= 0 and k >= 0
        fz = wp.where(on and c == k, (one - xi) * fc, zero)
        fz = wp.where(on and c == k + 1, xi * fc, fz)
        return vec3(zero, zero, fz)

    @wp.func
    def train_size(rows: int, s: State):
        """Pantographs per instance: of the `rows` rows of a pantograph array, b P .. b P + P - 1
        are instance b's (leading first)."""
        return rows / s.active.shape[0]

    @wp.func
    def contact_loads(c: int, b: int, P: int, sc: Scratch):
        """Every pantograph's upward share on contact-wire node c (-1: not one; an index into
        cw_x, so a slot on another wire adds nothing) of instance b, slot by slot (P
        pantographs: `train_size`, found once per kernel, not per node: it divides). A
        pantograph's slots unrolled: their loads in one round trip."""
        F = vec3(zero, zero, zero)
        if c >= 0:
            for q in range(b * P, b * P + P):
                for j in range(wp.static(SLOTS)):
                    r = q * SLOTS + j
                    F = F + contact_load(c, sc.contact_element[r], sc.contact_xi[r], sc.contact_force[r])
        return F

    @wp.func
    def contact_range(b: int, P: int, sc: Scratch):
        """The contact-wire indices (into cw_x) that instance b's P heads load, lo .. hi (lo > hi:
        none): `contact_loads` gives every other node nothing, which a CPU layout's node loop
        then skips (the same sums, bit for bit: a node off them adds zeros)."""
        lo = int(2147483647)
        hi = int(-1)
        for q in range(b * P, b * P + P):
            for j in range(wp.static(SLOTS)):
                k = sc.contact_element[q * SLOTS + j]
                if k >= 0:
                    lo = wp.min(lo, k)
                    hi = wp.max(hi, k + 1)
        return lo, hi

    @wp.func
    def leapfrog(F: vec3, u: vec3, v: vec3, inv_mass: vec3, alpha: dtype, dt: dtype):
        """Central differences: v at half steps, mass-proportional damping on the lagged velocity.
        inv_mass per coordinate, zero where a support holds it (that coordinate never moves)."""
        vn = v + dt * (wp.cw_mul(inv_mass, F) - alpha * v)
        return u + dt * vn, vn

    @wp.func
    def cable_update(b: int, e: int, l: vec3, dv: vec3, sb: vec3, w: Wire, num: Numerics, s: State, o: State,
                     cached: int):
        """Cable e of instance b at chord l, end-velocity difference dv and bending shear sb: its
        new end force (and flexibility, where the state carries it: cached) from s to o, and the
        forces on its nodes I and J."""
        f = s.cable_force[b, e]
        c = flex_t()
        if cached != 0:
            c = s.cable_flex[b, e]
        else:
            c = flexibility(f, w.cable_l0[b, e], w.cable_EA[e], w.cable_w[e])
        f, c, fi, fj = cable_end_forces(f, c, l, dv, sb, w.cable_l0[b, e], w.cable_EA[e], w.cable_w[e], num.beta,
                                        num.newton_iters, num.axial_damping, cached)
        o.cable_force[b, e] = f
        if cached != 0:
            o.cable_flex[b, e] = c
        return fi, fj

    @wp.func
    def element_force(b: int, e: int, w: Wire, num: Numerics, s: State, o: State, cached: int):
        """Nodes I, J of element e (cables 0 .. mc-1, then the droppers) of instance b and its
        forces on them, from state s; the cable's new end force goes to o. cached: the state
        carries each cable's flexibility (State.cable_flex), else it is evaluated from the warm
        start."""
        mc = w.cable_nodes.shape[0]
        i = int(0)
        j = int(0)
        fi = vec3()
        fj = vec3()
        if e < mc:
            i = w.cable_nodes[e, 0]
            j = w.cable_nodes[e, 1]
            l = w.cable_chord[b, e] + (s.u[b, j] - s.u[b, i])
            dv = s.v[b, j] - s.v[b, i]
            fi, fj = cable_update(b, e, l, dv, bending_force(b, e, i, j, l + num.beta * dv, w, num, s), w, num, s, o,
                                  cached)
        else:
            d = e - mc
            i = w.dropper_nodes[d, 0]
            j = w.dropper_nodes[d, 1]
            fi, fj = dropper_end_forces(w.dropper_chord[b, d] + (s.u[b, j] - s.u[b, i]), s.v[b, j] - s.v[b, i],
                                        w.dropper_k[d], w.dropper_l0[b, d], w.dropper_w[d], num.beta, num.bilateral)
        return i, j, fi, fj

    @wp.func
    def store_end_forces(b: int, e: int, w: Wire, num: Numerics, s: State, o: State, sc: Scratch, cached: int):
        """`element_force` of element e into its end-force slots, I at 2e and J at 2e+1, for the
        nodes to gather (`gathered_force`)."""
        i, j, fi, fj = element_force(b, e, w, num, s, o, cached)
        sc.end_force[b, 2 * e] = fi
        sc.end_force[b, 2 * e + 1] = fj

    @wp.func
    def gathered_force(b: int, i: int, w: Wire, sc: Scratch):
        """Dead load and end forces on node i of instance b, in slot order (the CSR incidence)."""
        F = w.dead_load[i]
        for q in range(w.incidence_start[i], w.incidence_start[i + 1]):
            F = F + sc.end_force[b, w.incidence[q]]
        return F

    @wp.func
    def runaway(u: vec3, num: Numerics):
        """Whether a node displaced by u has diverged (also true for NaN); squares, no root."""
        return not (wp.dot(u, u) < num.max_displacement * num.max_displacement)

    @wp.func
    def node_advance(b: int, i: int, F: vec3, w: Wire, num: Numerics, dt: dtype, s: State, o: State):
        """Moving node i of instance b under F, every load on it, the contact's included (s to o;
        o may be s)."""
        un, vn = leapfrog(F, s.u[b, i], s.v[b, i], w.inv_mass[b, i], num.alpha, dt)
        o.v[b, i] = vn
        o.u[b, i] = un
        if runaway(un, num):
            s.blown[b] = 1

    @wp.func
    def node_update(b: int, i: int, P: int, F: vec3, w: Wire, num: Numerics, dt: dtype, s: State, o: State,
                    sc: Scratch):
        """Update node i of instance b (P pantographs) under F, its dead load and end forces
        (s to o; o may be s)."""
        if w.moving[i] == 0:
            return
        node_advance(b, i, F + contact_loads(w.cw_index[i], b, P, sc), w, num, dt, s, o)

    @wp.kernel(module="unique", module_options=OPTIONS)
    def eval_elements(w: Wire, num: Numerics, s: State, o: State, sc: Scratch):
        # one launch for both element kinds, dim (B, elements)
        b, e = wp.tid()
        if s.active[b] == 0:
            return
        store_end_forces(b, e, w, num, s, o, sc, 0)

    @wp.kernel(module="unique", module_options=OPTIONS)
    def init_flex(w: Wire, s: State):
        # the flexibility at each cable's warm start, for kernels that carry it (dim (B, mc))
        b, e = wp.tid()
        s.cable_flex[b, e] = flexibility(s.cable_force[b, e], w.cable_l0[b, e], w.cable_EA[e], w.cable_w[e])

    @wp.kernel(module="unique", module_options=OPTIONS)
    def integrate_nodes(w: Wire, num: Numerics, dt: dtype, P: int, s: State, o: State, sc: Scratch):
        # dim (B, nodes); P: pantographs per instance, from the host (`train_size` divides)
        b, i = wp.tid()
        if s.active[b] == 0 or w.moving[i] == 0:  # no gather for a held node
            return
        node_update(b, i, P, gathered_force(b, i, w, sc), w, num, dt, s, o, sc)

    return dict(api, owned_element=owned_element, owned_node=owned_node, flexibility=flexibility, cable_step=cable_step, cable_weight=cable_weight,
                cable_end_forces=cable_end_forces, bending_shear=bending_shear, bending_chord=bending_chord,
                bending_force=bending_force, cable_update=cable_update,
                dropper_end_forces=dropper_end_forces, dropper_tension=dropper_tension, dropper_weight=dropper_weight,
                slot_force=slot_force, cable_damping=cable_damping, contact_load=contact_load, train_size=train_size, contact_loads=contact_loads, contact_range=contact_range, leapfrog=leapfrog, runaway=runaway, element_force=element_force, store_end_forces=store_end_forces, gathered_force=gathered_force,
                node_update=node_update, node_advance=node_advance,
                eval_elements=eval_elements, init_flex=init_flex, integrate_nodes=integrate_nodes)
