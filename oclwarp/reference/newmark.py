"""Newmark average-acceleration integration of pantograph and OCL, float64, SciPy sparse LU.

Per step, Newton iterations on the coupled residual of the free wire coordinates and the three
coordinates of each pantograph q of the train:
  M a + alpha M v + beta K_t v - F(u) - sum_q N_q^T Fc_q = 0          (wire)
  m_p a_p + C_p v_p + K_p y_q - (F0_q + k1 y1_rest,q) e_1 + Fc_q e_3 = 0   (pantograph q)
with a = 4/dt^2 (u - u_n) - 4/dt v_n - a_n, v = 2/dt (u - u_n) - v_n, F the nodal forces of
equilibrium.assemble (unilateral droppers), K_t = -dF/du its analytic tangent and
Fc_q = kc max(0, y3_q - w) the penalty contact on the contact wire under head q (linear shape
functions N_q). The damping tangent's own dependence on u is left out of the Jacobian (it only
slows Newton a little). Shares the model, mesh, element laws and static start with the engine;
shares none of its kernels.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import analysis
from ..equilibrium import assemble, node_masses
from ..errors import ShapeError
from ..model import Model
from ..results import PantographTrace, Run, Scenario, passage_window_m, run_plan
from ..statics import static_contact
from ..tcud import solve_shape

log = logging.getLogger("oclwarp.reference")


@dataclass
class ReferenceRun(Run):
    """A Run plus what the implicit solve cost."""

    wall_s: float = 0.0
    newton_iterations: int = 0
    dt_s: float = 0.0


def _contacts(wires, x, U, y3):
    """On each contact wire (nodes, reference x, reference height) that spans x: its element's
    nodes under the head, their shape functions and the penalty gap (negative: overlap)."""
    out = []
    for cw, xs, zeta in wires:
        if x <= xs[0] or x >= xs[-1]:
            continue
        k = int(np.searchsorted(xs, x, side="right") - 1)
        xi = (x - xs[k]) / (xs[k + 1] - xs[k])
        w = (1 - xi) * (zeta[k] + U[cw[k], 2]) + xi * (zeta[k + 1] + U[cw[k + 1], 2])
        out.append(((cw[k], cw[k + 1]), (1 - xi, xi), w - y3))
    return out


def simulate_reference(model: Model, scenario: Scenario, *, dt_s: float = 2.5e-4, rate_hz: float = 1000.0,
                       section_m=None, lead_spans: float = 3.0, duration_s: float | None = None,
                       tol_N: float = 1e-5, max_iter: int = 40, shape=None) -> ReferenceRun:
    """One run of the implicit reference (every pantograph of the model's train); samples at
    rate_hz are point values at step ends."""
    t_wall = time.perf_counter()
    scenario.check(model)
    c = model.catenary
    shape = solve_shape(model, scenario.defects) if shape is None else shape
    mesh = shape.mesh
    v_train = scenario.speed_m_s
    distances = np.array(model.distances_m)
    train = scenario.train(model)
    P = len(train)
    F0 = scenario.set_forces_N(model)
    section, x0, duration = run_plan(c, v_train, section_m, lead_spans, duration_s, model.train_length_m)
    per_sample = max(1, round(1.0 / (rate_hz * dt_s)))
    dt = 1.0 / (rate_hz * per_sample)
    n_samples = int(np.ceil(duration * rate_hz))
    x_start = x0 - distances
    start = static_contact(shape, x_start, F0, train)
    U = start.U
    y = start.y.ravel().copy()  # 3 per pantograph
    dofs = mesh.free_dofs
    nd = dofs.size
    m_node = node_masses(mesh, shape.cable_l0, shape.dropper_l0)
    M = np.repeat(m_node, 3)[dofs]
    m_p = np.concatenate([[p.lower_frame_mass_kg, p.upper_frame_mass_kg, p.head_mass_kg] for p in train])
    K_p = sp.block_diag([_chain(p.lower_frame_stiffness_N_per_m, p.upper_frame_stiffness_N_per_m,
                                p.head_stiffness_N_per_m) for p in train]).toarray()
    C_p = sp.block_diag([_chain(p.lower_frame_damping_N_s_per_m, p.upper_frame_damping_N_s_per_m,
                                p.head_damping_N_s_per_m) for p in train]).toarray()
    lift = np.zeros(3 * P)  # the set force and k1's rest on each lower frame
    lift[0::3] = F0 + np.array([p.lower_frame_stiffness_N_per_m for p in train]) * start.frame_rest_m
    alpha, beta = c.rayleigh_alpha_per_s, c.rayleigh_beta_s
    H = c.contact_wire_height_m
    wires = [(cw, mesh.X_design[cw, 0], shape.X[cw, 2] - H) for cw in mesh.contact_wires]
    pos = {int(d) // 3: i for i, d in enumerate(dofs) if d % 3 == 2}  # node -> row of its z
    u = U.ravel()[dofs].copy()
    v, a = np.zeros(nd), np.zeros(nd)
    vp, ap = np.zeros(3 * P), np.zeros(3 * P)
    f = shape.cable_force
    out = {k: np.empty((P, n_samples)) for k in ("force", "x", "head", "frame")}
    uplift = np.empty((n_samples, mesh.support_node.size))
    iters = 0
    Ufull = U.copy()

    def residual(u, y, xp, Kd, un, vn, an, yn, vpn, apn, f, jacobian):
        """Coupled residual (and its Jacobian) at the trial state u, y; xp: the heads' positions."""
        a = 4 / dt**2 * (u - un) - 4 / dt * vn - an
        v = 2 / dt * (u - un) - vn
        ap = 4 / dt**2 * (y - yn) - 4 / dt * vpn - apn
        vp = 2 / dt * (y - yn) - vpn
        Ufull.ravel()[dofs] = u
        b = assemble(mesh, shape.X, shape.cable_l0, shape.dropper_l0, f, U=Ufull)
        Kt = -b.K_G[dofs][:, dofs]
        r_w = M * a + alpha * M * v + beta * (Kd @ v) - b.residual.ravel()[dofs]
        r_p = m_p * ap + C_p @ vp + K_p @ y - lift
        rows, cols, vals = [], [], []
        fc = np.zeros(P)
        for q, con in ((q, con) for q in range(P) for con in _contacts(wires, xp[q], Ufull, y[3 * q + 2])):
            if con[2] >= 0.0:
                continue
            kc, h = train[q].contact_stiffness_N_per_m, nd + 3 * q + 2  # h: the row of head q
            (ia, ib), (na, nb), gap = con
            fw = -kc * gap  # this wire's share; fc[q] sums the wires under head q
            fc[q] += fw
            r_p[3 * q + 2] += fw
            # contact-wire nodes that move (an anchor at the end of the wire does not)
            moving = [(pos[i], n_) for i, n_ in ((ia, na), (ib, nb)) if i in pos]
            for r_, n_ in moving:
                r_w[r_] -= n_ * fw
            # d fc / d u_z(a, b) = -kc N, d fc / d y3 = kc
            for r_, n_ in moving:
                for c_, m_ in moving:
                    rows.append(r_)
                    cols.append(c_)
                    vals.append(kc * n_ * m_)
                rows += [r_, h]
                cols += [h, r_]
                vals += [-kc * n_, -kc * n_]
            rows.append(h)
            cols.append(h)
            vals.append(kc)
        R = np.concatenate([r_w, r_p])
        J = None
        if jacobian:
            J_w = sp.diags(M * (4 / dt**2 + 2 * alpha / dt)) + Kt + (2 * beta / dt) * Kd
            J_p = np.diag(m_p * 4 / dt**2) + 2 / dt * C_p + K_p
            J = sp.bmat([[J_w, None], [None, sp.csr_matrix(J_p)]], format="csr")
            if vals:
                J = J + sp.csr_matrix((vals, (rows, cols)), shape=J.shape)
        return R, J, fc, b.cable_force, (a, v, ap, vp), Kt

    b0 = assemble(mesh, shape.X, shape.cable_l0, shape.dropper_l0, f, U=U)
    Kt_start = -b0.K_G[dofs][:, dofs]
    for step in range(n_samples * per_sample):
        t1 = (step + 1) * dt
        xp = x_start + v_train * t1
        prev = (u.copy(), v.copy(), a.copy(), y.copy(), vp.copy(), ap.copy())
        # the damping matrix is the tangent at the step's start: a dropper going slack inside
        # the step would otherwise switch its damping force off discontinuously
        Kd = Kt_start
        R, J, fc, f, kin, _ = residual(u, y, xp, Kd, *prev, f, True)
        for it in range(max_iter):
            d = spla.splu(J.tocsc()).solve(-R)
            # backtrack while the step raises the residual: a dropper or the contact switching
            # between slack and taut makes full Newton steps cycle
            r0, lam = float(np.abs(R).max()), 1.0
            while True:
                R1, J1, fc1, f1, kin1, Kt1 = residual(u + lam * d[:nd], y + lam * d[nd:], xp, Kd, *prev, f, True)
                if float(np.abs(R1).max()) < r0 or lam < 1 / 64:
                    break
                lam *= 0.5
            u, y = u + lam * d[:nd], y + lam * d[nd:]
            R, J, fc, f, kin, Kt_start = R1, J1, fc1, f1, kin1, Kt1
            iters += 1
            if float(np.abs(R).max()) < tol_N or lam * float(np.abs(d).max()) < 1e-11:
                break
        else:
            kbad = int(np.argmax(np.abs(R)))
            log.warning("stalled at dof %s (node %s) of %d, residual %s", kbad, dofs[kbad] // 3 if kbad < nd else "panto", nd, R[kbad])
            raise ShapeError(f"reference solver: Newton did not converge at t = {t1:.4f} s "
                             f"(residual {np.abs(R).max():.2e} N); use a smaller dt_s")
        a, v, ap, vp = kin
        if (step + 1) % per_sample == 0:
            k = (step + 1) // per_sample - 1
            out["force"][:, k], out["x"][:, k] = fc, xp
            out["head"][:, k], out["frame"][:, k] = y[2::3], y[0::3] - start.frame_rest_m
            uplift[k] = Ufull[mesh.support_node, 2]
    t = (np.arange(n_samples) + 1) / rate_hz
    window = passage_window_m(distances, c.typical_span_m)
    traces = [PantographTrace(float(distances[q]), float(F0[q]), out["x"][q], out["force"][q], out["head"][q],
                              out["frame"][q], analysis.contact_stats(t, out["x"][q], out["force"][q], rate_hz, section,
                                                                      uplift, mesh.support_x, window))
              for q in range(P)]
    log.info("reference: %d steps, %d Newton iterations, %.1f s", n_samples * per_sample, iters,
             time.perf_counter() - t_wall)
    return ReferenceRun.from_traces(scenario, t, traces, uplift, None, wall_s=time.perf_counter() - t_wall,
                                    newton_iterations=iters, dt_s=dt)


def _chain(k1, k2, k3) -> np.ndarray:
    """The three-mass chain's matrix of springs (or dampers) k1 (to the car body), k2, k3."""
    return np.array([[k1 + k2, -k2, 0.0], [-k2, k2 + k3, -k3], [0.0, -k3, k3]])
