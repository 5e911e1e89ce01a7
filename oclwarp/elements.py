"""Element laws of the overhead contact line, NumPy float64, vectorised over elements.

Cable: the elastic catenary of paper Eq. (1) in the corrected form of the element notes,
rewritten so that no difference of nearly equal numbers is formed (short, taut elements
make ln(Tj + f6) - ln(Ti - f3) a difference of two almost equal logarithms) and nothing is
divided by the weight w. The Warp kernels evaluate the same expressions (kernels/ocl.py, `cable_flex`).

Sign convention (paper Fig. 3): f = (f1, f2, f3) is the force the support at node I applies
to the element, l = x_J - x_I. The element then acts on node I with -f and on node J with
f - (0, 0, w*l0): the pair carries the element's weight.

Truss (dropper): paper Eq. (4) with E_t*A_t = k*l_t0, so that the tension is
k*(|l| - l_t0) for a dropper of spring rate k ("tensile rigidity", N/m) and zero in
compression (slack).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_PHI_SERIES = 1.0e-2


def log1p_ratio(a):
    """phi(a) = ln(1 + a)/a, smooth through a = 0 (series below 1e-2, error < 1e-13)."""
    a = np.asarray(a, dtype=float)
    small = np.abs(a) < _PHI_SERIES
    safe = np.where(small, 1.0, a)
    z = np.where(small, a, 0.0)  # (each branch from values it is meant for: no overflow in the one not taken)
    series = 1.0 - z * (1 / 2 - z * (1 / 3 - z * (1 / 4 - z * (1 / 5 - z / 6))))
    return np.where(small, series, np.log1p(safe) / safe)


@dataclass
class _CableTerms:
    """Intermediate terms of Eq. (1) shared by the chord and its flexibility."""

    f1: np.ndarray
    f2: np.ndarray
    f3: np.ndarray
    s: np.ndarray  # element weight w l0
    Ti: np.ndarray  # tension at I
    f6: np.ndarray
    Tj: np.ndarray  # tension at J
    Ti_m: np.ndarray  # Ti - f3, without cancellation
    Tj_p: np.ndarray  # Tj + f6, without cancellation
    S: np.ndarray  # Ti + Tj
    Gw: np.ndarray  # G / w


def _cable_terms(f, l0, w) -> _CableTerms:
    f1, f2, f3 = f[..., 0], f[..., 1], f[..., 2]
    s = w * l0
    h2 = f1 * f1 + f2 * f2
    Ti = np.sqrt(h2 + f3 * f3)
    f6 = s - f3
    Tj = np.sqrt(h2 + f6 * f6)
    # Ti - f3 and Tj + f6 without cancellation when the end force is steep (each quotient's
    # denominator 1 where its branch is not taken: a vertical end force there would divide 0 by 0)
    Ti_m = np.where(f3 > 0.0, h2 / np.where(f3 > 0.0, Ti + f3, 1.0), Ti - f3)
    Tj_p = np.where(f6 < 0.0, h2 / np.where(f6 < 0.0, Tj - f6, 1.0), Tj + f6)
    S = Ti + Tj
    c = 1.0 + (s - 2.0 * f3) / S
    Gw = l0 * c * log1p_ratio(s * c / Ti_m) / Ti_m
    return _CableTerms(f1, f2, f3, s, Ti, f6, Tj, Ti_m, Tj_p, S, Gw)


def cable_lengths(f, l0, EA, w, t=None):
    """Relative nodal distances l = x_J - x_I of catenary elements under end force f (Eq. 1).
    t: the `_cable_terms` of f where the caller has them."""
    t = _cable_terms(f, l0, w) if t is None else t
    e = l0 / EA
    lx = -t.f1 * (e + t.Gw)
    ly = -t.f2 * (e + t.Gw)
    lz = -t.f3 * e + 0.5 * t.s * e + l0 * (t.s - 2.0 * t.f3) / t.S
    return np.stack([lx, ly, lz], axis=-1)


def cable_flexibility(f, l0, EA, w, t=None):
    """F = dl/df (Eq. 2, 3x3 per element, symmetric) and dl/dl0 (3 per element)."""
    t = _cable_terms(f, l0, w) if t is None else t
    f1, f2, f3, s, Tj, S = t.f1, t.f2, t.f3, t.s, t.Tj, t.S
    e = l0 / EA
    P = l0 * ((2.0 * f3 - s) + f3 * (s - 2.0 * f3) / S - Tj) / ((Tj * t.Tj_p) * (t.Ti * t.Ti_m))  # (dG/df1)/(w f1)
    Q = l0 * (s - 2.0 * f3) / (S * t.Ti * Tj)  # (dG/df3)/w
    F = np.empty(f.shape[:-1] + (3, 3))
    F[..., 0, 0] = -e - t.Gw - f1 * f1 * P
    F[..., 1, 1] = -e - t.Gw - f2 * f2 * P
    F[..., 2, 2] = -e - l0 / Tj - f3 * Q
    F[..., 0, 1] = F[..., 1, 0] = -f1 * f2 * P
    F[..., 0, 2] = F[..., 2, 0] = -f1 * Q
    F[..., 1, 2] = F[..., 2, 1] = -f2 * Q
    g = 1.0 / EA + 1.0 / Tj
    dl_dl0 = np.stack([-f1 * g, -f2 * g, t.f6 * g], axis=-1)
    return F, dl_dl0


def cable_straight_guess(l, l0, EA, w):
    """End force of a straight elastic bar with the element's chord: a Newton start."""
    L = np.linalg.norm(l, axis=-1)
    T = np.maximum(EA * (L / l0 - 1.0), 1.0e-3 * EA)
    f = -(T / L)[..., None] * l
    f[..., 2] += 0.5 * w * l0
    return f


