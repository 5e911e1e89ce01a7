"""Batched explicit dynamics of pantograph and overhead contact line on Warp (CPU or CUDA).

The texture follows Newton's split: `BatchModel.build` turns TCUD shapes into flat device
arrays (topology shared, one row per instance), a `BatchState` holds what changes in time, and
`ExplicitSolver.step(state_in, state_out, dt)` advances every instance by one central-difference
step (in place allowed). `run_batch` strings steps into samples and chunks (one fused launch a
sample, or the three-launch steps captured as a CUDA graph on the GPU) and streams the samples
back to the host; `EngineOptions` holds its knobs and test hooks.

State precision: displacements u from each instance's own TCUD configuration and per-element
reference chords, so float32 keeps sub-millimetre accuracy over a kilometre-long section.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from oclwarp.kernels import fused, interface, ocl, pantograph as pk, resident, window

from . import elements as el
from .equilibrium import dead_load, node_masses
from .mesh import Mesh
from .errors import OptionError
from .model import Pantograph
from .pool import usable_cores

log = logging.getLogger("oclwarp.engine")

MAX_DISPLACEMENT_M = 2.0  # a node further than this from its TCUD position: diverged
MAX_FORCE_N = 1.0e5  # a contact force above this: diverged


def _dtype(precision: int):
    if precision not in (32, 64):
        raise OptionError(f"precision {precision} is out of range: allowed 32 or 64", field="precision")
    return wp.float32 if precision == 32 else wp.float64


def pantograph_rows(struct, trains, frame_rest, set_force, x_start, speed) -> np.ndarray:
    """One kernels.interface.Pantograph row per pantograph (row b P + q: pantograph q of
    instance b), as a numpy record array. trains: B tuples of P model.Pantograph; frame_rest,
    set_force, x_start: (B, P); speed: (B,)."""
    P = len(trains[0])
    rows = np.zeros(len(trains) * P, dtype=struct.numpy_dtype())
    for b, train in enumerate(trains):
        for q, p in enumerate(train):
            rows[b * P + q] = (p.lower_frame_mass_kg, p.upper_frame_mass_kg, p.head_mass_kg,
                               p.lower_frame_stiffness_N_per_m, p.upper_frame_stiffness_N_per_m,
                               p.head_stiffness_N_per_m, p.lower_frame_damping_N_s_per_m,
                               p.upper_frame_damping_N_s_per_m, p.head_damping_N_s_per_m, p.contact_stiffness_N_per_m,
                               frame_rest[b, q], set_force[b, q], x_start[b, q], speed[b])
    return rows


def _pantograph_omega(p: Pantograph, kc: float) -> float:
    """Gershgorin bound on the pantograph's own highest circular frequency."""
    m1, m2, m3 = p.lower_frame_mass_kg, p.upper_frame_mass_kg, p.head_mass_kg
    k1, k2, k3 = p.lower_frame_stiffness_N_per_m, p.upper_frame_stiffness_N_per_m, p.head_stiffness_N_per_m
    return math.sqrt(max(2 * (k1 + k2) / m1, 2 * (k2 + k3) / m2, (2 * k3 + 2 * kc) / m3))


def _omega_bound(mesh: Mesh, m: np.ndarray, rho_cable: np.ndarray, kc: float) -> float:
    """Gershgorin bound on omega of M^-1 K: each element adds twice its largest stiffness
    eigenvalue to both its nodes, the bending law its row sums; the contact spring acts on
    the contact wire."""
    lam = np.zeros(mesh.n_nodes)
    if mesh.has_bending:
        lam += np.asarray(abs(mesh.bending_node_matrix).sum(axis=1)).ravel()
    for nodes, rho in ((mesh.cable_nodes, rho_cable), (mesh.dropper_nodes, mesh.dropper_k)):
        np.add.at(lam, nodes[:, 0], 2.0 * rho)
        np.add.at(lam, nodes[:, 1], 2.0 * rho)
    lam[mesh.contact_wire_nodes] += 2.0 * kc
    moving = mesh.free_nodes
    return math.sqrt(float(np.max(lam[moving] / m[moving])))


def _damped_limit(omega: float, beta: float) -> float:
    """Critical step of central differences with stiffness damping (Belytschko):
    (2/omega) (sqrt(1 + xi^2) - xi), xi = beta omega / 2."""
    xi = 0.5 * beta * omega
    return 2.0 / omega * (math.sqrt(1.0 + xi * xi) - xi)


def stable_step(mesh: Mesh, shape, pantographs, beta: float, axial_damping: bool = False) -> tuple[float, float]:
    """Critical step of central differences with stiffness damping, and the bound on omega.

    omega from Gershgorin on M^-1 K (`_omega_bound`) with the pantograph's own springs. With
    axial_damping the whole tangent is damped and the damped limit of that omega holds; else
    only the transverse part (and the droppers) are damped: the step is the smaller of the
    undamped limit of the whole stiffness and the damped limit of the damped part's."""
    K, _ = el.cable_stiffness(shape.cable_force, shape.cable_l0, mesh.cable_EA, mesh.cable_w)
    m = node_masses(mesh, shape.cable_l0, shape.dropper_l0)
    kc = max(p.contact_stiffness_N_per_m for p in pantographs)
    w_panto = max(_pantograph_omega(p, kc) for p in pantographs)
    omega = max(_omega_bound(mesh, m, np.abs(np.linalg.eigvalsh(K)).max(axis=1), kc), w_panto)
    if axial_damping:
        return _damped_limit(omega, beta), omega
    l = shape.X[mesh.cable_nodes[:, 1]] - shape.X[mesh.cable_nodes[:, 0]]
    n = l / np.linalg.norm(l, axis=1)[:, None]
    P = np.eye(3) - n[:, :, None] * n[:, None, :]
    omega_t = max(_omega_bound(mesh, m, np.abs(np.linalg.eigvalsh(P @ K @ P)).max(axis=1), kc), w_panto)
    return min(2.0 / omega, _damped_limit(omega_t, beta)), omega


def _incidence(mesh: Mesh):
    """CSR node -> end-force slots (2e for node I, 2e+1 for node J; droppers after the cables)."""
    ends = np.concatenate([mesh.cable_nodes, mesh.dropper_nodes]).ravel()  # slot s acts on ends[s]
    order = np.argsort(ends, kind="stable")
    start = np.zeros(mesh.n_nodes + 1, dtype=np.int32)
    np.add.at(start, ends + 1, 1)
    return np.cumsum(start).astype(np.int32), order.astype(np.int32)


