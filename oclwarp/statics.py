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
from .model import ModelError, Pantograph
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


def contact_wire_point_load(mesh, x_m: float, force_N: float) -> np.ndarray:
    """Upward force at along-track position x, shared by the element's linear shape functions."""
    cw = mesh.contact_wire_nodes
    xs = mesh.X_design[cw, 0]
    k = int(np.clip(np.searchsorted(xs, x_m) - 1, 0, len(cw) - 2))
    xi = (x_m - xs[k]) / (xs[k + 1] - xs[k])
    load = np.zeros((mesh.n_nodes, 3))
    load[cw[k], 2] += force_N * (1.0 - xi)
    load[cw[k + 1], 2] += force_N * xi
    return load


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
        raise ModelError(f"--span {span} is out of range: allowed 1 .. {c.spans}")
    if not 0 < abs(force_N) <= 1000:
        raise ModelError(f"--force {force_N} is out of range: allowed 0 < |F| <= 1000 N")
    # supports numbered from 1 like spans and droppers: span k lies between supports k and k + 1
    points = [("support", span, mesh.support_node[span - 1])]
    for i in range(1, len(c.dropper_positions_m) + 1):
        points.append(("dropper", i, mesh.dropper_nodes[mesh.dropper_element(span, i), 0]))
    points.append(("support", span + 1, mesh.support_node[span]))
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
    """An instance at rest in static contact at the run's start position."""

    U: np.ndarray  # (n, 3) wire displacements from the TCUD shape, m
    y: np.ndarray  # (3,) pantograph displacements, m
    contact_force_N: float
    frame_rest_m: float  # y1 where the frame spring k1 is unloaded
    dU_dF: np.ndarray | None = None  # (n, 3) the wire's response per newton of contact force there, m/N
    dz_dF: float = float("nan")  # of the wire height under the head, m/N


def static_contact(shape, x0, F0, pantograph: Pantograph, guess: StaticStart | None = None, lu=None) -> StaticStart:
    """Static start of one instance: wire and pantograph at rest in contact at x0 under set force F0.

    With the frame spring at rest at the static contact (`Pantograph.frame_spring_rest`, the
    default) the contact force is F0 itself: one nonlinear static solve of the wire under F0,
    and k1's rest is where the frame then stands. With k1 at rest at the design height the
    pantograph's statics give Fc = F0 - k1 (z(Fc) + Fc (1/kc + 1/k3 + 1/k2)), z the wire height
    minus H at x0: two static solves (at F0, then at the force this predicts) and the secant
    through them; the wire's response between two so close forces is linear to rounding.

    guess: the start of a line that differs from this one only spans away from x0 (the
    healthy line, for a defect in the analysis section). Its displacements start the solve
    (three Newton iterations instead of ten), and for the design-height rest its secant carries
    the solve at its force to this line's, a fraction of a newton away. lu: the guess's
    factorised stiffness (`stiffness_lu`), for chord iterations (`static_equilibrium`).
    Depends on this instance (and the guess) only, so a batch equals its single runs."""
    mesh = shape.mesh
    cw = mesh.contact_wire_nodes
    xs = mesh.X_design[cw, 0]
    H = mesh.catenary.contact_wire_height_m
    p = pantograph
    k1, k2, k3, kc = (p.lower_frame_stiffness_N_per_m, p.upper_frame_stiffness_N_per_m,
                      p.head_stiffness_N_per_m, p.contact_stiffness_N_per_m)
    comp = 1.0 / kc + 1.0 / k3 + 1.0 / k2

    def wire(F, start=None):
        X, b = static_equilibrium(shape, contact_wire_point_load(mesh, x0, F), start=start,
                                  lu=lu if start is not None else None)
        return X - shape.X, float(np.interp(x0, xs, X[cw, 2])) - H, b.cable_force

    def pantograph_at(z, Fc):
        y3 = z + Fc / kc
        return np.array([y3 + Fc / k3 + Fc / k2, y3 + Fc / k3, y3])

    warm = None if guess is None else (guess.U, shape.cable_force)
    if p.frame_spring_rest == "static_contact":
        U, z, _ = wire(F0, start=warm)
        y = pantograph_at(z, F0)
        return StaticStart(U=U, y=y, contact_force_N=float(F0), frame_rest_m=float(y[0]))
    if guess is None:
        fa = F0
        Ua, za, fca = wire(fa)
        fb = max((F0 - k1 * za) / (1.0 + k1 * comp), 1e-3)
        if abs(fb - fa) < 1e-3 * max(F0, 1.0):  # too close for a secant: step 1 % aside
            fb = 0.99 * fa
        Ub, zb, _ = wire(fb, start=(Ua, fca))  # a few newtons away: two Newton iterations
        dU_dF, slope = (Ub - Ua) / (fb - fa), (zb - za) / (fb - fa)
    else:
        fa = guess.contact_force_N
        Ua, za, _ = wire(fa, start=warm)
        dU_dF, slope = guess.dU_dF, guess.dz_dF
    Fc = (F0 - k1 * (za - slope * fa)) / (1.0 + k1 * (slope + comp))
    if Fc <= 0.0:
        raise ModelError(f"set force {F0:.1f} N cannot hold the pantograph against the wire")
    return StaticStart(U=Ua + (Fc - fa) * dU_dF, y=pantograph_at(za + slope * (Fc - fa), Fc), contact_force_N=Fc,
                       frame_rest_m=0.0, dU_dF=dU_dF, dz_dF=slope)


def start_key(defects, set_force_N, pantograph: Pantograph) -> tuple:
    """Instances with the same defects, set force and pantograph share their static start."""
    return defect_key(defects), float(set_force_N), pantograph
