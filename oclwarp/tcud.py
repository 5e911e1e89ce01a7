"""TCUD shape-finding (paper section II.C, Eqs. 6-11) with local dropper defects.

Unknowns: the FREE nodal coordinates, the steady-arm hinge heights and the unstrained length
of every element. Equations: equilibrium of every FREE and PRESCRIBED coordinate plus the two
anchor tensions. The prescribed coordinates are the design along-track positions of the wire
nodes, the contact-wire heights at droppers (pre-sag, Eq. 8, plus the defect dz, Eq. 7) and the
registration points' stagger and height (docs/model.md counts why the system is square).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .equilibrium import assemble
from .io import atomic_savez, read_npz
from .mesh import FREE, HINGE, PRESCRIBED, Mesh, build_mesh, registration_load
from .errors import InputFileError, ShapeError  # noqa: F401 - ShapeError is TCUD's error
from .model import Defect, Model

log = logging.getLogger("oclwarp.tcud")




@dataclass
class Shape:
    """A TCUD solution: the equilibrium configuration under dead load."""

    mesh: Mesh
    X: np.ndarray  # (n, 3) positions, m
    cable_l0: np.ndarray  # (mc,) unstrained lengths, m
    dropper_l0: np.ndarray  # (md,)
    cable_force: np.ndarray  # (mc, 3) end force at node I, N
    dropper_tension: np.ndarray  # (md,) N
    defects: tuple = ()
    converged: bool = True
    residual_history: list = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def iterations(self) -> int:
        return len(self.residual_history) - 1

    @property
    def max_residual_N(self) -> float:
        return self.residual_history[-1]

    def save(self, path, model: Model | None = None) -> None:
        """The shape as an .npz (`load_shape`); with model, its line's description too, so that a
        run on another line is refused."""
        m = self.mesh
        extra = {} if model is None else {"catenary_toml": np.array(catenary_toml(model.catenary))}
        atomic_savez(
            path, X=self.X, cable_l0=self.cable_l0, dropper_l0=self.dropper_l0, cable_force=self.cable_force,
            dropper_tension=self.dropper_tension, cable_nodes=m.cable_nodes, cable_group=m.cable_group,
            cable_EA=m.cable_EA, cable_w=m.cable_w, dropper_nodes=m.dropper_nodes, dropper_k=m.dropper_k,
            contact_wire_nodes=m.contact_wire_nodes, messenger_nodes=m.messenger_nodes,
            support_node=m.support_node, dropper_span=m.dropper_span, dropper_index=m.dropper_index,
            status=m.status, defects=np.array([(d.span, d.dropper, d.dz_m) for d in self.defects]).reshape(-1, 3),
            residual_history=np.asarray(self.residual_history), **extra,
        )


def catenary_toml(c) -> str:
    """A line's description as the TOML of its catenary table (what a shape depends on)."""
    from .model import model_to_toml

    return model_to_toml(Model(name="line", catenary=c))


def _differences(a: dict, b: dict, path: str = "") -> list:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _differences(va, vb, f"{path}{k}.")
        elif va != vb:
            out.append(f"{path}{k} {va!r} there, {vb!r} now")
    return out


def load_shape(path, mesh: Mesh, model: Model | None = None) -> Shape:
    """A shape that `Shape.save` wrote, on `mesh` (the same line's): an error names what differs.
    With model, the line the shape was solved for must be the model's (where the file says)."""
    z = read_npz(str(path))
    need = ("X", "cable_l0", "dropper_l0", "cable_force", "dropper_tension", "cable_nodes", "dropper_nodes", "defects")
    missing = [k for k in need if k not in z]
    if missing:
        raise InputFileError(f"shape {path}: not a saved shape (no {', '.join(missing)})", field="shape")
    if (z["X"].shape != (mesh.n_nodes, 3) or not np.array_equal(z["cable_nodes"], mesh.cable_nodes)
            or not np.array_equal(z["dropper_nodes"], mesh.dropper_nodes)):
        raise InputFileError(f"shape {path}: its mesh ({z['X'].shape[0]} nodes) is not the model's "
                             f"({mesh.n_nodes} nodes): save the shape of this model", field="shape")
    if model is not None and "catenary_toml" in z:
        from .model import tomllib  # tomli before Python 3.11

        there, now = (tomllib.loads(str(t)).get("catenary", {}) for t in (z["catenary_toml"], catenary_toml(model.catenary)))
        differ = _differences(there, now, "catenary.")
        if differ:
            raise InputFileError(f"shape {path} was solved for another line ({'; '.join(differ[:4])}"
                                 f"{'; ...' if len(differ) > 4 else ''}): solve the shape of this model",
                                 field="shape")
    elif model is not None:
        log.warning("shape %s does not say which line it was solved for (saved by an older oclwarp): its mesh "
                    "matches the model's, its data are not checked", path)
    defects = tuple(Defect(int(sp_), int(d), float(dz)) for sp_, d, dz in np.asarray(z["defects"]).reshape(-1, 3))
    return Shape(mesh=mesh, X=z["X"], cable_l0=z["cable_l0"], dropper_l0=z["dropper_l0"], cable_force=z["cable_force"],
                 dropper_tension=z["dropper_tension"], defects=defects)


