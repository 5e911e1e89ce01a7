"""Bending stiffness of the wires: a rotation-free discrete curvature at every interior wire node.

A wire of elements with chords l_e and reference lengths h_e (the design mesh's element lengths,
fixed through every stage) bends at the node shared by elements p and e by the curvature
kappa = 2 (l_e/h_e - l_p/h_p) / (h_p + h_e), the change of the chord's direction over the
node's share of the wire, and stores E = EI (h_p + h_e)/2 |kappa|^2 / 2 there. The energy is
quadratic in the chords, E = l.H l / 2 with H symmetric (mc x mc, three non-zeros a row), so the
force is linear in the positions: each cable element takes a bending shear s_e = (H l)_e, an
equal and opposite pair (+s_e on its node I, -s_e on its node J), like its own end force.
A rigid motion of a straight, uniformly stretched wire leaves kappa at zero; the stress-free wire
is straight. The wire's ends carry no moment (no term at an end node: pinned), the wire runs on
through clamps and supports (every interior node has its term), steady arms and droppers have
none (docs/model.md).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def coefficients(h: np.ndarray, runs) -> tuple[np.ndarray, np.ndarray]:
    """For cable elements of reference lengths h (mc,) and wires `runs`, a list of (first, stop,
    EI) element ranges in wire order: each element's (previous, next) element in its wire (itself
    where there is none) and its row of H, (a_p, a_e, a_n) with
    s_e = a_e l_e - a_p l_p - a_n l_n. Elements outside every run (steady arms) get zeros."""
    mc = h.size
    nb = np.repeat(np.arange(mc)[:, None], 2, axis=1)
    a = np.zeros((mc, 3))
    for first, stop, EI in runs:
        if EI <= 0.0 or stop - first < 2:
            continue
        e = np.arange(first, stop)
        he = h[e]
        hp, hn = h[np.maximum(e - 1, first)], h[np.minimum(e + 1, stop - 1)]
        has_p, has_n = e > first, e < stop - 1
        kI = np.where(has_p, 2.0 * EI / (he * (hp + he)), 0.0)  # the hinge at node I
        kJ = np.where(has_n, 2.0 * EI / (he * (he + hn)), 0.0)  # at node J
        nb[e, 0] = np.where(has_p, e - 1, e)
        nb[e, 1] = np.where(has_n, e + 1, e)
        a[e] = np.stack([kI / hp, (kI + kJ) / he, kJ / hn], axis=1)
    return nb.astype(np.int32), a


def any_bending(a: np.ndarray) -> bool:
    return bool(np.any(a != 0.0))


def shear(a: np.ndarray, neighbours: np.ndarray, l: np.ndarray) -> np.ndarray:
    """Bending shear s (mc, 3) of every cable element at chords l (mc, 3), or at l + beta dv
    for its damping (the law is linear)."""
    return a[:, 1:2] * l - a[:, 0:1] * l[neighbours[:, 0]] - a[:, 2:3] * l[neighbours[:, 1]]


def energy(a: np.ndarray, neighbours: np.ndarray, l: np.ndarray) -> float:
    """Bending energy l.H l / 2 (J)."""
    return float(0.5 * np.sum(l * shear(a, neighbours, l)))


def chord_matrix(a: np.ndarray, neighbours: np.ndarray) -> sp.csr_matrix:
    """H (mc x mc), symmetric: E = l.H l / 2."""
    mc = a.shape[0]
    e = np.arange(mc)
    rows = np.concatenate([e, e, e])
    cols = np.concatenate([e, neighbours[:, 0], neighbours[:, 1]])
    vals = np.concatenate([a[:, 1], -a[:, 0], -a[:, 2]])
    keep = vals != 0.0
    return sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(mc, mc))


def node_matrix(a: np.ndarray, neighbours: np.ndarray, cable_nodes: np.ndarray, n_nodes: int) -> sp.csr_matrix:
    """The bending stiffness of one coordinate, C^T H C (n x n), C the chord operator (row e:
    -1 at node I, +1 at node J): the nodal forces are -(C^T H C) x in each of x, y and z."""
    mc = cable_nodes.shape[0]
    e = np.arange(mc)
    C = sp.csr_matrix((np.concatenate([-np.ones(mc), np.ones(mc)]),
                       (np.concatenate([e, e]), np.concatenate([cable_nodes[:, 0], cable_nodes[:, 1]]))),
                      shape=(mc, n_nodes))
    return (C.T @ chord_matrix(a, neighbours) @ C).tocsr()


def stiffness(node_matrix_: sp.csr_matrix) -> sp.csr_matrix:
    """C^T H C (`node_matrix`) for all three coordinates (3n x 3n, coordinate 3 node + k):
    d force / d x is its negative."""
    return sp.kron(node_matrix_, sp.identity(3), format="csr")
