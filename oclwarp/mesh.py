"""The one finite-element mesh of the static (TCUD) and the dynamic stage.

Node order: contact-wire nodes by x (anchors included), then messenger nodes at the same
x stations, then the steady-arm hinges. Wire nodes sit at every wire end, support and dropper
station; each interval between stations is split into equal elements no longer than
`max_element_length_m`. Droppers are trusses (contact-wire node I, messenger node J);
steady arms are cable elements (hinge I, registration node J).

Two views of the supports: `status` is the TCUD one (which coordinates are prescribed, which
equations kept); `held` is the static and dynamic one (which coordinates a support holds).
They differ where a support is free to move but its design position is known: the messenger
at a swinging cantilever and a wire end on a balance weight are prescribed in x during TCUD
(their x equilibrium kept) and free along the track afterwards.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from . import bending
from .model import GRAVITY, Catenary

class Status(IntEnum):
    """Status of a nodal coordinate in the TCUD system (docs/model.md)."""

    FREE = 0  # unknown coordinate, equilibrium equation kept
    PRESCRIBED = 1  # design value, equilibrium equation kept (an unstrained length takes its place)
    HINGE = 2  # unknown coordinate, no equation (support reaction): steady-arm hinge height
    FIXED = 3  # design value, no equation (support reaction)


FREE, PRESCRIBED, HINGE, FIXED = Status.FREE, Status.PRESCRIBED, Status.HINGE, Status.FIXED


class CableGroup(IntEnum):
    CONTACT_WIRE = 0
    MESSENGER = 1
    STEADY_ARM = 2
    STITCH_WIRE = 3


CONTACT_WIRE, MESSENGER, STEADY_ARM, STITCH_WIRE = (CableGroup.CONTACT_WIRE, CableGroup.MESSENGER,
                                                    CableGroup.STEADY_ARM, CableGroup.STITCH_WIRE)


class StationKind(IntEnum):
    WIRE_END = 0
    SUPPORT = 1
    DROPPER = 2
    STITCH_CLAMP = 3  # a stitch wire's end on the messenger


@dataclass(frozen=True)
class Station:
    """An x where both wires have a node: a wire end, a support (index from 0), a dropper (span
    and dropper, from 1; span 0 and spans + 1 for the stitch droppers beyond the end supports)
    or a stitch wire's clamp on the messenger (the support's index)."""

    x_m: float
    kind: StationKind
    span: int = -1  # the support's index for a support or a stitch clamp
    dropper: int = -1
    stitch: bool = False  # a dropper that hangs from a stitch wire


@dataclass(frozen=True)
class Mesh:
    catenary: Catenary
    X_design: np.ndarray  # (n, 3) design geometry: the TCUD start
    status: np.ndarray  # (n, 3) FREE / PRESCRIBED / HINGE / FIXED: the TCUD view
    held: np.ndarray  # (n, 3) bool: coordinates a support holds in the static and dynamic stages
    end_load: np.ndarray  # (n, 3) N, the balance weights' constant pull at the wire ends
    end_mass: np.ndarray  # (n,) kg, the balance weights' mass reflected to the wire ends (no weight)
    contact_wire_nodes: np.ndarray  # (nc,) every tension section's contact wire by x, one after the other
    messenger_nodes: np.ndarray  # (nc,) same stations
    stitch_nodes: np.ndarray  # (k,) every stitch wire's own nodes (its ends are messenger nodes), by support
    cable_nodes: np.ndarray  # (mc, 2) I, J
    cable_EA: np.ndarray  # (mc,) N
    cable_w: np.ndarray  # (mc,) weight per unstrained length, N/m
    cable_group: np.ndarray  # (mc,) CONTACT_WIRE / MESSENGER / STEADY_ARM
    cable_tension_guess: np.ndarray  # (mc,) N, for the first unstrained lengths
    dropper_nodes: np.ndarray  # (md, 2) contact-wire node I, messenger node J
    dropper_k: np.ndarray  # (md,) N/m
    dropper_w: np.ndarray  # (md,) weight per unstrained length, N/m (lumped half at each end)
    dropper_span: np.ndarray  # (md,) 1-based
    dropper_index: np.ndarray  # (md,) 1-based
    clamp_mass: np.ndarray  # (n,) kg, lumped
    support_x: np.ndarray  # (ns,)
    support_node: np.ndarray  # (ns,) registration node on the contact wire
    support_arm: np.ndarray  # (ns,) cable index of the steady arm
    tension_cable: np.ndarray  # (k,) first element of each wire anchored at both ends (Eq. 9 at its node I)
    tension_value: np.ndarray  # (k,) N
    cable_neighbours: np.ndarray  # (mc, 2) previous and next element of the same wire (itself at an end)
    cable_bending: np.ndarray  # (mc, 3) the element's row of the bending law (oclwarp/bending.py), zeros: none
    contact_wire_start: np.ndarray  # (W + 1,) where each contact wire starts in contact_wire_nodes (W sections)
    support_index: np.ndarray  # (ns entries,) the line's support of each entry of support_x, support_node

    @property
    def contact_wires(self) -> list:
        """The node ids of each tension section's contact wire, by x."""
        s = self.contact_wire_start
        return [self.contact_wire_nodes[a:b] for a, b in zip(s[:-1], s[1:])]

    @property
    def messengers(self) -> list:
        """The node ids of each tension section's messenger (at its contact wire's stations)."""
        s = self.contact_wire_start
        return [self.messenger_nodes[a:b] for a, b in zip(s[:-1], s[1:])]

    def registration(self, support: int) -> int:
        """The registration node at the line's support `support` of the contact wire a pantograph
        works on there (of several sections' at an overlap's support, the lowest)."""
        entries = np.flatnonzero(self.support_index == support)
        return int(self.support_node[entries[np.argmin(self.X_design[self.support_node[entries], 2])]])

    def working_wire(self, x_m: float, X=None) -> np.ndarray:
        """The contact wire a pantograph at x touches first: of the wires over x, the lowest at x
        (in X, the design by default)."""
        X = self.X_design if X is None else X
        best, low = None, np.inf
        for nodes in self.contact_wires:
            xs = self.X_design[nodes, 0]
            if xs[0] < x_m < xs[-1]:
                z = np.interp(x_m, xs, X[nodes, 2])
                if z < low:
                    best, low = nodes, z
        return self.contact_wires[0] if best is None else best

    @property
    def has_bending(self) -> bool:
        return bending.any_bending(self.cable_bending)

    @functools.cached_property
    def bending_node_matrix(self):
        """C^T H C of one coordinate (n x n, sparse, `bending.node_matrix`)."""
        return bending.node_matrix(self.cable_bending, self.cable_neighbours, self.cable_nodes, self.n_nodes)

    @functools.cached_property
    def bending_stiffness(self):
        """C^T H C over all coordinates (3n x 3n, sparse): the bending forces are minus it times X."""
        return bending.stiffness(self.bending_node_matrix)

    @property
    def n_nodes(self) -> int:
        return self.X_design.shape[0]

    @property
    def n_cables(self) -> int:
        return self.cable_nodes.shape[0]

    @property
    def n_droppers(self) -> int:
        return self.dropper_nodes.shape[0]

    @property
    def free_nodes(self) -> np.ndarray:
        """Nodes with at least one coordinate that moves in the static and dynamic stages."""
        return np.flatnonzero(~np.all(self.held, axis=1))

    @property
    def free_dofs(self) -> np.ndarray:
        """Flat indices (3 node + coordinate) of the coordinates that move."""
        return np.flatnonzero(~self.held.ravel())

    def dropper_element(self, span: int, index: int) -> int:
        hit = np.flatnonzero((self.dropper_span == span) & (self.dropper_index == index))
        return int(hit[0])