def cable_forces(l, l0, EA, w, f_guess=None, rtol=1e-10, max_iter=50):
    """Solve Eq. (1) for the end force f given the distances l: Newton on the flexibility.

    An element stops once its last Newton correction is below rtol of its tension, which
    (quadratic convergence) leaves the force exact to rounding; later iterations run on the
    elements still moving only (warm-started from a nearby solution, a few percent of a mesh
    after the first). Raises if an element does not converge.
    """
    l = np.asarray(l, dtype=float)
    f = cable_straight_guess(l, l0, EA, w) if f_guess is None else np.array(f_guess, dtype=float)
    shape = f.shape
    f = f.reshape(-1, 3)
    l = np.broadcast_to(l, shape).reshape(-1, 3)
    l0, EA, w = (np.broadcast_to(np.asarray(x, dtype=float), shape[:-1]).ravel() for x in (l0, EA, w))
    sel = slice(None)  # the elements still moving: all of them first (as views), then their indices
    for it in range(max_iter):
        fa, l0a, EAa, wa = f[sel], l0[sel], EA[sel], w[sel]
        t = _cable_terms(fa, l0a, wa)
        r = cable_lengths(fa, l0a, EAa, wa, t) - l[sel]
        F, _ = cable_flexibility(fa, l0a, EAa, wa, t)
        df = -sym3_solve(F, r)
        # keep the Newton step from flipping the tension (cables cannot push)
        step = np.linalg.norm(df, axis=-1)
        T = np.linalg.norm(fa, axis=-1)
        lim = np.minimum(1.0, 0.5 * T / np.maximum(step, 1e-300))
        f[sel] = fa + df * lim[..., None]
        still = step > rtol * T
        if not still.any():
            return f.reshape(shape), it + 1
        sel = np.flatnonzero(still) if it == 0 else sel[still]
    bad = int(sel[np.argmax(step[still] / T[still])])
    raise ArithmeticError(f"cable element {bad} did not converge in {max_iter} Newton iterations")


def sym3_solve(F, r):
    """F^-1 r for symmetric 3x3 blocks F (..., 3, 3) by cofactors, as kernels/ocl.py does
    (F is definite: no pivoting; a tenth of numpy's batched LU)."""
    F00, F11, F22 = F[..., 0, 0], F[..., 1, 1], F[..., 2, 2]
    F01, F02, F12 = F[..., 0, 1], F[..., 0, 2], F[..., 1, 2]
    C00, C01, C02 = F11 * F22 - F12 * F12, F02 * F12 - F01 * F22, F01 * F12 - F02 * F11
    C11, C12, C22 = F00 * F22 - F02 * F02, F01 * F02 - F00 * F12, F00 * F11 - F01 * F01
    det = F00 * C00 + F01 * C01 + F02 * C02
    r0, r1, r2 = r[..., 0], r[..., 1], r[..., 2]
    return np.stack([C00 * r0 + C01 * r1 + C02 * r2, C01 * r0 + C11 * r1 + C12 * r2,
                     C02 * r0 + C12 * r1 + C22 * r2], axis=-1) / det[..., None]


def cable_stiffness(f, l0, EA, w):
    """K_C = F^-1 = df/dl (3x3) and K_CL = df/dl0 (3) of Eq. (3)."""
    F, dl_dl0 = cable_flexibility(f, l0, EA, w)
    K = np.linalg.inv(F)
    return K, -np.einsum("...ij,...j->...i", K, dl_dl0)


def dropper_tension(l, l0, k, bilateral=False):
    """Dropper tension k*(|l| - l0); zero in compression unless bilateral (TCUD feasibility)."""
    L = np.linalg.norm(l, axis=-1)
    t = k * (L - l0)
    return t if bilateral else np.maximum(t, 0.0)


def dropper_stiffness(l, l0, k, bilateral=False):
    """d(t e)/dl (3x3) and d(t e)/dl0 (3) of Eq. (5): the force on node I is t*e, on J -t*e."""
    L = np.linalg.norm(l, axis=-1)
    e = l / L[..., None]
    taut = (L > l0) | bilateral
    ee = e[..., :, None] * e[..., None, :]
    K = k[..., None, None] * (ee + (1.0 - l0 / L)[..., None, None] * (np.eye(3) - ee))
    K = np.where(taut[..., None, None], K, 0.0)
    dl0 = np.where(taut[..., None], -k[..., None] * e, 0.0)
    return K, dl0