def _design_targets(mesh: Mesh, defects) -> np.ndarray:
    X = mesh.X_design.copy()
    c = mesh.catenary
    Defect.check_all(defects, c)
    for d in defects:
        node = mesh.dropper_nodes[mesh.dropper_element(d.span, d.dropper), 0]
        X[node, 2] += d.dz_m
    if defects:  # restart the stiff steady arms from the loads the defects put on them
        X[_hinges(mesh), 2] = _hinge_height(mesh, X)
    return X


def _hinges(mesh: Mesh):
    return mesh.cable_nodes[mesh.support_arm, 0]


def _registration_loads(mesh: Mesh, X) -> tuple:
    """Every support's design pull-off and vertical load (`mesh.registration_load`) for targets X,
    each tension section's registrations on its own contact wire."""
    reg = mesh.support_node
    pull, lift = np.empty(len(reg)), np.empty(len(reg))
    for cw in mesh.contact_wires:
        on = np.isin(reg, cw)
        pull[on], lift[on] = registration_load(mesh.catenary, X, mesh.status, cw, reg[on], mesh.clamp_mass)
    return pull, lift


def _hinge_height(mesh: Mesh, X):
    """Steady-arm hinge heights that balance the registration loads of targets X."""
    pull, lift = _registration_loads(mesh, X)
    return X[mesh.support_node, 2] + mesh.catenary.steady_arm.length_m * lift / pull


# a registration whose design pull-off across the track is under this fraction of its vertical
# load leaves its steady arm (a cable element) steeper than about 84 degrees: where TCUD then
# fails, the contact wire's stagger is the likely cause, and its error says so (`_arm_hint`)
STEEP_ARM_PULL = 0.1


def _arm_hint(mesh: Mesh, X) -> str:
    """Why a design may not solve, where a steady arm stands almost vertical: its pull-off (the
    contact wire's zigzag about the registration, `mesh.registration_load`) against its vertical
    load, at the steepest arm; empty where every arm has pull enough."""
    reg = mesh.support_node
    pull, lift = _registration_loads(mesh, X)
    ratio = pull / np.abs(lift)
    k = int(np.argmin(ratio))
    if not ratio[k] < STEEP_ARM_PULL:
        return ""
    by = "under 1 N" if pull[k] <= 1.0 else f"only {pull[k]:.1f} N"  # (registration_load's floor)
    return (f"; the steady arm at support {int(mesh.support_index[k]) + 1} is pulled across the track by {by} "
            f"against its vertical load of {lift[k]:.1f} N (the contact wire's stagger there "
            f"{1e3 * X[reg[k], 1]:+.0f} mm): a steady arm is a cable element here, held in tension by the wire's "
            f"zigzag alone, so give a larger stagger_m, alternating from support to support (en50318's: 200 mm)")


def _initial_lengths(mesh: Mesh, X):
    lc = np.linalg.norm(X[mesh.cable_nodes[:, 1]] - X[mesh.cable_nodes[:, 0]], axis=1)
    cable_l0 = lc / (1.0 + mesh.cable_tension_guess / mesh.cable_EA)
    dropper_l0 = np.linalg.norm(X[mesh.dropper_nodes[:, 1]] - X[mesh.dropper_nodes[:, 0]], axis=1) - 1e-3
    return cable_l0, dropper_l0


def _unknowns(mesh: Mesh):
    """Equation rows (FREE and PRESCRIBED coordinates) and coordinate unknowns (FREE and HINGE)."""
    st = mesh.status.ravel()
    return np.flatnonzero((st == FREE) | (st == PRESCRIBED)), np.flatnonzero((st == FREE) | (st == HINGE))


def _jacobian(b, rows, xcols, nT):
    blocks = [[b.K_G[rows][:, xcols], b.K_L[rows]]]
    if nT:
        blocks.append([b.dT_dX[:, xcols], b.dT_dl0])
    return sp.bmat(blocks, format="csc")