def _stations(c: Catenary) -> list[Station]:
    """Wire ends, supports, droppers and stitch clamps, by x. A stitch wire sits at every
    support; beyond the end supports its outer half runs over the anchor span, and its droppers
    there are numbered in span 0 and span spans + 1."""
    st = [Station(-c.anchor_offset_m, StationKind.WIRE_END), Station(c.length_m + c.anchor_offset_m, StationKind.WIRE_END)]
    st += [Station(c.support_x(s), StationKind.SUPPORT, s) for s in range(c.spans + 1)]
    st += [Station(x, StationKind.DROPPER, span, i, hang)
           for span in range(1, c.spans + 1) for i, (x, _, hang, _) in enumerate(c.line.droppers[span - 1], start=1)]
    if c.stitch.present:
        half = 0.5 * c.stitch.length_m
        st += [Station(c.support_x(s) + side * half, StationKind.STITCH_CLAMP, s)
               for s in range(c.spans + 1) for side in (-1, 1)]
        offsets = c.stitch.dropper_offsets_m
        st += [Station(-o, StationKind.DROPPER, 0, len(offsets) - k, True) for k, o in enumerate(offsets)]
        st += [Station(c.length_m + o, StationKind.DROPPER, c.spans + 1, k + 1, True) for k, o in enumerate(offsets)]
    return sorted(st, key=lambda t: t.x_m)


