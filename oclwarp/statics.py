"""Nonlinear static solves on a TCUD shape: slack droppers, point loads, elasticity, and the
static contact a run starts from.

The unstrained lengths are those of the shape; the coordinates a support holds (`Mesh.held`:
anchors, the messenger supports' y and z, steady-arm hinges, a midpoint anchor's x) are fixed,
every other coordinate is free. Droppers carry no compression unless the model makes them
bilateral.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from .equilibrium import assemble
from .errors import ModelError, OptionError
from .model import Pantograph
from .results import defect_key
from .tcud import Shape, ShapeError


def static_equilibrium(shape: Shape, load: np.ndarray | None = None, *, tol_N=1e-7, max_iter=60, start=None,
                       lu=None):
    """Positions under the dead load plus `load` (n, 3), starting at the TCUD configuration or at
    `start` = (U, cable forces) of a nearby solution.

    lu: the factorised stiffness of a nearby solution (`stiffness_lu`): chord iterations with
    it, the stiffness factorised anew only where they contract slowly; else full Newton."""
    mesh = shape.mesh
    dofs = mesh.free_dofs
    U = np.zeros_like(shape.X) if start is None else start[0].copy()
    f = shape.cable_force if start is None else start[1]
    chord, r_last = lu is not None, np.inf
    for it in range(max_iter + 1):
        b = assemble(mesh, shape.X, shape.cable_l0, shape.dropper_l0, f, U=U, extra_load=load, jacobian=not chord)
        f = b.cable_force
        R = b.residual.ravel()[dofs]
        r = float(np.abs(R).max())
        if r <= tol_N:
            return shape.X + U, b
        if it == max_iter:
            break
        if not chord:
            lu = _factorised(b, mesh)
        elif r > 0.25 * r_last:  # contracting slowly: the nearby stiffness is too far off
            lu = stiffness_lu(shape, U, f, load)
        r_last = r
        dx = lu.solve(-R)
        # a dropper switching between slack and taut makes the step overshoot: cap it
        cap = 0.05
        big = np.abs(dx).max()
        Uf = U.ravel().copy()
        Uf[dofs] += dx * (min(1.0, cap / big) if big > 0 else 1.0)
        U = Uf.reshape(-1, 3)
    raise ShapeError(f"static solve did not converge in {max_iter} iterations (residual {r:.3e} N)")


def stiffness_lu(shape: Shape, U, cable_force, load=None):
    """Factorised tangent stiffness of the free coordinates at displacements U."""
    mesh = shape.mesh
    return _factorised(assemble(mesh, shape.X, shape.cable_l0, shape.dropper_l0, cable_force, U=U, extra_load=load),
                       mesh)


def _factorised(b, mesh):
    return spla.splu(b.K_G[mesh.free_dofs][:, mesh.free_dofs].tocsc())


def contact_wire_point_load(mesh, x_m, force_N) -> np.ndarray:
    """Upward forces at along-track positions x (scalars, or one per pantograph), each on the
    contact wire a pantograph there touches first (`Mesh.working_wire`), shared by its element's
    linear shape functions."""
    load = np.zeros((mesh.n_nodes, 3))
    for x, f in zip(np.atleast_1d(x_m), np.atleast_1d(force_N)):
        _point_load_on(mesh, mesh.working_wire(x), x, f, load)
    return load


def _point_load_on(mesh, cw, x, f, load):
    """f upward at x on contact wire cw (its element's linear shape functions), added to load."""
    xs = mesh.X_design[cw, 0]
    k = int(np.clip(np.searchsorted(xs, x) - 1, 0, len(cw) - 2))
    xi = (x - xs[k]) / (xs[k + 1] - xs[k])
    load[cw[k], 2] += f * (1.0 - xi)
    load[cw[k + 1], 2] += f * xi


@dataclass
class SharedContact:
    """A pantograph head at rest at x under its force on every contact wire over x."""

    x_m: float
    force_N: np.ndarray  # (wires over x,) each wire's share, N
    head_m: float  # the head's height, m (the wires' local flexibility taken linear about the last solve)
    X: np.ndarray  # (n, 3) the wires' positions


def shared_static_contact(shape: Shape, x_m: float, force_N: float, contact_stiffness_N_per_m: float,
                          tol_N: float = 1e-6, max_iter: int = 30) -> SharedContact:
    """Static contact of a head at x pressing with force_N on the contact wires over x (an
    overlap has two), each through its own penalty spring kc: f_w = kc max(0, y - z_w), the
    shares summing to force_N. Newton on the head height y with each wire's local flexibility
    (z_w = z_w(f) from static solves; the flexibility by a one-newton finite difference once)."""
    mesh = shape.mesh
    kc = contact_stiffness_N_per_m
    wires = [cw for cw in mesh.contact_wires if mesh.X_design[cw[0], 0] < x_m < mesh.X_design[cw[-1], 0]]

    def heights(f):
        load = np.zeros((mesh.n_nodes, 3))
        for cw, fw in zip(wires, f):
            _point_load_on(mesh, cw, x_m, fw, load)
        X, _ = static_equilibrium(shape, load)
        return X, np.array([np.interp(x_m, mesh.X_design[cw, 0], X[cw, 2]) for cw in wires])

    f = np.full(len(wires), force_N / len(wires))
    X, z = heights(f)
    flex = np.empty(len(wires))  # the rise of each wire at x per newton on it
    for k in range(len(wires)):
        df = np.zeros(len(wires))
        df[k] = 1.0
        flex[k] = (heights(f + df)[1][k] - z[k])
    for _ in range(max_iter):
        # f_w = kc (y - z_w - flex_w (f_w' - f_w)) on the active wires, sum = force_N: linear in y
        z0 = z - flex * f
        g = kc / (1.0 + kc * flex)
        order = np.argsort(z0)
        for n_active in range(len(wires), 0, -1):
            act = order[:n_active]
            y = (force_N + np.sum(g[act] * z0[act])) / np.sum(g[act])
            if np.all(y > z0[act]):
                break
        f_new = np.zeros(len(wires))
        f_new[act] = g[act] * (y - z0[act])
        if np.abs(f_new - f).max() < tol_N:
            f = f_new
            break
        f = f_new
        X, z = heights(f)
    return SharedContact(x_m, f, float(y), X)


# The benchmark's static elasticity of span 5 of the EN 50318 reference model, mm/N: support,
# droppers 1-9, support (Bruni et al. 2015, quoted in the seed paper's Tab. 2; symmetric)
BENCHMARK_ELASTICITY_MM_PER_N = (0.206, 0.165, 0.273, 0.345, 0.388, 0.400, 0.388, 0.345, 0.273, 0.165, 0.206)


@dataclass(frozen=True)
class ElasticityPoint:
    kind: str  # "support" | "dropper"
    index: int
    x_m: float
    elasticity_mm_per_N: float


def elasticity(shape: Shape, span: int, force_N: float = 100.0) -> list[ElasticityPoint]:
    """Uplift per newton at both supports and every dropper of `span` (1-based)."""
    mesh = shape.mesh
    c = mesh.catenary
    if not 1 <= span <= c.spans:
        raise OptionError(f"span {span} is out of range: allowed 1 .. {c.spans}", field="span")
    if not 0 < abs(force_N) <= 1000:
        raise OptionError(f"force_N {force_N} is out of range: allowed 0 < |F| <= 1000 N", field="force_N")
    # supports numbered from 1 like spans and droppers: span k lies between supports k and k + 1
    points = [("support", span, mesh.registration(span - 1))]
    for i in range(1, c.droppers_in(span) + 1):
        points.append(("dropper", i, mesh.dropper_nodes[mesh.dropper_element(span, i), 0]))
    points.append(("support", span + 1, mesh.registration(span)))
    out = []
    for kind, idx, node in points:
        load = np.zeros((mesh.n_nodes, 3))
        load[node, 2] = force_N
        X, _ = static_equilibrium(shape, load)
        uplift = X[node, 2] - shape.X[node, 2]
        out.append(ElasticityPoint(kind, int(idx), float(shape.X[node, 0]), float(uplift / force_N * 1e3)))
    return out


@dataclass
class StaticStart:
    """An instance at rest in static contact at the run's start: P pantographs, leading first."""

    U: np.ndarray  # (n, 3) wire displacements from the TCUD shape, m
    y: np.ndarray  # (P, 3) pantograph displacements, m
    contact_force_N: np.ndarray  # (P,)
    frame_rest_m: np.ndarray  # (P,) y1 where the frame spring k1 is unloaded
    dU_dF: np.ndarray | None = None  # (P, n, 3) the wire's response per newton at each contact point, m/N
    dz_dF: np.ndarray | None = None  # (P, P) of the wire height under each head, m/N


def _train(x0, F0, pantograph):
    xs, F0s = np.atleast_1d(np.asarray(x0, float)), np.atleast_1d(np.asarray(F0, float))
    pantos = (pantograph,) if isinstance(pantograph, Pantograph) else tuple(pantograph)
    if not len(xs) == len(F0s) == len(pantos):
        raise ModelError(f"static contact: {len(xs)} positions, {len(F0s)} set forces and {len(pantos)} pantographs; "
                         f"give one of each per pantograph")
    return xs, F0s, pantos


def static_contact(shape, x0, F0, pantograph, guess: StaticStart | None = None, lu=None) -> StaticStart:
    """Static start of one instance: wire and pantographs at rest in contact, pantograph q at
    x0[q] under set force F0[q] (scalars for a single pantograph).

    With the frame spring at rest at the static contact (`Pantograph.frame_spring_rest`, the
    default) the contact forces are the set forces themselves: one nonlinear static solve of
    the wire under them, and k1's rest is where each frame then stands. With k1 at rest at the
    design height each pantograph's statics give Fc = F0 - k1 (z(Fc) + Fc (1/kc + 1/k3 + 1/k2)),
    z the wire height minus H under its head: static solves at F0 and at F0 with each force in
    turn 1 % aside give the secant dz/dF (P x P; the wire's response between so close forces
    is linear to rounding), and the linear system through it the forces.

    guess: the start of a line that differs from this one only spans away from the heads (the
    healthy line, for a defect in the analysis section). Its displacements start the solve
    (three Newton iterations instead of ten), and for the design-height rest its secant carries
    the solve at its forces to this line's, a fraction of a newton away. lu: the guess's
    factorised stiffness (`stiffness_lu`), for chord iterations (`static_equilibrium`).
    Depends on this instance (and the guess) only, so a batch equals its single runs."""
    mesh = shape.mesh
    H = mesh.catenary.contact_wire_height_m
    xs, F0s, pantos = _train(x0, F0, pantograph)
    under = [mesh.working_wire(x) for x in xs]  # each head's contact wire (a start is on one)
    P = len(xs)
    k1 = np.array([p.lower_frame_stiffness_N_per_m for p in pantos])
    comp = np.array([1.0 / p.contact_stiffness_N_per_m + 1.0 / p.head_stiffness_N_per_m
                     + 1.0 / p.upper_frame_stiffness_N_per_m for p in pantos])

    def wire(F, start=None):
        X, b = static_equilibrium(shape, contact_wire_point_load(mesh, xs, F), start=start, lu=lu if start is not None else None)
        z = np.array([np.interp(x, mesh.X_design[cw, 0], X[cw, 2]) for x, cw in zip(xs, under)])
        return X - shape.X, z - H, b.cable_force

    def heads(z, Fc):
        out = np.empty((P, 3))
        for q, p in enumerate(pantos):
            y3 = z[q] + Fc[q] / p.contact_stiffness_N_per_m
            out[q] = (y3 + Fc[q] / p.head_stiffness_N_per_m + Fc[q] / p.upper_frame_stiffness_N_per_m,
                      y3 + Fc[q] / p.head_stiffness_N_per_m, y3)
        return out

    rests = {p.frame_spring_rest for p in pantos}
    if len(rests) > 1:
        raise ModelError("frame_spring_rest differs between the train's pantographs: give every pantograph the same")
    warm = None if guess is None else (guess.U, shape.cable_force)
    if rests == {"static_contact"}:
        U, z, _ = wire(F0s, start=warm)
        y = heads(z, F0s)
        return StaticStart(U=U, y=y, contact_force_N=F0s.copy(), frame_rest_m=y[:, 0].copy())
    if guess is None:
        fa = F0s
        Ua, za, fca = wire(fa)
        dU_dF, S = np.empty((P,) + Ua.shape), np.empty((P, P))
        for q in range(P):
            fb = fa.copy()
            fb[q] = max((F0s[q] - k1[q] * za[q]) / (1.0 + k1[q] * comp[q]), 1e-3)
            if abs(fb[q] - fa[q]) < 1e-3 * max(F0s[q], 1.0):  # too close for a secant: step 1 % aside
                fb[q] = 0.99 * fa[q]
            Ub, zb, _ = wire(fb, start=(Ua, fca))  # a few newtons away: two Newton iterations
            dU_dF[q], S[:, q] = (Ub - Ua) / (fb[q] - fa[q]), (zb - za) / (fb[q] - fa[q])
    else:
        fa = guess.contact_force_N
        Ua, za, _ = wire(fa, start=warm)
        dU_dF, S = guess.dU_dF, guess.dz_dF
    # F0 - k1 (za + S (Fc - fa) + comp Fc) = Fc, per pantograph
    A = np.eye(P) + k1[:, None] * S + np.diag(k1 * comp)
    Fc = np.linalg.solve(A, F0s - k1 * (za - S @ fa))
    if np.any(Fc <= 0.0):
        q = int(np.argmin(Fc))
        raise ModelError(f"set force {F0s[q]:.1f} N cannot hold pantograph {q + 1} against the wire")
    U = Ua + np.tensordot(Fc - fa, dU_dF, axes=1)
    return StaticStart(U=U, y=heads(za + S @ (Fc - fa), Fc), contact_force_N=Fc, frame_rest_m=np.zeros(P),
                       dU_dF=dU_dF, dz_dF=S)


def start_key(defects, set_force_N, pantograph) -> tuple:
    """Instances with the same defects, set forces and pantographs share their static start
    (scalars or one per pantograph of the train)."""
    _, F0s, pantos = _train(np.zeros(np.size(set_force_N)), set_force_N, pantograph)
    return defect_key(defects), tuple(float(f) for f in F0s), pantos