class HealthyLine:
    """The healthy line's TCUD solution with its Jacobian factorised: the shape of a line with
    local defects is a correction of it (`solve_shape(..., healthy=)`). Pickles without the
    factorisation (SuperLU does not pickle); each process factorises on first use."""

    def __init__(self, shape: Shape):
        if shape.defects:
            raise ValueError("HealthyLine needs the shape of the line without defects")
        self.shape = shape
        self._lu = None
        self.hinge_height = _hinge_height(shape.mesh, _design_targets(shape.mesh, ()))  # the loads' estimate

    def __getstate__(self):
        return {"shape": self.shape, "_lu": None, "hinge_height": self.hinge_height}

    @property
    def lu(self):
        """SuperLU of the TCUD Jacobian at the healthy solution."""
        if self._lu is None:
            mesh, h = self.shape.mesh, self.shape
            rows, xcols = _unknowns(mesh)
            X = _design_targets(mesh, ())
            b = assemble(mesh, X, h.cable_l0, h.dropper_l0, h.cable_force, U=h.X - X, bilateral=True)
            self._lu = spla.splu(_jacobian(b, rows, xcols, len(mesh.tension_value)))
        return self._lu


ARM_TURN_REFACTOR_M = 1e-3  # hinge move beyond which the correction starts from a fresh Jacobian
# the correction refactorises where an iteration cuts the residual by less than this factor: a
# factorisation (an assembly with the Jacobian, then SuperLU) costs several chord iterations,
# so a steady contraction of 0.3-0.7 is cheaper to iterate through (default mesh, the study's
# default draw of 200, one worker: 37-43 ms a shape against 47-48 ms with 0.25,
# scripts/bench_host_prep.py)
SLOW_CONTRACTION = 0.7


def _correct(healthy: HealthyLine, mesh: Mesh, X, tol_N: float, max_iter: int, max_factorisations: int = 3):
    """Chord (modified) Newton from the healthy solution with its factorised Jacobian.

    A local defect moves the solution little, so the healthy Jacobian contracts the residual
    by a steady factor each iteration; an iteration costs a residual and two triangular solves
    instead of an assembly, a Jacobian and a factorisation (a tenth). Where it contracts slowly
    (a defect beside a stiff steady arm changes the arm's stiffness), the Jacobian is
    factorised anew at the current iterate, at most `max_factorisations` times; None if that
    does not converge (the full Newton from the design then runs)."""
    h = healthy.shape
    rows, xcols = _unknowns(mesh)
    nx, mc, nT = xcols.size, mesh.n_cables, len(mesh.tension_value)
    U0 = np.zeros_like(X)
    moves = (mesh.status == FREE) | (mesh.status == HINGE)
    U0[moves] = h.X[moves] - X[moves]
    U0[:, 2] += _defect_hat(mesh, X, h.X)
    # a defect beside a support turns its steady arm: move the hinge by what the loads predict
    hinges = _hinges(mesh)
    turn = _hinge_height(mesh, X) - healthy.hinge_height
    U0[hinges, 2] += turn

    def split(x):
        Uf = U0.ravel().copy()
        Uf[xcols] = x[:nx]
        return Uf.reshape(-1, 3), x[nx:nx + mc], x[nx + mc:]

    def balance(x, f, jacobian=False):
        U, cable_l0, dropper_l0 = split(x)
        try:
            b = assemble(mesh, X, cable_l0, dropper_l0, f, U=U, bilateral=True, jacobian=jacobian)
        except ArithmeticError:
            return None, np.inf, None
        R = _residual(mesh, b, rows)
        return b, float(np.abs(R).max()), R

    # ... and keep each arm's strain, or the stiff arm takes the hinge's move as a stretch
    arm = mesh.support_arm
    chord = lambda P: np.linalg.norm(P[mesh.cable_nodes[arm, 1]] - P[mesh.cable_nodes[arm, 0]], axis=1)
    cable_l0 = h.cable_l0.copy()
    cable_l0[arm] *= chord(X + U0) / chord(h.X)
    def factorised(x, f):  # the Jacobian at x, factorised
        return spla.splu(_jacobian(balance(x, f, jacobian=True)[0], rows, xcols, nT))

    x = np.concatenate([U0.ravel()[xcols], cable_l0, h.dropper_l0])
    b, r, R = balance(x, h.cable_force)
    if b is None:
        return None
    lu, factorisations, history = healthy.lu, 0, [r]
    if np.abs(turn).max() > ARM_TURN_REFACTOR_M:  # the turned arm's stiffness is far from the healthy one's
        factorisations += 1
        lu = factorised(x, h.cable_force)
    for it in range(max_iter):
        if r <= tol_N:
            return (*split(x), b, history)
        delta = lu.solve(-R)
        for _ in range(8):  # backtrack while the step raises the residual
            b1, r1, R1 = balance(x + delta, b.cable_force)
            if r1 < r:
                break
            delta *= 0.5
        accepted = r1 < r
        if accepted:
            x, b, r, R = x + delta, b1, r1, R1
            history.append(r)
        if r > tol_N and (not accepted or r > SLOW_CONTRACTION * history[-2]):
            if factorisations == max_factorisations:
                log.debug("TCUD correction did not converge: %s", history)
                return None
            factorisations += 1  # the healthy Jacobian is too far off here: take the current one
            lu = factorised(x, b.cable_force)
    return None