def registration_load(c: Catenary, X, status, cw, reg, clamp):
    """Pull-off and vertical load a steady arm must carry, from the design geometry.

    Straight wire between the nearest height-prescribed neighbours: a start for the hinge
    height and arm length, so that TCUD's Newton begins close to the stiff arm's solution.
    cw: one contact wire's nodes by x (increasing ids), reg: registration nodes on it."""
    T, w = c.contact_wire.tension_N, c.contact_wire.weight_N_per_m
    held = np.flatnonzero(status[cw, 2] != FREE)  # positions along cw of the nodes with known height
    ypin = np.flatnonzero(status[cw, 1] != FREE)
    pull, lift = np.zeros(len(reg)), np.zeros(len(reg))
    for k, node in enumerate(reg):
        at = int(np.searchsorted(cw, node))  # the node's position along the wire
        for pins, out, comp in ((held, lift, 2), (ypin, pull, 1)):
            j = int(np.searchsorted(pins, at))
            left, right = cw[pins[j - 1]], cw[pins[j + 1]]
            kink = ((X[node, comp] - X[left, comp]) / (X[node, 0] - X[left, 0])
                    + (X[node, comp] - X[right, comp]) / (X[right, 0] - X[node, 0]))
            out[k] = T * kink * (np.sign(X[node, 1]) if comp == 1 and X[node, 1] != 0 else 1.0)
        lift[k] += w * 0.5 * (X[cw[held[np.searchsorted(held, at) + 1]], 0]
                              - X[cw[held[np.searchsorted(held, at) - 1]], 0]) + GRAVITY * clamp[node]
    lift += 0.5 * c.steady_arm.mass_kg * GRAVITY
    return np.maximum(pull, 1.0), lift


def build_mesh(c: Catenary, max_element_length_m: float | None = None) -> Mesh:
    """The mesh of the line: of each tension section (`Catenary.section_catenary`), one after
    the other, on a line of several."""
    h = c.max_element_length_m if max_element_length_m is None else max_element_length_m
    if len(c.sections) == 1:
        return _section_mesh(c, h)
    return _merged(c, [(_section_mesh(c.section_catenary(s.index), h), s) for s in c.sections])


def _merged(c: Catenary, parts) -> Mesh:
    """Independent tension sections in one mesh: each one's nodes and elements after the ones
    before, moved to its place along the line; droppers numbered in the line's spans (over an
    overlap the earlier section's first)."""
    cat = lambda xs: np.concatenate(xs)  # noqa: E731
    n_off = np.cumsum([0] + [m.n_nodes for m, _ in parts])
    e_off = np.cumsum([0] + [m.n_cables for m, _ in parts])
    X = []
    spans, index = [], []
    for m, sec in parts:
        Xs = m.X_design.copy()
        Xs[:, 0] += c.support_x(sec.first)
        X.append(Xs)
        for sp, di in zip(m.dropper_span, m.dropper_index):
            if 1 <= sp <= sec.last - sec.first:
                spans.append(sec.first + int(sp))
            else:  # a stitch dropper beyond the section's end support: no defect there
                spans.append(0 if sp == 0 else c.spans + 1)
            index.append(int(di))
    # renumber over the overlaps: in a span that an earlier section covers too, on from its droppers
    spans, index = np.asarray(spans), np.asarray(index)
    before, k = {}, 0  # droppers of earlier sections in each span
    for m, sec in parts:
        mine = slice(k, k + m.n_droppers)
        for g in range(sec.first + 1, sec.last + 1):
            here = np.flatnonzero(spans[mine] == g) + k
            index[here] += before.get(g, 0)
            before[g] = before.get(g, 0) + here.size
        k += m.n_droppers
    off_nodes = lambda name: cat([getattr(m, name) + no for (m, _), no in zip(parts, n_off)])  # noqa: E731
    return Mesh(
        catenary=c, X_design=cat(X), status=cat([m.status for m, _ in parts]), held=cat([m.held for m, _ in parts]),
        end_load=cat([m.end_load for m, _ in parts]), end_mass=cat([m.end_mass for m, _ in parts]),
        contact_wire_nodes=off_nodes("contact_wire_nodes"), messenger_nodes=off_nodes("messenger_nodes"),
        stitch_nodes=off_nodes("stitch_nodes"), cable_nodes=off_nodes("cable_nodes"),
        cable_EA=cat([m.cable_EA for m, _ in parts]), cable_w=cat([m.cable_w for m, _ in parts]),
        cable_group=cat([m.cable_group for m, _ in parts]),
        cable_tension_guess=cat([m.cable_tension_guess for m, _ in parts]),
        dropper_nodes=off_nodes("dropper_nodes"), dropper_k=cat([m.dropper_k for m, _ in parts]),
        dropper_w=cat([m.dropper_w for m, _ in parts]), dropper_span=spans, dropper_index=index,
        clamp_mass=cat([m.clamp_mass for m, _ in parts]),
        support_x=cat([m.support_x + c.support_x(s.first) for m, s in parts]), support_node=off_nodes("support_node"),
        support_arm=cat([m.support_arm + eo for (m, _), eo in zip(parts, e_off)]),
        tension_cable=cat([m.tension_cable + eo for (m, _), eo in zip(parts, e_off)]),
        tension_value=cat([m.tension_value for m, _ in parts]),
        cable_neighbours=cat([m.cable_neighbours + eo for (m, _), eo in zip(parts, e_off)]).astype(np.int32),
        cable_bending=cat([m.cable_bending for m, _ in parts]),
        contact_wire_start=np.cumsum([0] + [m.contact_wire_nodes.size for m, _ in parts]),
        support_index=cat([m.support_index + s.first for m, s in parts]),
    )


