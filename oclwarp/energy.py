"""Total mechanical energy of an OCL configuration (host, float64), for conservation checks.

Cable element: V = w l0 z_I + Phi(l), with Phi(l) = -f.l + Psi(f) + w l0 l_z and
Psi(f) = -int_0^l0 [T(s) + T(s)^2 / (2 EA)] ds, T(s) = |f - w s e_z|: the Legendre transform
of the complementary energy, since l = dPsi/df (the flexibility F is its Hessian). Then
-dV/dx_J = f - w l0 e_z and -dV/dx_I = -f, the element's nodal forces. The wires' bending
energy is l.H l / 2 (oclwarp/bending.py).
"""
from __future__ import annotations

import numpy as np

from . import bending
from . import elements as el
from .equilibrium import chords, node_masses
from .model import GRAVITY


def cable_potential(f, l, l0, EA, w):
    """Phi(l) of each cable element, given its end force f at the chord l."""
    f1, f2, f3 = f[:, 0], f[:, 1], f[:, 2]
    s = w * l0
    h2 = f1 * f1 + f2 * f2
    h = np.sqrt(h2)
    f6 = s - f3
    Ti, Tj = np.hypot(h, f3), np.hypot(h, f6)
    int_T = (f3 * Ti + f6 * Tj + h2 * (np.arcsinh(f3 / h) + np.arcsinh(f6 / h))) / (2.0 * w)
    int_T2 = l0 * (h2 + f3 * f3 - f3 * s + s * s / 3.0)
    psi = -(int_T + int_T2 / (2.0 * EA))
    return -np.einsum("ij,ij->i", f, l) + psi + s * l[:, 2]


def potential_energy(shape, U, cable_f_guess=None):
    """Strain plus gravitational energy of the OCL at positions shape.X + U (J)."""
    mesh = shape.mesh
    X = shape.X + U
    lc = chords(shape.X, U, mesh.cable_nodes)
    f, _ = el.cable_forces(lc, shape.cable_l0, mesh.cable_EA, mesh.cable_w,
                           shape.cable_force if cable_f_guess is None else cable_f_guess)
    V = np.sum(mesh.cable_w * shape.cable_l0 * X[mesh.cable_nodes[:, 0], 2])
    V += np.sum(cable_potential(f, lc, shape.cable_l0, mesh.cable_EA, mesh.cable_w))
    V += bending.energy(mesh.cable_bending, mesh.cable_neighbours, lc)
    lt = np.linalg.norm(chords(shape.X, U, mesh.dropper_nodes), axis=1)
    stretch = np.maximum(lt - shape.dropper_l0, 0.0)
    V += np.sum(0.5 * mesh.dropper_k * stretch**2)
    V += np.sum(0.5 * mesh.dropper_w * shape.dropper_l0 * (X[mesh.dropper_nodes[:, 0], 2] + X[mesh.dropper_nodes[:, 1], 2]))
    V += np.sum(GRAVITY * mesh.clamp_mass * X[:, 2])
    V -= np.sum(mesh.end_load * X)  # the balance weights: a constant pull
    return float(V)


def kinetic_energy(shape, V):
    m = np.repeat(node_masses(shape.mesh, shape.cable_l0, shape.dropper_l0), 3)
    free = shape.mesh.free_dofs
    return float(0.5 * np.sum(m[free] * V.ravel()[free] ** 2))