def _defect_hat(mesh: Mesh, X, X_healthy):
    """Contact-wire height change that carries each moved dropper point linearly to its
    neighbouring droppers (the chord iteration's start: no kink at the defect)."""
    out = np.zeros(mesh.n_nodes)
    for cw in mesh.contact_wires:
        pinned = np.flatnonzero(mesh.status[cw, 2] == PRESCRIBED)
        dz = X[cw[pinned], 2] - X_healthy[cw[pinned], 2]
        out[cw] = np.interp(mesh.X_design[cw, 0], mesh.X_design[cw[pinned], 0], dz)
        out[cw[pinned]] = 0.0  # prescribed: X holds them already
    return out


# past max_iter, Newton goes on while it makes headway: the residual must fall below PROGRESS_FACTOR
# of its value PROGRESS_WINDOW iterations before, up to MAX_TCUD_ITER in all. A feasible design far
# from the design geometry's start converges slowly under the line search (a contact wire
# staggered 0.05 m under a messenger's 0.2 m: 105 iterations on en50318); an infeasible one stalls
PROGRESS_WINDOW = 10
PROGRESS_FACTOR = 0.98
MAX_TCUD_ITER = 300


def solve_shape(model: Model, defects=(), *, mesh: Mesh | None = None, tol_N: float = 1e-7,
                max_iter: int = 30, guess: "Shape | None" = None, healthy: HealthyLine | None = None) -> Shape:
    """Newton iterations on Eq. (11) from the design geometry (or a warm-start shape): max_iter,
    then more while the residual still falls (PROGRESS_WINDOW, PROGRESS_FACTOR, MAX_TCUD_ITER).

    healthy: the factorised healthy line (of this mesh); a line with defects is then solved as
    its correction (`_correct`), to the same tolerance, and by the full Newton where that fails."""
    t0 = time.perf_counter()
    defects = tuple(defects)
    mesh = build_mesh(model.catenary) if mesh is None else mesh
    X = _design_targets(mesh, defects)
    if healthy is not None and defects:
        near = _correct(healthy, mesh, X, tol_N, 4 * max_iter)
        if near is not None:
            U, cable_l0, dropper_l0, b, history = near
            shape = Shape(mesh=mesh, X=X + U, cable_l0=cable_l0, dropper_l0=dropper_l0, cable_force=b.cable_force,
                          dropper_tension=b.dropper_tension, defects=defects, converged=True,
                          residual_history=history, wall_s=time.perf_counter() - t0)
            check_feasible(shape)
            return shape
        log.info("TCUD correction of the healthy line did not contract: full Newton")
    U = np.zeros_like(X)  # Newton moves U, so the chords keep full precision (equilibrium.chords)
    if guess is not None:
        moves = (mesh.status == FREE) | (mesh.status == HINGE)
        U[moves] = guess.X[moves] - X[moves]
        cable_l0, dropper_l0, f = guess.cable_l0.copy(), guess.dropper_l0.copy(), guess.cable_force.copy()
    else:
        cable_l0, dropper_l0 = _initial_lengths(mesh, X)
        f = None
    rows, xcols = _unknowns(mesh)
    mc, md = mesh.n_cables, mesh.n_droppers
    nT = len(mesh.tension_value)
    if rows.size + nT != xcols.size + mc + md:
        raise ShapeError(f"TCUD system is not square: {rows.size + nT} equations, "
                         f"{xcols.size + mc + md} unknowns")
    history = []
    b = assemble(mesh, X, cable_l0, dropper_l0, f, U=U, bilateral=True)
    try:  # a failure says why where a steady arm stands almost vertical (`_arm_hint`)
        for it in range(MAX_TCUD_ITER + 1):
            f = b.cable_force
            R = _residual(mesh, b, rows)
            history.append(float(np.abs(R).max()))
            log.info("TCUD iteration %d: max residual %.3e N", it, history[-1])
            if history[-1] <= tol_N:
                break
            back = min(PROGRESS_WINDOW, it)
            if it >= max_iter and (it == MAX_TCUD_ITER or not history[-1] < PROGRESS_FACTOR * history[-1 - back]):
                raise ShapeError(f"TCUD did not converge in {it} iterations (max residual {history[-1]:.3e} N, "
                                 f"{history[-1 - back]:.3e} N {back} iterations before): the design is likely "
                                 f"infeasible")
            J = _jacobian(b, rows, xcols, nT)
            try:
                delta = spla.splu(J).solve(-R)
            except RuntimeError as exc:
                raise ShapeError(f"TCUD Jacobian is singular ({exc}): check the design") from None
            U, cable_l0, dropper_l0, b = _line_search(mesh, X, U, cable_l0, dropper_l0, f, xcols, rows, delta,
                                                      history[-1])
    except ShapeError as exc:
        raise ShapeError(f"{exc}{_arm_hint(mesh, X)}", field=exc.field) from None
    shape = Shape(mesh=mesh, X=X + U, cable_l0=cable_l0, dropper_l0=dropper_l0, cable_force=f,
                  dropper_tension=b.dropper_tension, defects=defects, converged=True,
                  residual_history=history, wall_s=time.perf_counter() - t0)
    check_feasible(shape)
    return shape