def _section_mesh(c: Catenary, h: float) -> Mesh:
    """The mesh of one tension section."""
    st = _stations(c)
    xs, key = [], []  # node x, station (or None for subdivision nodes)
    for a, b in zip(st[:-1], st[1:]):
        n = max(1, math.ceil((b.x_m - a.x_m) / h - 1e-9))
        xs.extend(a.x_m + (b.x_m - a.x_m) * np.arange(n) / n)
        key.extend([a] + [None] * (n - 1))
    xs.append(st[-1].x_m)
    key.append(st[-1])
    xs = np.asarray(xs)
    nc = xs.size
    line = c.line
    ns = c.spans + 1

    # design contact wire: stagger linear between supports, the design heights linear between
    # supports and droppers (the end supports' beyond them)
    sx = np.asarray(line.support_x)
    y_cw = np.interp(xs, sx, line.support_stagger)
    # the messenger over the contact wire in plan, scaled by messenger_stagger_m / stagger_m (1: vertical droppers)
    y_m = y_cw * (c.messenger_stagger_m / c.stagger_m if c.stagger_m > 0 else 0.0)
    pts = sorted([(x, z) for x, z in zip(sx, line.support_height)]
                 + [(x, z) for span in line.droppers for x, z, _, _ in span])
    z_cw = np.interp(xs, [p[0] for p in pts], [p[1] for p in pts])
    # messenger start: in each span a parabola below the chord of its supports carrying both wires' weight
    top = np.asarray(line.support_height) + np.asarray(line.support_encumbrance)
    sp = np.clip(np.searchsorted(sx, xs, side="right") - 1, 0, ns - 2)  # the span of each node
    L = sx[sp + 1] - sx[sp]
    xi = np.clip((xs - sx[sp]) / L, 0.0, 1.0)
    sag_m = (c.contact_wire.weight_N_per_m + c.messenger.weight_N_per_m) * L**2 / (8 * c.messenger.tension_N)
    z_m = (1.0 - xi) * top[sp] + xi * top[sp + 1] - 4.0 * sag_m * xi * (1.0 - xi)

    cw = np.arange(nc)
    ms = nc + np.arange(nc)
    hinges = 2 * nc + np.arange(ns)
    stitch_runs = _stitch_runs(c, key)  # per stitch wire: the grid indices of its own nodes
    st_nodes = 2 * nc + ns + np.arange(sum(len(r) for r in stitch_runs))
    st_of = dict(zip(np.concatenate(stitch_runs + [np.zeros(0, int)]).tolist(), st_nodes.tolist()))
    n = 2 * nc + ns + st_nodes.size
    X = np.zeros((n, 3))
    X[cw] = np.stack([xs, y_cw, z_cw], axis=1)
    X[ms] = np.stack([xs, y_m, z_m], axis=1)
    status = np.full((n, 3), FREE, dtype=np.int8)
    status[cw, 0] = PRESCRIBED
    status[ms, 0] = PRESCRIBED
    status[st_nodes, 0] = PRESCRIBED
    for wire in (cw, ms):
        for end in (0, nc - 1):
            status[wire[end]] = FIXED

    clamp = np.zeros(n)
    dnodes, dspan, didx = [], [], []
    sup_node = np.zeros(ns, dtype=int)
    for k, t in enumerate(key):
        if t is None:
            continue
        if t.kind == StationKind.DROPPER:  # contact wire height prescribed, clamps lumped
            upper = st_of[k] if t.stitch else ms[k]
            status[cw[k], 2] = PRESCRIBED
            dnodes.append((cw[k], upper))
            dspan.append(t.span)
            didx.append(t.dropper)
            clamp[cw[k]] += c.dropper.contact_clamp_kg
            clamp[upper] += c.dropper.messenger_clamp_kg
        elif t.kind == StationKind.SUPPORT:  # registration point by the steady arm, messenger held in y, z
            status[cw[k], 1:] = PRESCRIBED
            status[ms[k], 1:] = FIXED
            sup_node[t.span] = k
        elif t.kind == StationKind.STITCH_CLAMP:
            clamp[ms[k]] += c.stitch.clamp_kg
    stitch_el = _stitch_geometry(c, X, ms, stitch_runs, st_of)
    held = (status == FIXED) | (status == HINGE)  # wire nodes; the hinges are set below
    if c.messenger_support == "fixed":
        held[ms[sup_node], 0] = True
    end_load, end_mass, tension_wires = _wire_ends(c, status, held, cw, ms, sup_node)

    arm = c.steady_arm
    arm_w = arm.mass_kg * GRAVITY / arm.length_m
    reg = cw[sup_node]
    pull_N, lift_N = registration_load(c, X, status, cw, reg, clamp)
    pull = np.where(X[reg, 1] >= 0.0, 1.0, -1.0)  # the arm pulls away from the track centre
    X[hinges] = np.stack([X[reg, 0], X[reg, 1] + pull * arm.length_m,
                          X[reg, 2] + arm.length_m * lift_N / pull_N], axis=1)
    status[hinges] = FIXED
    status[hinges, 2] = HINGE
    held[hinges] = True

    cw_el = np.stack([cw[:-1], cw[1:]], axis=1)
    ms_el = np.stack([ms[:-1], ms[1:]], axis=1)
    arm_el = np.stack([hinges, cw[sup_node]], axis=1)
    cable_nodes = np.concatenate([cw_el, ms_el, arm_el, stitch_el.reshape(-1, 2)])
    m_w, a_w, s_w = nc - 1, ns, len(stitch_el)
    st = c.stitch
    group = np.concatenate([np.full(m_w, CONTACT_WIRE), np.full(m_w, MESSENGER), np.full(a_w, STEADY_ARM),
                            np.full(s_w, STITCH_WIRE)])
    EA = np.concatenate([np.full(m_w, c.contact_wire.axial_rigidity_N), np.full(m_w, c.messenger.axial_rigidity_N),
                         np.full(a_w, arm.axial_rigidity_N), np.full(s_w, st.axial_rigidity_N)])
    w = np.concatenate([np.full(m_w, c.contact_wire.weight_N_per_m), np.full(m_w, c.messenger.weight_N_per_m),
                        np.full(a_w, arm_w), np.full(s_w, st.linear_mass_kg_per_m * GRAVITY)])
    T_guess = np.concatenate([np.full(m_w, c.contact_wire.tension_N), np.full(m_w, c.messenger.tension_N),
                              np.hypot(pull_N, lift_N), np.full(s_w, st.tension_N)])
    dn = np.asarray(dnodes, dtype=int).reshape(-1, 2)
    first = {CONTACT_WIRE: 0, MESSENGER: m_w}
    h = np.linalg.norm(X[cable_nodes[:, 1]] - X[cable_nodes[:, 0]], axis=1)  # the bending law's reference lengths
    stitch_first = 2 * m_w + a_w + np.concatenate([[0], np.cumsum([len(r) + 1 for r in stitch_runs])]).astype(int)
    runs = [(0, m_w, c.contact_wire.bending_stiffness_N_m2), (m_w, 2 * m_w, c.messenger.bending_stiffness_N_m2)]
    runs += [(a, b, st.bending_stiffness_N_m2) for a, b in zip(stitch_first[:-1], stitch_first[1:])]
    neighbours, bend = bending.coefficients(h, runs)
    return Mesh(
        catenary=c, X_design=X, status=status, held=held, end_load=end_load, end_mass=end_mass,
        contact_wire_nodes=cw, messenger_nodes=ms, stitch_nodes=st_nodes,
        cable_nodes=cable_nodes, cable_EA=EA, cable_w=w, cable_group=group, cable_tension_guess=T_guess,
        dropper_nodes=dn, dropper_k=np.full(len(dn), c.dropper.stiffness_N_per_m),
        dropper_w=np.full(len(dn), c.dropper.linear_mass_kg_per_m * GRAVITY),
        dropper_span=np.asarray(dspan, dtype=int), dropper_index=np.asarray(didx, dtype=int),
        clamp_mass=clamp, support_x=sx, support_node=cw[sup_node],
        support_arm=2 * m_w + np.arange(ns),
        # Eq. (9) at the first element of each wire anchored at both ends and of each stitch wire
        tension_cable=np.array([first[g] for g, _ in tension_wires] + list(stitch_first[:-1]), dtype=int),
        tension_value=np.array([T for _, T in tension_wires] + [st.tension_N] * len(stitch_runs), dtype=float),
        cable_neighbours=neighbours, cable_bending=bend, contact_wire_start=np.array([0, nc]),
        support_index=np.arange(ns),
    )