def _runs(owner: np.ndarray, threads: int) -> tuple:
    """Runs of consecutive indices of one owner, listed thread by thread in index order: (k, 2)
    int32 [lo, hi) and (threads + 1,) int32 each thread's first run."""
    starts = np.r_[0, np.flatnonzero(np.diff(owner)) + 1]
    stops = np.r_[starts[1:], len(owner)]
    order = np.argsort(owner[starts], kind="stable")
    runs = np.stack([starts[order], stops[order]], axis=1).astype(np.int32)
    first = np.searchsorted(owner[starts][order], np.arange(threads + 1)).astype(np.int32)
    return runs, first


def thread_shares(mesh: Mesh, threads: int) -> dict:
    """Each of `threads` host threads' share of one instance on the CPU (kernels/fused.py): a
    stretch of the line, cut where each holds as many elements (cables, then droppers; an
    element at its mid-point) as the others, with the nodes in it: both wires and their
    droppers together, so that a node's end forces come from its own thread's elements but at
    the cuts. As runs of consecutive elements and nodes (`_runs`): element_run, element_run_start,
    node_run, node_run_start; and shared_node, (n,) int32: 1 at each node on which the elements
    of more than one thread act (the nodes at the cuts), which gathers its end forces in slot
    order where every other one keeps a running sum."""
    ends = np.concatenate([mesh.cable_nodes, mesh.dropper_nodes])
    x = mesh.X_design[:, 0]
    xe = 0.5 * (x[ends[:, 0]] + x[ends[:, 1]])
    cuts = np.sort(xe)[(np.arange(1, threads) * len(xe)) // threads] if threads > 1 else np.zeros(0)
    owner_e = np.searchsorted(cuts, xe, side="right")
    owner_n = np.searchsorted(cuts, x, side="right")
    (er, es), (nr, ns) = _runs(owner_e, threads), _runs(owner_n, threads)
    lo = np.full(mesh.n_nodes, threads)
    hi = np.full(mesh.n_nodes, -1)
    np.minimum.at(lo, ends.ravel(), np.repeat(owner_e, 2))
    np.maximum.at(hi, ends.ravel(), np.repeat(owner_e, 2))
    return dict(element_run=er, element_run_start=es, node_run=nr, node_run_start=ns,
                shared_node=(hi > lo).astype(np.int32))


# the window kernel (kernels/window.py): steps a window takes at most between the blocks' barriers
# (9: the default mesh's sample, one window a sample; an H100 at 64 blocks 20.1-20.3 times real time
# against 18.8 in two windows of 5 and 4, docs/performance.md), and the hops beyond the window's
# reach that a block holds besides, so that the contact nodes the pantograph reads as the head moves
# on stay among those the window leaves exact
WINDOW_STEPS = 9
WINDOW_MARGIN = 2
WINDOW_MAX_PARTS = 1024  # blocks an instance may have (on CUDA no more than the SMs hold at once: `WindowKernel`)


def window_shared_bytes(block_dim: int, precision: int) -> int:
    """Shared memory of a window kernel's block: its nodes' displacements and velocities and two
    end forces a thread, vectors of 3, and the contact slots."""
    return 4 * block_dim * 3 * precision // 8 + 64


def bending_reach(mesh: Mesh) -> int:
    """Hops a node's news travels in one explicit step: 1 (an element reads its two nodes), 2
    where the bending law reads the neighbouring cables' nodes."""
    return 2 if mesh.has_bending else 1


_WINDOW_SHARES = {}  # (the mesh's digest, parts, steps, margin) -> `window_shares` with its own block


def mesh_digest(mesh: Mesh) -> str:
    """A digest of the mesh's nodes and connections (what `window_shares` reads)."""
    return hashlib.sha1(b"".join(np.ascontiguousarray(a).tobytes() for a in (
        mesh.X_design, mesh.cable_nodes, mesh.dropper_nodes, mesh.cable_neighbours))
        + bytes([mesh.has_bending])).hexdigest()


def window_shares(mesh: Mesh, parts: int, steps: int, block_dim: int | None = None) -> dict:
    """`window_shares_of`, kept per mesh, parts and steps for the process: every batch's layout
    candidates and solver ask for it (a tenth of a second at the default mesh in 128 blocks)."""
    key = (mesh_digest(mesh), parts, steps, WINDOW_MARGIN)
    if key not in _WINDOW_SHARES:
        _WINDOW_SHARES[key] = window_shares_of(mesh, parts, steps)
    shares = _WINDOW_SHARES[key]
    if block_dim is None or block_dim == shares["block_dim"]:
        return shares
    return window_shares_of(mesh, parts, steps, block_dim)


def window_shares_of(mesh: Mesh, parts: int, steps: int, block_dim: int | None = None) -> dict:
    """The window kernel's threads for `parts` blocks taking `steps` steps a window: block k owns
    the nodes of its stretch of the line (cut by x where each holds as many elements as the
    others, as `thread_shares`) and holds every node within `depth` hops of them (reach x steps +
    WINDOW_MARGIN, by the elements' connections) with every element that reads only nodes it
    holds. Each node is stored by its owner; each cable's warm start by its first node's owner.
    Returns block_dim (the given one, else the fewest whole warps that hold the largest block's
    nodes and elements and the pantograph's thread), depth, reach and arrays of parts block_dim
    rows (see kernels/window.py): thread_element, element_local (rows of i, j and the bending
    law's neighbours, local), element_primary, thread_node, node_slots, node_count, node_store,
    node_hops, node_support (the registration point's uplift column of a stored node, -1: none);
    local_of (parts, n), owner (n,)."""
    from scipy import sparse

    mc = mesh.n_cables
    ends = np.concatenate([mesh.cable_nodes, mesh.dropper_nodes])
    n = mesh.n_nodes
    x = mesh.X_design[:, 0]
    xe = 0.5 * (x[ends[:, 0]] + x[ends[:, 1]])
    cuts = np.sort(xe)[(np.arange(1, parts) * len(xe)) // parts] if parts > 1 else np.zeros(0)
    owner = np.searchsorted(cuts, x, side="right").astype(np.int32)
    reach = bending_reach(mesh)
    depth = reach * steps + WINDOW_MARGIN
    reads = np.concatenate([ends, ends], axis=1)  # i, j, and the neighbours' far nodes (bending)
    if mesh.has_bending:
        reads[:mc, 2] = mesh.cable_nodes[mesh.cable_neighbours[:, 0], 0]
        reads[:mc, 3] = mesh.cable_nodes[mesh.cable_neighbours[:, 1], 1]
    adjacency = sparse.coo_matrix((np.ones(2 * len(ends)), (ends.ravel(), ends[:, ::-1].ravel())), shape=(n, n)).tocsr()
    start, incidence = _incidence(mesh)
    if np.diff(start).max() > window.MAX_INCIDENCE:
        raise OptionError(f"a node has {np.diff(start).max()} end forces: the window kernel takes at most "
                          f"{window.MAX_INCIDENCE}", field="kernel")
    held = []
    for k in range(parts):
        hops = np.full(n, np.iinfo(np.int32).max, np.int32)
        reached = owner == k
        hops[reached] = 0
        frontier = reached
        for h in range(1, depth + 1):
            frontier = (adjacency @ frontier.astype(np.float64) > 0) & ~reached
            hops[frontier] = h
            reached = reached | frontier
        nodes = np.flatnonzero(reached)
        inside = reached[reads].all(axis=1)
        cables = np.flatnonzero(inside[:mc])
        droppers = mc + np.flatnonzero(inside[mc:])
        d0 = window.WARP * -(-len(cables) // window.WARP)  # the droppers from a whole warp on
        held.append((nodes, hops, cables, droppers, d0))
    need = max(max(len(nodes), d0 + len(droppers)) for nodes, _, _, droppers, d0 in held) + 1
    if block_dim is None:
        block_dim = window.WARP * -(-need // window.WARP)
    if block_dim < need:
        raise OptionError(f"block_dim {block_dim} is out of range for the window kernel in {parts} blocks of "
                          f"{steps} steps: the largest block holds {need - 1} nodes or element threads and its "
                          f"last thread carries the pantograph: allowed >= {need}", field="block_dim")
    T = parts * block_dim
    out = dict(thread_element=np.full(T, -1, np.int32), element_local=np.zeros((T, 4), np.int32),
               element_primary=np.zeros(T, np.int32), thread_node=np.full(T, -1, np.int32),
               node_slots=np.zeros((T, window.MAX_INCIDENCE), np.int32), node_count=np.zeros(T, np.int32),
               node_store=np.zeros(T, np.int32), node_hops=np.zeros(T, np.int32),
               node_support=np.full(T, -1, np.int32), local_of=np.full((parts, n), -1, np.int32), owner=owner)
    support = np.full(n, -1, np.int32)  # each registration point's uplift column
    support[mesh.support_node] = np.arange(mesh.support_node.size)
    if len(np.unique(mesh.support_node)) != mesh.support_node.size:
        raise OptionError("the window kernel takes a node for one registration point only", field="kernel")
    for k, (nodes, hops, cables, droppers, d0) in enumerate(held):
        row = k * block_dim
        local = out["local_of"][k]
        local[nodes] = np.arange(len(nodes))
        lanes = np.r_[np.arange(len(cables)), d0 + np.arange(len(droppers))].astype(np.int64)
        elements = np.r_[cables, droppers].astype(np.int64)
        lane_of = np.full(len(ends), -1, np.int64)
        lane_of[elements] = lanes
        out["thread_element"][row + lanes] = elements
        out["element_local"][row + lanes] = local[reads[elements]]
        out["element_primary"][row + lanes] = owner[ends[elements, 0]] == k
        out["thread_node"][row:row + len(nodes)] = nodes
        out["node_store"][row:row + len(nodes)] = owner[nodes] == k
        out["node_hops"][row:row + len(nodes)] = hops[nodes]
        out["node_support"][row:row + len(nodes)] = np.where(owner[nodes] == k, support[nodes], -1)
        for j, i in enumerate(nodes):
            sl = [2 * lane_of[q >> 1] + (q & 1) for q in incidence[start[i]:start[i + 1]] if lane_of[q >> 1] >= 0]
            out["node_slots"][row + j, :len(sl)] = sl
            out["node_count"][row + j] = len(sl)
    return dict(out, block_dim=int(block_dim), depth=int(depth), reach=int(reach))


@dataclass
class BatchModel:
    """Device arrays of B catenary instances that share one mesh, as the kernels' structs
    (kernels/interface.py): `wire` (the line), `train` (a Pantograph row per instance) and
    `numerics` (damping, Newton corrections, divergence limits)."""

    mesh: Mesh
    device: str
    precision: int
    B: int
    P: int  # pantographs per instance
    alpha: float
    beta: float
    wire: object = None  # kernels.interface Wire
    train: wp.array | None = None  # (B P,) kernels.interface Pantograph, row b P + q
    X: np.ndarray | None = None  # (B, n, 3) float64 reference configuration of every instance
    x_start: np.ndarray | None = None  # (B, P) m
    speed: np.ndarray | None = None  # (B,) m/s
    set_force: np.ndarray | None = None  # (B, P) N, the pantographs' constant force on the lower frame
    cable_force0: np.ndarray | None = None  # (B, mc, 3) TCUD end forces: the element Newton's first start
    max_incidence: int = 0  # the most end forces acting on one node
    axial_damping: bool = False
    bilateral: bool = False  # droppers push as well as pull

    @property
    def dtype(self):
        return _dtype(self.precision)

    @property
    def api(self) -> dict:
        return interface.make(self.dtype)

    @property
    def vec3(self):
        return self.api["vec3"]

    def numerics(self, newton_iters: int):
        num = self.api["Numerics"]()
        d = self.dtype
        num.alpha, num.beta, num.newton_iters = d(self.alpha), d(self.beta), int(newton_iters)
        num.axial_damping, num.bilateral = int(self.axial_damping), int(self.bilateral)
        num.bending = int(self.mesh.has_bending)
        num.max_displacement, num.max_force = d(MAX_DISPLACEMENT_M), d(MAX_FORCE_N)
        return num

    def initial_state(self, U=None, y=None) -> "BatchState":
        """At rest at displacements U (B, n, 3) with pantograph displacements y ((B, P, 3) or
        (B P, 3)); zeros where not given."""
        B, P, n, d, dev, vec3 = self.B, self.P, self.mesh.n_nodes, self.dtype, self.device, self.vec3
        U = np.zeros((B, n, 3)) if U is None else U
        y = np.zeros((B * P, 3)) if y is None else np.asarray(y).reshape(B * P, 3)
        st = self.api["State"]()
        st.u, st.v = wp.array(U, dtype=vec3, device=dev), wp.zeros((B, n), dtype=vec3, device=dev)
        st.cable_force = wp.array(self.cable_force0, dtype=vec3, device=dev)
        st.cable_flex = wp.zeros((B, 0), dtype=self.api["flex_t"], device=dev)
        st.y, st.yd = wp.array(y, dtype=d, device=dev), wp.zeros((B * P, 3), dtype=d, device=dev)
        st.step, st.force_sum = wp.zeros(B, dtype=wp.int32, device=dev), wp.zeros(B * P, dtype=d, device=dev)
        st.slot_force_sum = wp.zeros(B * P * interface.CONTACT_SLOTS, dtype=d, device=dev)
        st.active, st.blown = wp.ones(B, dtype=wp.int32, device=dev), wp.zeros(B, dtype=wp.int32, device=dev)
        st.diverged_at = wp.full(B, -1, dtype=wp.int32, device=dev)
        return BatchState(st)

    def sample_buffers(self, chunk: int) -> "SampleBuffers":
        """Zeroed buffers of `chunk` output samples."""
        s = self.api["Samples"]()
        s.chunk = chunk
        s.force, s.x, s.head, s.frame = (wp.zeros((self.B * self.P, chunk), dtype=self.dtype, device=self.device)
                                         for _ in range(4))
        s.uplift = wp.zeros((self.B, chunk, self.mesh.support_node.size), dtype=self.dtype, device=self.device)
        s.slot_force = wp.zeros((self.B * self.P * interface.CONTACT_SLOTS, chunk), dtype=self.dtype, device=self.device)
        s.slot_wire = wp.zeros((self.B * self.P, chunk), dtype=wp.int32, device=self.device)
        return SampleBuffers(s)

    @staticmethod
    def build(mesh: Mesh, shapes, *, pantographs, frame_rest, x_start, speed, set_force, device="cpu", precision=64,
              alpha=None, beta=None, axial_damping=False) -> "BatchModel":
        """shapes: one TCUD Shape per instance (on `mesh`); pantographs: per instance its train,
        a tuple of P model.Pantograph (leading first; a single Pantograph for P = 1); frame_rest
        (m: y1 where k1 is unloaded), x_start (m), set_force (N): (B, P) (or (B,) for P = 1);
        speed (m/s): (B,). axial_damping: stiffness damping on the cables' whole tangent (else on
        its transverse part, docs/model.md)."""
        B = len(shapes)
        c = mesh.catenary
        trains = [(t,) if isinstance(t, Pantograph) else tuple(t) for t in pantographs]
        P = len(trains[0])
        if not 1 <= P <= resident.MAX_PANTOGRAPHS or any(len(t) != P for t in trains):
            raise OptionError(f"pantographs: every instance needs the same train of 1 .. {resident.MAX_PANTOGRAPHS} "
                             f"pantographs (got {sorted({len(t) for t in trains})})")
        per_panto = lambda a: np.broadcast_to(np.asarray(a, float).reshape(B, -1), (B, P)).copy()  # noqa: E731
        bm = BatchModel(mesh=mesh, device=device, precision=precision, B=B, P=P,
                        alpha=c.rayleigh_alpha_per_s if alpha is None else alpha,
                        beta=c.rayleigh_beta_s if beta is None else beta, axial_damping=bool(axial_damping),
                        bilateral=not c.dropper.slack_in_compression)
        dt_, vec3, api = bm.dtype, bm.vec3, bm.api
        X = np.stack([s.X for s in shapes])
        bm.X = X
        bm.x_start, bm.speed = per_panto(x_start), np.asarray(speed, float).reshape(B)
        bm.set_force = per_panto(set_force)
        ci, cj = mesh.cable_nodes.T
        ti, tj = mesh.dropper_nodes.T
        masses = np.stack([node_masses(mesh, s.cable_l0, s.dropper_l0) for s in shapes])
        inv_mass = np.where(mesh.held[None], 0.0, 1.0 / np.maximum(masses, 1e-300)[:, :, None])
        moving = np.zeros(mesh.n_nodes, dtype=np.int32)
        moving[mesh.free_nodes] = 1
        cw_index = np.full(mesh.n_nodes, -1, dtype=np.int32)
        cw_index[mesh.contact_wire_nodes] = np.arange(mesh.contact_wire_nodes.size)
        start, inc = _incidence(mesh)
        H = c.contact_wire_height_m

        def ints(x):
            return wp.array(np.asarray(x, dtype=np.int32), dtype=wp.int32, device=device)

        def reals(x, dtype=dt_):
            return wp.array(np.asarray(x, dtype=float), dtype=dtype, device=device)

        w = api["Wire"]()
        w.cable_nodes, w.cable_EA, w.cable_w = ints(mesh.cable_nodes), reals(mesh.cable_EA), reals(mesh.cable_w)
        w.cable_l0 = reals(np.stack([s.cable_l0 for s in shapes]))
        w.cable_chord = reals(X[:, cj] - X[:, ci], vec3)
        w.cable_neighbours, w.cable_bending = ints(mesh.cable_neighbours), reals(mesh.cable_bending, vec3)
        w.dropper_nodes, w.dropper_k, w.dropper_w = ints(mesh.dropper_nodes), reals(mesh.dropper_k), reals(mesh.dropper_w)
        w.dropper_l0 = reals(np.stack([s.dropper_l0 for s in shapes]))
        w.dropper_chord = reals(X[:, tj] - X[:, ti], vec3)
        w.incidence_start, w.incidence, w.moving, w.cw_index = ints(start), ints(inc), ints(moving), ints(cw_index)
        w.inv_mass, w.dead_load = reals(inv_mass, vec3), reals(dead_load(mesh), vec3)
        w.cw_x, w.cw_nodes = reals(mesh.X_design[mesh.contact_wire_nodes, 0]), ints(mesh.contact_wire_nodes)
        w.cw_start = ints(mesh.contact_wire_start)
        w.cw_zeta = reals(X[:, mesh.contact_wire_nodes, 2] - H)
        w.support_nodes = ints(mesh.support_node)
        bm.wire = w
        bm.train = wp.array(pantograph_rows(api["Pantograph"], trains, per_panto(frame_rest), bm.set_force,
                                            bm.x_start, bm.speed), dtype=api["Pantograph"], device=device)
        bm.max_incidence = int(np.diff(start).max())
        bm.cable_force0 = np.stack([s.cable_force for s in shapes])
        return bm




class _StructView:
    """A kernels.interface struct seen as this object's attributes (`struct` holds it)."""

    def __init__(self, struct):
        object.__setattr__(self, "struct", struct)

    def __getattr__(self, name):
        return getattr(self.struct, name)

    def __setattr__(self, name, value):
        setattr(self.struct, name, value)


class BatchState(_StructView):
    """What changes in time, B instances (`BatchModel.initial_state`): the kernels' State struct
    (kernels/interface.py), its arrays read as attributes (u, v, cable_force, y, yd, step,
    force_sum, active, blown, diverged_at, cable_flex)."""


class SampleBuffers(_StructView):
    """Device buffers of `chunk` output samples of every instance (and pantograph), the kernels'
    Samples struct: force, x, head, frame (B P, chunk) and uplift (B, chunk, supports)."""

    def host(self, n: int) -> dict:
        """The first n samples of each buffer, float64 on the host."""
        return {k: getattr(self, k).numpy()[:, :n].astype(np.float64) for k in SAMPLE_KEYS}


SAMPLE_KEYS = ("force", "x", "head", "frame", "uplift", "slot_force", "slot_wire")



@dataclass(frozen=True)
class Layout:
    """How a kernel runs a batch: which kernel (`KERNELS`), its threads per instance's block
    and blocks per instance (0 where the kernel has no such choice), and the host threads that
    share the batch on the CPU (the fused kernel of one thread a block; 1 elsewhere).
    `oclwarp.layouts` chooses one; the solver takes it as it is."""

    kernel: str
    block_dim: int = 0
    parts: int = 0
    threads: int = 1
    measured_ms_per_sample: dict | None = field(default=None, compare=False)

    @property
    def label(self) -> str:
        """kernel:block_dim:parts, e.g. resident:512:1 (a study's summary and the measured layouts' record)."""
        return f"{self.kernel}:{self.block_dim}:{self.parts}"


# the host threads a CPU batch takes where none are asked for; None: every core this process may
# use. A process that is one of several already sharing the cores (a test suite's workers) sets 1.
DEFAULT_THREADS: int | None = None


def cpu_threads(threads: int | None = None) -> int:
    """The host threads a CPU batch runs on: those asked for, else DEFAULT_THREADS, else every core
    this process may use."""
    if threads is None:
        threads = DEFAULT_THREADS
    if threads is not None:
        return int(threads)
    return usable_cores()


_HOST_POOLS: dict = {}  # threads -> this process's pool of host threads for the CPU's launches


def _host_threads(n: int) -> ThreadPoolExecutor:
    """The process's pool of n host threads (one a size, kept; ended before the process forks,
    whose child would hold it without its threads, and made again after)."""
    if n not in _HOST_POOLS:
        _HOST_POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="oclwarp-engine")
    return _HOST_POOLS[n]


def _end_host_threads() -> None:
    while _HOST_POOLS:
        _HOST_POOLS.popitem()[1].shutdown(wait=True)


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_end_host_threads)


@functools.lru_cache(maxsize=None)
def _sched_yield() -> int:
    """libc's sched_yield, for the threaded kernels' barrier (kernels/native.py); 0 where none."""
    try:
        return int(ctypes.cast(ctypes.CDLL(None).sched_yield, ctypes.c_void_p).value or 0)
    except (OSError, AttributeError):
        return 0


CPU_TILE_ARENA_BYTES = 256 * 1024  # Warp's CPU shared-tile arena per block


def _resident_bytes(mesh: Mesh, precision: int, block_dim: int) -> int:
    return resident.shared_bytes(mesh.n_nodes, mesh.n_cables, mesh.n_droppers, precision // 8, block_dim)


def resident_fits(mesh: Mesh, precision: int, device, block_dim: int) -> bool:
    """Whether an instance's state fits one block's shared memory (kernels/resident.py)."""
    device = wp.get_device(device)
    need = _resident_bytes(mesh, precision, block_dim)
    return need <= (device.max_shared_memory_per_block if device.is_cuda else CPU_TILE_ARENA_BYTES)


def resident_blocks_per_sm(mesh: Mesh, precision: int, device, block_dim: int) -> int:
    """Blocks of the resident kernel an SM holds (`resident.blocks_per_sm`): the SM's shared
    memory is the opt-in maximum of a block and the 1 kB CUDA keeps for it. 1 on the CPU."""
    device = wp.get_device(device)
    if not device.is_cuda:
        return 1
    return resident.blocks_per_sm(_resident_bytes(mesh, precision, block_dim), block_dim,
                                  device.max_shared_memory_per_block + 1024)


def max_parts(device) -> int:
    """Blocks one instance may have: a thread-block cluster's (sm_90 and later), else 1."""
    device = wp.get_device(device)
    return 16 if device.is_cuda and device.arch >= 90 else 1


def _repeated(one_sample):
    """The runner of `ExplicitSolver.sample_runner`: `samples` output samples, one after another.
    The one-launch kernels pass a launch recorded once (`record_cmd`: its arguments packed with
    the arrays as they are when the run starts, which stay for the run): packing them again a
    sample cost about 32 us of Python on the 2-core CPU, where one run's sample at the default
    mesh takes about 74 us on an H100."""
    def run(samples: int = 1):
        for _ in range(samples):
            one_sample()
    return run


class StepKernel:
    """Three launches a step (elements, nodes, pantograph), then the sampling kernel; on CUDA
    a sample's steps are captured as one graph."""

    name = "steps"

    def bind(self, solver: "ExplicitSolver") -> dict:
        return {"block_dim": 0, "parts": 0, "owned": False}

    def sample_runner(self, solver, state, dt, n_sub, buf):
        def steps():
            for _ in range(n_sub):
                solver.step(state, state, dt)
            solver.sample(state, dt, n_sub, buf)

        if not wp.get_device(solver.bm.device).is_cuda:
            return _repeated(steps)
        with wp.ScopedCapture(device=solver.bm.device) as cap:
            steps()
        graph = cap.graph
        return _repeated(lambda: wp.capture_launch(graph))


class FusedKernel:
    """A sample's steps and its closing in one launch (kernels/fused.py), `parts` blocks per
    instance in a cluster: no per-step launches, which bound a single run.

    On the CPU with several host threads (`Layout.threads`): a batch of several instances is
    shared out in whole instances, each thread launching the one-thread kernel on its own range
    of them (`first`); a single instance is split among the threads (the `threaded` kernel, each
    thread launched on its `part`). Either way each thread's launch runs at once with the others'
    (Warp's CPU launch leaves Python's lock while it runs), and every result is the one thread's,
    bit for bit."""

    name = "fused"

    def bind(self, solver: "ExplicitSolver") -> dict:
        bm, mesh, lay = solver.bm, solver.bm.mesh, solver.layout
        device = wp.get_device(bm.device)
        threads = 1 if device.is_cuda else min(lay.threads, bm.B) if bm.B > 1 else lay.threads
        self.split = threads > 1 and bm.B == 1  # one instance among the threads
        self.threads = threads
        owned = (not self.split
                 and lay.parts * lay.block_dim >= fused.owned_threads(mesh.n_cables, mesh.n_droppers, mesh.n_nodes)
                 and bm.max_incidence <= fused.MAX_INCIDENCE)
        # on the CPU the strided threads carry each cable's flexibility: as many evaluations a
        # step as without (ocl.cable_step), but the one at the new end force is off the chain of
        # the next step's forces (evaluated at the warm start instead, one run took 1.15-1.36
        # times as long, two pairs at 728837d); on CUDA the traffic would cost more than that
        solver.cached = not owned and not device.is_cuda
        # the fused kernel on the CPU (one thread an instance, or threaded) adds the end forces to
        # the nodes as it goes and evaluates the bending law's chords in a pass of their own
        solver.node_sums = fused.cpu_sums(lay.block_dim, lay.parts, owned, self.split)
        solver.split_threads = threads if self.split else 1
        if self.split and (lay.block_dim, lay.parts) != (1, 1):
            raise OptionError(f"threads {lay.threads} share an instance only with block_dim 1 and parts 1, not "
                              f"{lay.block_dim} and {lay.parts}", field="threads")
        parts = threads if self.split else lay.parts
        self.kernel = fused.make(bm.dtype, lay.block_dim, parts, owned, solver.cached, self.split)["advance_sample"]
        return {"owned": owned, "threads": threads}

    def sample_runner(self, solver, state, dt, n_sub, buf):
        bm, lay, k = solver.bm, solver.layout, self.kernel
        yield_fn = _sched_yield() if self.split else 0

        def launch(n, parts, first, part, record_cmd=False):
            args = [int(n_sub), bm.dtype(dt), parts, first, part, yield_fn, bm.wire, solver.numerics, bm.train,
                    state.struct, solver.scratch, buf.struct]
            return wp.launch_tiled(k, dim=[n if self.split else n * parts], block_dim=lay.block_dim,
                                   device=bm.device, inputs=args, record_cmd=record_cmd)

        if self.threads == 1:
            return _repeated(launch(bm.B, lay.parts, 0, 0, record_cmd=True).launch)
        # each thread's launch recorded once (its arguments packed with the arrays as they are now):
        # packing them again a sample would hold Python's lock while the other threads wait
        if self.split:
            calls = [_repeated(launch(1, self.threads, 0, p, record_cmd=True).launch) for p in range(self.threads)]
        else:
            edges = np.linspace(0, bm.B, self.threads + 1).round().astype(int)
            calls = [_repeated(launch(int(hi - lo), 1, int(lo), 0, record_cmd=True).launch)
                     for lo, hi in zip(edges[:-1], edges[1:])]

        def run(samples: int = 1):
            # each thread launches its samples one after another; a split instance's threads keep
            # step within the kernel (its barriers), with no round trip through Python a sample
            pool = _host_threads(self.threads)
            for f in [pool.submit(c, samples) for c in calls]:
                f.result()
        return run


class ResidentKernel:
    """A block per instance that keeps its state in shared memory for the sample
    (kernels/resident.py), which bounds a large batch by arithmetic instead of bandwidth."""

    name = "resident"

    def bind(self, solver: "ExplicitSolver") -> dict:
        bm, mesh, lay = solver.bm, solver.bm.mesh, solver.layout
        if lay.parts != 1:
            raise OptionError(f"kernel 'resident': parts {lay.parts} is out of range: allowed 1", field="parts")
        if not resident_fits(mesh, bm.precision, bm.device, lay.block_dim):
            raise OptionError(f"kernel 'resident': an instance of {mesh.n_nodes} nodes in float{bm.precision} "
                              f"needs more shared memory than a block of {bm.device} has", field="kernel")
        blocks = resident_blocks_per_sm(mesh, bm.precision, bm.device, lay.block_dim)
        self.kernel = resident.make(bm.dtype, lay.block_dim, blocks, mesh.n_nodes, mesh.n_cables,
                                    mesh.n_droppers)["advance_sample"]
        return {"owned": False, "blocks_per_sm": blocks}

    def sample_runner(self, solver, state, dt, n_sub, buf):
        bm, lay, k = solver.bm, solver.layout, self.kernel
        args = [int(n_sub), bm.dtype(dt), bm.wire, solver.numerics, bm.train, state.struct, solver.scratch,
                buf.struct]
        return _repeated(wp.launch_tiled(k, dim=[bm.B], block_dim=lay.block_dim, device=bm.device, inputs=args,
                                         record_cmd=True).launch)


class WindowKernel:
    """One pantograph's run in `parts` blocks an instance (kernels/window.py), each stepping its
    own stretch of the line up to `WINDOW_STEPS` steps between the blocks' barriers
    (`window_shares`); a sample's steps in as few windows as that allows, as even as may be. On
    CUDA a call's samples in one launch, every block of the batch resident at once (B x parts no
    more than the SMs); on the CPU each window a launch of its own (but for one block). Two state
    buffers, the second sharing the first's status flags; the last window's copied back where it
    wrote the second."""

    name = "window"
    ARRAYS = ("thread_element", "element_local", "element_primary", "thread_node", "node_slots", "node_count",
              "node_store", "node_hops", "node_support", "local_of", "owner")

    def bind(self, solver: "ExplicitSolver") -> dict:
        bm, lay = solver.bm, solver.layout
        device = wp.get_device(bm.device)
        if bm.P != 1:
            raise OptionError(f"the window kernel runs one pantograph, not {bm.P}", field="kernel")
        if not device.is_cuda and lay.block_dim > 1 and not wp.config.enable_cpu_blocks:
            raise OptionError(f"kernel 'window' on the CPU: block_dim {lay.block_dim} needs Warp's CPU blocks "
                              f"(wp.config.enable_cpu_blocks), which are off", field="block_dim")
        if device.is_cuda and bm.B * lay.parts > device.sm_count:  # the blocks' barrier needs them resident
            raise OptionError(f"kernel 'window': {bm.B} instances of {lay.parts} blocks are more blocks than the "
                              f"{device.sm_count} SMs of {bm.device} hold at once: allowed B x parts <= "
                              f"{device.sm_count}", field="parts")
        self.steps = WINDOW_STEPS
        shares = window_shares(bm.mesh, lay.parts, self.steps, lay.block_dim)
        self.depth, self.reach = shares["depth"], shares["reach"]
        self.arrays = [wp.array(shares[k], dtype=wp.int32, device=bm.device) for k in self.ARRAYS]
        self.fault = wp.zeros(bm.B, dtype=wp.int32, device=bm.device)
        self.counter = wp.zeros(2 * bm.B, dtype=wp.int32, device=bm.device)
        # each block's own contact spans and section hints; empty: the first step finds them
        n = bm.B * lay.parts
        self.block_span = wp.zeros(n * interface.CONTACT_SLOTS, dtype=bm.api["ContactSpan"], device=bm.device)
        self.block_wire = wp.full(n, -1, dtype=wp.int32, device=bm.device)
        self.block_range = wp.zeros(n, dtype=bm.api["vec2"], device=bm.device)
        kernels = window.make(bm.dtype, lay.block_dim, lay.parts)
        self.kernel, self.copy = kernels["advance_windows"], kernels["copy_state"]
        # loaded now: a call whose windows are odd is the first to launch it, and its compile (1.08 s on an
        # H200) would otherwise land in that call's engine time
        wp.load_module(self.copy.module, device=bm.device)
        return {"owned": True, "window_steps": self.steps}

    def sample_runner(self, solver, state, dt, n_sub, buf):
        bm, lay = solver.bm, solver.layout
        windows = -(-int(n_sub) // self.steps)
        stepped = ("u", "v", "cable_force", "y", "yd", "step", "force_sum", "slot_force_sum")
        other = BatchState(bm.api["State"]())  # the second buffer, with the first's status flags
        for name in stepped:
            setattr(other, name, wp.clone(getattr(state, name)))
        for name in ("cable_flex", "active", "blown", "diverged_at"):
            setattr(other, name, getattr(state, name))

        def launch(s, o, first, count, record_cmd=False):
            args = [int(n_sub), bm.dtype(dt), windows, first, count, self.depth, self.reach, bm.wire,
                    solver.numerics, bm.train, s.struct, o.struct, solver.scratch, buf.struct, self.counter,
                    self.block_span, self.block_wire, self.block_range, *self.arrays, self.fault]
            return wp.launch_tiled(self.kernel, dim=[bm.B * lay.parts], block_dim=lay.block_dim, device=bm.device,
                                   inputs=args, record_cmd=record_cmd)

        def back(current):  # the run's state holds the last sample's end, in one launch
            if current is other:
                wp.launch(self.copy, dim=(bm.B, max(bm.mesh.n_nodes, bm.mesh.n_cables)), device=bm.device,
                          inputs=[state.struct, other.struct])

        if wp.get_device(bm.device).is_cuda or lay.parts == 1:  # a call's samples in one launch
            # (one block on the CPU meets no other), recorded once (the arguments' packing would cost
            # more than a short call's samples): only the count changes
            recorded = launch(state, other, 0, windows, record_cmd=True)

            def run(samples: int = 1):
                recorded.set_param_by_name("w_count", samples * windows)
                recorded.launch()
                back(other if samples * windows % 2 else state)
            return run

        def one_sample():  # the CPU's blocks: a window a launch, the blocks one after another
            pair = (state, other)
            for k in range(windows):
                launch(pair[k % 2], pair[(k + 1) % 2], k, 1)
            back(pair[windows % 2])
        return _repeated(one_sample)

    def check(self, solver) -> None:
        b = np.flatnonzero(self.fault.numpy()).tolist()
        if b:
            raise OptionError(f"kernel 'window': instances {b} read a contact node beyond the hops a window of "
                              f"{self.steps} steps leaves exact: the pantograph crossed more elements in a window "
                              f"than {WINDOW_MARGIN} hops cover; use another kernel", field="kernel")


# the registry of layouts' kernels
KERNELS = {k.name: k for k in (StepKernel, FusedKernel, ResidentKernel, WindowKernel)}


class ExplicitSolver:
    """Central differences with lumped masses, by the kernel of `layout` (`KERNELS`), which does
    the same arithmetic in the same order as every other: `step` is one step in three launches,
    `sample_runner` a function that advances a batch by output samples."""

    def __init__(self, bm: BatchModel, layout: Layout, newton_iters: int | None = None):
        if layout.kernel not in KERNELS:
            raise OptionError(f"kernel {layout.kernel!r} is out of range: allowed {', '.join(KERNELS)}",
                              field="kernel")
        self.bm, self.layout = bm, layout
        self.ocl_kernels = ocl.make(bm.dtype)
        self.pantograph_kernels = pk.make(bm.dtype)
        self.newton_iters = int(default_newton_iters(bm.precision, bm.mesh) if newton_iters is None else newton_iters)
        if not 1 <= self.newton_iters <= MAX_NEWTON_ITERS:  # none would leave the cables' end forces at rest
            raise OptionError(f"newton_iters {self.newton_iters} is out of range: allowed 1 .. {MAX_NEWTON_ITERS}",
                              field="newton_iters")
        mesh, device = bm.mesh, wp.get_device(bm.device)
        if layout.kernel != "steps":
            if not 1 <= layout.block_dim <= 1024:
                raise OptionError(f"block_dim {layout.block_dim} is out of range: allowed 1 .. 1024",
                                  field="block_dim")
            # the window kernel's blocks meet only between its windows, which the CPU launches one by one
            most = WINDOW_MAX_PARTS if layout.kernel == "window" else max_parts(device)
            if not 1 <= layout.parts <= most:
                raise OptionError(f"parts (blocks per instance) {layout.parts} is out of range: allowed 1 .. "
                                  f"{most} on {bm.device}", field="parts")
        self.cached = False  # the kernel carries State.cable_flex
        self.node_sums = False  # the CPU's kernel: Scratch.node_force, bending_chord, bending_shear, shared_node
        self.split_threads = 1  # host threads that share each instance (the CPU's threaded kernel)
        self.impl = KERNELS[layout.kernel]()
        self.numerics = bm.numerics(self.newton_iters)
        self.report = {"kernel": layout.kernel, "block_dim": layout.block_dim, "parts": layout.parts,
                       "layout": layout.label,
                       **self.impl.bind(self)}
        B, dev = bm.B, bm.device
        sc = bm.api["Scratch"]()
        sc.end_force = wp.zeros((B, 2 * (mesh.n_cables + mesh.n_droppers)), dtype=bm.vec3, device=dev)
        slots = B * bm.P * interface.CONTACT_SLOTS
        sc.contact_wire = wp.full(B * bm.P, -1, dtype=wp.int32, device=dev)
        # zeros: empty spans, which no head position is in (the first step finds them)
        sc.section_span = wp.zeros(B * bm.P, dtype=bm.api["vec2"], device=dev)
        sc.contact_span = wp.zeros(slots, dtype=bm.api["ContactSpan"], device=dev)
        sc.contact_element = wp.full(slots, -1, dtype=wp.int32, device=dev)
        sc.contact_xi = wp.zeros(slots, dtype=bm.dtype, device=dev)
        sc.contact_force = wp.zeros(slots, dtype=bm.dtype, device=dev)
        sc.node_force = wp.zeros((B, mesh.n_nodes if self.node_sums else 0), dtype=bm.vec3, device=dev)
        sc.bending_chord = wp.zeros((B, mesh.n_cables if self.node_sums and mesh.has_bending else 0), dtype=bm.vec3,
                                    device=dev)
        sc.bending_shear = wp.zeros_like(sc.bending_chord)
        none = np.zeros(0, np.int32)
        shares = (thread_shares(mesh, self.split_threads) if self.node_sums else
                  dict(element_run=none.reshape(0, 2), element_run_start=none, node_run=none.reshape(0, 2),
                       node_run_start=none, shared_node=none))
        for name, a in shares.items():
            setattr(sc, name, wp.array(a, dtype=wp.int32, device=dev))
        sc.barrier = wp.zeros(2 * B if self.split_threads > 1 else 0, dtype=wp.int32, device=dev)
        self.scratch = sc

    def prepare(self, state: BatchState, dt: float) -> None:
        """Before the first step of a run: evaluate the contact of the start state (each step
        then evaluates its successor's) and, for a kernel that carries them, the cables'
        flexibilities at their warm starts."""
        bm = self.bm
        wp.launch(self.pantograph_kernels["contact"], dim=bm.B, device=bm.device,
                  inputs=[bm.wire, bm.train, bm.dtype(dt), state.struct, self.scratch])
        if self.node_sums:  # each node's sum starts from its dead load
            self.scratch.node_force.assign(np.broadcast_to(bm.wire.dead_load.numpy(), (bm.B, bm.mesh.n_nodes, 3)))
        if self.cached:
            if state.cable_flex.shape[1] != bm.mesh.n_cables:
                state.cable_flex = wp.zeros((bm.B, bm.mesh.n_cables), dtype=bm.api["flex_t"], device=bm.device)
            wp.launch(self.ocl_kernels["init_flex"], dim=(bm.B, bm.mesh.n_cables), device=bm.device,
                      inputs=[bm.wire, state.struct])

    def step(self, state_in: BatchState, state_out: BatchState, dt: float) -> None:
        """Advance every active instance by dt: three launches (elements, nodes, pantograph and
        the next contact). Call `prepare` once on the start state. state_out may be state_in;
        the run's status flags (active, blown, diverged_at) live in state_in."""
        bm, mesh = self.bm, self.bm.mesh
        s, o, w, num, sc, dt_ = state_in.struct, state_out.struct, bm.wire, self.numerics, self.scratch, bm.dtype(dt)
        wp.launch(self.ocl_kernels["eval_elements"], dim=(bm.B, mesh.n_cables + mesh.n_droppers), device=bm.device,
                  inputs=[w, num, s, o, sc])
        wp.launch(self.ocl_kernels["integrate_nodes"], dim=(bm.B, mesh.n_nodes), device=bm.device,
                  inputs=[w, num, dt_, bm.P, s, o, sc])
        wp.launch(self.pantograph_kernels["integrate_pantograph"], dim=bm.B, device=bm.device,
                  inputs=[w, bm.train, dt_, s, o, sc])

    def sample(self, state: BatchState, dt: float, steps_per_sample: int, buffers: SampleBuffers) -> None:
        """Close a sample of steps_per_sample steps into buffers (the three-launch step's)."""
        bm = self.bm
        wp.launch(self.pantograph_kernels["sample"], dim=bm.B, device=bm.device,
                  inputs=[bm.wire, self.numerics, bm.train, bm.dtype(dt), int(steps_per_sample), state.struct,
                          self.scratch, buffers.struct])

    def check(self) -> None:
        """After a run: raise where the kernel found its layout unfit for it (the window kernel's
        `fault`); the instances' own divergence is in their state, not here."""
        check = getattr(self.impl, "check", None)
        if check is not None:
            check(self)

    def sample_runner(self, state: BatchState, dt: float, n_sub: int, buffers: SampleBuffers):
        """A function run(samples=1) that advances the batch by that many output samples of n_sub
        steps each into buffers (`prepare` called here, on the start state)."""
        self.prepare(state, dt)
        return self.impl.sample_runner(self, state, dt, n_sub, buffers)


@dataclass(frozen=True)
class EngineOptions:
    """How the engine runs a batch: numerical and layout knobs that leave the model alone, and
    test hooks. newton_iters None: `default_newton_iters`; kernel ("steps", "fused",
    "resident", "window"), block_dim, parts: the layout (`layouts.resolve_layout`); all None: measured on
    CUDA (`layouts.choose_layout`, unless measure is False), the fused kernel on the CPU; threads:
    the CPU's host threads (None: `cpu_threads`' default, every core this process may use); poison:
    instances whose start is set to NaN (divergence isolation); start_state: (U, V) (B, n, 3)
    to start from."""

    newton_iters: int | None = None
    kernel: str | None = None
    block_dim: int | None = None
    parts: int | None = None
    threads: int | None = None
    measure: bool = True
    poison: tuple = ()
    start_state: tuple | None = None


# Newton corrections of the cable end forces per step, warm-started from the last step's: one is
# enough in float64 (statistics within 1e-5 of two, docs/validation.md); in float32 the single
# correction's rounding drives the undamped axial modes unstable, two keep them at rest
NEWTON_ITERS = {64: 1, 32: 2}
MAX_NEWTON_ITERS = 8  # corrections a step that EngineOptions(newton_iters=) may ask for
# Elements longer than this take two corrections in float64 too: with 1 m elements the stable step
# is about 3.6 times the default mesh's, the chord moves that much further a step, and one
# correction let en50318 and seed18 diverge at 320 km/h (two ran clean; 0.5 m and 0.22 m ran
# clean with one; docs/model.md)
ONE_CORRECTION_MAX_ELEMENT_M = 0.5


def default_newton_iters(precision: int, mesh: Mesh) -> int:
    if precision == 64 and mesh.catenary.max_element_length_m > ONE_CORRECTION_MAX_ELEMENT_M:
        return 2
    return NEWTON_ITERS[precision]


@dataclass
class BatchOutput:
    """What `run_batch` brings home: every sample of every instance, and node snapshots."""

    samples: dict  # SAMPLE_KEYS -> (B P, n_samples) float64 per pantograph; uplift (B, n_samples, supports)
    positions: dict  # instance -> list of (n, 3) displacements at the snapshot times
    position_t: list


def run_batch(solver: ExplicitSolver, state: BatchState, dt: float, n_sub: int, n_samples: int, *, record=(),
              position_every: int = 0, on_chunk=None) -> BatchOutput:
    """Advance sample by sample (n_sub steps each, `ExplicitSolver.sample_runner`); every chunk of samples,
    copy the sample buffers (and the recorded instances' displacements every `position_every`
    samples) home, and tell on_chunk(samples in the chunk)."""
    bm = solver.bm
    chunk = position_every if record else min(n_samples, 500)
    buf = bm.sample_buffers(chunk)
    host = {k: [] for k in SAMPLE_KEYS}
    positions = {b: [] for b in record}
    position_t = []

    def snapshot(t):
        u = state.u.numpy()
        for b in record:
            positions[b].append(u[b].astype(np.float64))
        position_t.append(t)

    advance = solver.sample_runner(state, dt, n_sub, buf)
    if record:  # the start configuration is the first snapshot
        snapshot(0.0)
    done = 0
    while done < n_samples:
        n = min(chunk, n_samples - done)
        advance(n)
        for k, v in buf.host(n).items():
            host[k].append(v)
        done += n
        if on_chunk is not None:
            on_chunk(n)
        if record and done % position_every == 0:
            snapshot(done * n_sub * dt)
    solver.check()
    return BatchOutput({k: np.concatenate(v, axis=1) for k, v in host.items()}, positions, position_t)