def _residual(mesh, b, rows):
    return np.concatenate([b.residual.ravel()[rows], b.tension - mesh.tension_value])


def _line_search(mesh, X, U, cable_l0, dropper_l0, f, xcols, rows, delta, r0):
    """Backtrack the Newton step while it raises the residual (far from the solution only).

    Each trial is assembled with its Jacobian: the accepted one (nearly always the first)
    is the next iteration's assembly, so the residual is not evaluated twice."""
    mc = mesh.n_cables
    dl0 = delta[xcols.size:]
    l0 = np.concatenate([cable_l0, dropper_l0])
    alpha = 1.0
    shrink = dl0 < -0.5 * l0  # never let an element length collapse
    if shrink.any():
        alpha = min(1.0, float(np.min(0.5 * l0[shrink] / -dl0[shrink])))
    for _ in range(12):
        Uf = U.ravel().copy()
        Uf[xcols] += alpha * delta[:xcols.size]
        trial = (Uf.reshape(-1, 3), cable_l0 + alpha * dl0[:mc], dropper_l0 + alpha * dl0[mc:])
        try:
            b = assemble(mesh, X, trial[1], trial[2], f, U=trial[0], bilateral=True)
            r = float(np.abs(_residual(mesh, b, rows)).max())
        except ArithmeticError:
            b, r = None, np.inf
        if r < r0 or r < 1e-6:
            break
        alpha *= 0.5
    if b is None:
        raise ShapeError("TCUD line search found no finite trial: the design is likely infeasible")
    return (*trial, b)


def check_feasible(shape: Shape) -> None:
    """A dropper in compression or an element with a non-positive length cannot be built."""
    mesh = shape.mesh
    bad = np.flatnonzero(shape.dropper_tension <= 0.0)
    if bad.size:
        k = int(bad[np.argmin(shape.dropper_tension[bad])])
        span, idx = int(mesh.dropper_span[k]), int(mesh.dropper_index[k])
        dz = [d.dz_m for d in shape.defects if (d.span, d.dropper) == (span, idx)]
        why = (f" with its defect dz = {dz[0] * 1e3:+.1f} mm" if dz else "")
        every = ", ".join(f"{int(mesh.dropper_span[j])}:{int(mesh.dropper_index[j])} at "
                          f"{shape.X[mesh.dropper_nodes[j, 0], 0]:.2f} m ({shape.dropper_tension[j]:.1f} N)"
                          for j in bad)
        raise ShapeError(
            f"infeasible design: dropper {idx} of span {span} would have to push "
            f"(tension {shape.dropper_tension[k]:.1f} N < 0){why}; a dropper goes slack in compression, "
            f"so the contact wire cannot be held at that height. "
            f"{bad.size} dropper(s) affected in all (span:dropper at x, tension): {every}.")
    if np.any(shape.cable_l0 <= 0) or np.any(shape.dropper_l0 <= 0):
        raise ShapeError("infeasible design: an element would need a non-positive unstrained length")