def _stitch_runs(c: Catenary, key) -> list:
    """Per support, the grid indices strictly between its stitch wire's two clamps: the stitch
    wire's own nodes (none without a stitch wire)."""
    if not c.stitch.present:
        return []
    clamps = [k for k, t in enumerate(key) if t is not None and t.kind == StationKind.STITCH_CLAMP]
    return [np.arange(a + 1, b) for a, b in zip(clamps[0::2], clamps[1::2])]


def _stitch_geometry(c: Catenary, X, ms, runs, st_of) -> np.ndarray:
    """The stitch wires' design positions (set in X) and elements (clamp, own nodes, clamp).
    Start of TCUD: in plan under the messenger, a parabola below the chord of its clamps that
    carries its own weight and its droppers' share of the contact wire's."""
    elements = []
    st = c.stitch
    for run in runs:
        a, b = ms[run[0] - 1], ms[run[-1] + 1]
        nodes = np.array([st_of[k] for k in run])
        t = (X[ms[run], 0] - X[a, 0]) / (X[b, 0] - X[a, 0])
        load = st.linear_mass_kg_per_m * GRAVITY + (2 * len(st.dropper_offsets_m) * c.dropper_interval_m
                                                    * c.contact_wire.weight_N_per_m / st.length_m)
        sag = load * st.length_m**2 / (8.0 * st.tension_N)
        X[nodes] = X[ms[run]]
        X[nodes, 2] = (1 - t) * X[a, 2] + t * X[b, 2] - 4.0 * sag * t * (1 - t)
        chain = np.concatenate([[a], nodes, [b]])
        elements.append(np.stack([chain[:-1], chain[1:]], axis=1))
    return np.concatenate(elements) if elements else np.zeros((0, 2), dtype=int)


