"""Nodal force balance of the mesh and its analytic Jacobian (paper Eqs. 3, 5, 6).

`assemble` returns, for positions X and unstrained lengths, the out-of-balance force at every
nodal coordinate (internal element forces plus lumped gravity) and, on request, its sparse
derivatives with respect to the coordinates (K_G) and to the unstrained lengths (K_L), and the
anchor tensions of Eq. (9) with their derivatives. TCUD and the static solves share it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import bending
from . import elements as el
from .mesh import Mesh
from .model import GRAVITY


@dataclass
class Balance:
    residual: np.ndarray  # (n, 3) sum of forces on each node, N
    cable_force: np.ndarray  # (mc, 3) f at node I of each cable
    dropper_tension: np.ndarray  # (md,)
    K_G: sp.csr_matrix | None = None  # d residual / d X, (3n, 3n)
    K_L: sp.csr_matrix | None = None  # d residual / d l0, (3n, mc + md)
    tension: np.ndarray | None = None  # anchor tensions (Eq. 9)
    dT_dX: sp.csr_matrix | None = None
    dT_dl0: sp.csr_matrix | None = None


def dead_load(mesh: Mesh) -> np.ndarray:
    """Constant nodal loads: the clamps' weight and the balance weights' pull (the elements'
    weight rides with their length)."""
    load = mesh.end_load.copy()
    load[:, 2] -= GRAVITY * mesh.clamp_mass
    return load


def node_masses(mesh: Mesh, cable_l0: np.ndarray, dropper_l0: np.ndarray) -> np.ndarray:
    """Lumped nodal masses: half of every element at each end, the clamps and the balance
    weights reflected to the wire ends."""
    m = mesh.clamp_mass + mesh.end_mass
    mc = 0.5 * mesh.cable_w * cable_l0 / GRAVITY
    mt = 0.5 * mesh.dropper_w * dropper_l0 / GRAVITY
    for nodes, half in ((mesh.cable_nodes, mc), (mesh.dropper_nodes, mt)):
        np.add.at(m, nodes[:, 0], half)
        np.add.at(m, nodes[:, 1], half)
    return m


def _blocks(I, J, KJJ, bI, bJ, l0_offset):
    """COO triplets of the element blocks: d force_J/d x_J = KJJ, the others by symmetry."""
    ii = np.arange(3)
    rows, cols, vals = [], [], []
    for a, b, sgn in ((J, J, 1.0), (J, I, -1.0), (I, J, -1.0), (I, I, 1.0)):
        rows.append((3 * a[:, None, None] + ii[None, :, None]).repeat(3, axis=2).ravel())
        cols.append((3 * b[:, None, None] + ii[None, None, :]).repeat(3, axis=1).ravel())
        vals.append((sgn * KJJ).ravel())
    e = l0_offset + np.arange(len(I))
    lrows = np.concatenate([(3 * J[:, None] + ii).ravel(), (3 * I[:, None] + ii).ravel()])
    lcols = np.concatenate([np.repeat(e, 3), np.repeat(e, 3)])
    lvals = np.concatenate([bJ.ravel(), bI.ravel()])
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), lrows, lcols, lvals


def _gather(n, *pairs):
    """Sum of vectors onto nodes: pairs of (node ids, (k, 3) vectors); bincount, a tenth of the
    time of np.add.at."""
    idx = np.concatenate([p[0] for p in pairs])
    vals = np.concatenate([p[1] for p in pairs])
    return np.stack([np.bincount(idx, vals[:, k], minlength=n) for k in range(3)], axis=1)


def chords(X, U, nodes):
    """x_J - x_I as reference chord plus relative displacement: positions 500 m from the
    origin would otherwise round the chord of a 0.5 m element to 1e-13 m (1e-5 N of axial force)."""
    i, j = nodes[:, 0], nodes[:, 1]
    return (X[j] - X[i]) + (U[j] - U[i])


def assemble(mesh: Mesh, X, cable_l0, dropper_l0, cable_f_guess=None, *, U=None, bilateral=None,
             extra_load=None, jacobian=True) -> Balance:
    """Force balance at positions X + U (U: displacements from the reference X, may be None).
    bilateral: droppers that push as well as pull (None: as the model's droppers)."""
    n, mc, md = mesh.n_nodes, mesh.n_cables, mesh.n_droppers
    if bilateral is None:
        bilateral = not mesh.catenary.dropper.slack_in_compression
    U = np.zeros_like(X) if U is None else U
    ci, cj = mesh.cable_nodes[:, 0], mesh.cable_nodes[:, 1]
    ti, tj = mesh.dropper_nodes[:, 0], mesh.dropper_nodes[:, 1]
    lc = chords(X, U, mesh.cable_nodes)
    f, _ = el.cable_forces(lc, cable_l0, mesh.cable_EA, mesh.cable_w, cable_f_guess)
    s = mesh.cable_w * cable_l0
    lt = chords(X, U, mesh.dropper_nodes)
    Lt = np.linalg.norm(lt, axis=1)
    t = el.dropper_tension(lt, dropper_l0, mesh.dropper_k, bilateral)
    te = (t / Lt)[:, None] * lt
    wt = np.zeros((md, 3))
    wt[:, 2] = -0.5 * mesh.dropper_w * dropper_l0

    R = dead_load(mesh)
    if extra_load is not None:
        R += extra_load
    fJ = f.copy()
    fJ[:, 2] -= s
    R += _gather(n, (ci, -f), (cj, fJ), (ti, te + wt), (tj, -te + wt))
    if mesh.has_bending:  # each cable's bending shear: +s on node I, -s on node J
        sb = bending.shear(mesh.cable_bending, mesh.cable_neighbours, lc)
        R += _gather(n, (ci, sb), (cj, -sb))
    out = Balance(residual=R, cable_force=f, dropper_tension=t,
                  tension=np.linalg.norm(f[mesh.tension_cable], axis=1))
    if not jacobian:
        return out

    Kc, Kcl = el.cable_stiffness(f, cable_l0, mesh.cable_EA, mesh.cable_w)
    bJc = Kcl.copy()
    bJc[:, 2] -= mesh.cable_w
    Kt, Ktl = el.dropper_stiffness(lt, dropper_l0, mesh.dropper_k, bilateral)
    half_w = np.zeros((md, 3))
    half_w[:, 2] = -0.5 * mesh.dropper_w
    m_total = mc + md
    parts = [_blocks(ci, cj, Kc, -Kcl, bJc, 0),
             _blocks(ti, tj, -Kt, Ktl + half_w, -Ktl + half_w, mc)]
    r = np.concatenate([p[0] for p in parts])
    c = np.concatenate([p[1] for p in parts])
    v = np.concatenate([p[2] for p in parts])
    out.K_G = sp.csr_matrix((v, (r, c)), shape=(3 * n, 3 * n))
    if mesh.has_bending:
        out.K_G = out.K_G - mesh.bending_stiffness
    lr = np.concatenate([p[3] for p in parts])
    lcn = np.concatenate([p[4] for p in parts])
    lv = np.concatenate([p[5] for p in parts])
    out.K_L = sp.csr_matrix((lv, (lr, lcn)), shape=(3 * n, m_total))

    # anchor tensions |f| at node I of each wire's first element (Eq. 9)
    e_t = mesh.tension_cable
    ft = f[e_t]
    T = out.tension
    g = np.einsum("ki,kij->kj", ft / T[:, None], Kc[e_t])  # dT/dl
    k = np.arange(len(e_t))
    ii = np.arange(3)
    rows = np.repeat(k, 6)
    cols = np.concatenate([3 * cj[e_t][:, None] + ii, 3 * ci[e_t][:, None] + ii], axis=1).ravel()
    vals = np.concatenate([g, -g], axis=1).ravel()
    out.dT_dX = sp.csr_matrix((vals, (rows, cols)), shape=(len(e_t), 3 * n))
    out.dT_dl0 = sp.csr_matrix((np.einsum("ki,ki->k", ft / T[:, None], Kcl[e_t]), (k, e_t)),
                               shape=(len(e_t), m_total))
    return out