def _wire_ends(c: Catenary, status, held, cw, ms, sup_node):
    """Anchors and balance weights at the four wire ends (status and held are set in place).

    A balance weight holds its end at its height and lateral position and pulls along the
    track with the wire's design tension: TCUD prescribes the end's x and keeps its x
    equilibrium, which then sets the tension; afterwards the end slides freely in x, carrying
    the weight's mass reflected through the pulleys, T / (g ratio^3). A wire anchored at both
    ends gets its tension from Eq. (9) at the first anchor instead. A wire with weights at both
    ends is held in x at its middle support (the midpoint anchor), else it could slide."""
    n = status.shape[0]
    end_load, end_mass = np.zeros((n, 3)), np.zeros(n)
    tension_wires = []
    mid = sup_node[len(sup_node) // 2]
    for group, nodes, ends, wire in ((CONTACT_WIRE, cw, c.contact_wire_ends, c.contact_wire),
                                     (MESSENGER, ms, c.messenger_ends, c.messenger)):
        weighted = [k for k, kind in zip((0, len(nodes) - 1), ends) if kind == "weight"]
        for k in weighted:
            status[nodes[k], 0] = PRESCRIBED
            held[nodes[k], 0] = False
            end_load[nodes[k], 0] = -wire.tension_N if k == 0 else wire.tension_N
            end_mass[nodes[k]] = wire.tension_N / (GRAVITY * c.tensioner_ratio**3)
        if not weighted:
            tension_wires.append((group, wire.tension_N))
        elif len(weighted) == 2:
            status[nodes[mid], 0] = FIXED
            held[nodes[mid], 0] = True
    return end_load, end_mass, tension_wires
