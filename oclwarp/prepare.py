"""Host preparation: the TCUD shapes and static starts that the engine starts a batch from.

`Preparation` is the one place that turns a model and defect sets into lines ready for the
engine. Every line comes back as a `Prepared`: its shape and, where a contact is asked for, its
static start, or why it cannot be built. The rules:
- the healthy line is solved first where it is asked for or where HEALTHY_FIRST or more lines
  are; every line with defects is then a correction of it (`tcud.HealthyLine`, its TCUD
  Jacobian factorised once a process);
- a static start at the contact of the basis (`Preparation.basis_start`: the healthy line's start
  there, its stiffness factorised once a process; with share_starts, the healthy start at a
  batch's most common contact), or with the heads where the basis's are where every frame spring
  rests at the static contact (`LineSolver.corrects`), is a correction of that start; any other is
  solved from the line's own TCUD configuration;
- each distinct line, and each distinct start, is solved once (the cache);
- lines are solved in a pool of forked processes where there are enough of them
  (`pool.RunnerPool`, each job naming the `LineSolver` it needs): one a call; or one kept open
  (a study's batches solved ahead of the engine: `submit`, `take`); or one that several
  preparations share (pool=: identification's design and its tension variants).
Each process solves with a `LineSolver`, which a Ray actor holds as well (`study.cluster`).
"""
from __future__ import annotations

import dataclasses
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from .errors import ModelError, OclwarpError, OptionError, ShapeError
from .mesh import Mesh, build_mesh
from .model import Model
from .pool import RunnerPool, host_workers
from .results import defect_key
from .statics import StaticStart, contact_wire_point_load, start_key, static_contact, stiffness_lu
from .tcud import HealthyLine, Shape, solve_shape

__all__ = ["Contact", "Prepared", "LineSolver", "Preparation", "HEALTHY_FIRST"]

HEALTHY_FIRST = 3  # lines with defects from which the healthy line is solved first, to correct it
POOL_FROM = 4  # jobs from which a synchronous call forks a pool


@dataclass(frozen=True)
class Contact:
    """Where a train first touches the line and how hard: per pantograph, leading first."""

    x_start_m: tuple  # (P,) m
    set_force_N: tuple  # (P,) N
    train: tuple  # (P,) model.Pantograph

    @staticmethod
    def of(x_start_m, set_force_N, train) -> "Contact":
        return Contact(tuple(float(x) for x in np.atleast_1d(x_start_m)),
                       tuple(float(f) for f in np.atleast_1d(set_force_N)), tuple(train))

    def key(self, defects) -> tuple:
        """The cache key of a start on the line with these defects (`statics.start_key`)."""
        return start_key(defects, self.set_force_N, self.train)


@dataclass
class Prepared:
    """A line ready for the engine, or why it cannot be built (`error`), and what each part took."""

    key: tuple  # the line's defects (`results.defect_key`)
    shape: Shape | None
    start: StaticStart | None = None
    failure: OclwarpError | None = None
    tcud_s: float = 0.0
    static_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.failure is None

    @property
    def error(self) -> str | None:
        """Why the line cannot be built (None where it can)."""
        return None if self.failure is None else str(self.failure)

    def check(self) -> "Prepared":
        """Itself, or its failure raised."""
        if self.failure is not None:
            raise self.failure
        return self


class LineSolver:
    """Solves a model's lines in one process: shapes as corrections of the healthy line where it
    is given, starts at the basis contact as corrections of the basis start. Pickles without its
    factorisations (SuperLU objects do not pickle); each process makes them on first use."""

    def __init__(self, model: Model, mesh: Mesh, healthy: Shape | None = None,
                 basis: tuple[Contact, StaticStart] | None = None):
        self.model, self.mesh, self.healthy, self.basis = model, mesh, healthy, basis
        self._healthy_line = None
        self._basis_lu = None

    def __getstate__(self):
        return {**self.__dict__, "_healthy_line": None, "_basis_lu": None}

    @property
    def healthy_line(self) -> HealthyLine | None:
        if self.healthy is not None and self._healthy_line is None:
            self._healthy_line = HealthyLine(self.healthy)
        return self._healthy_line

    @property
    def basis_lu(self):
        """The basis start's factorised stiffness."""
        if self._basis_lu is None:
            contact, start = self.basis
            load = contact_wire_point_load(self.mesh, np.array(contact.x_start_m), start.contact_force_N)
            self._basis_lu = stiffness_lu(self.healthy, start.U, self.healthy.cable_force, load)
        return self._basis_lu

    def shape(self, key) -> Prepared:
        t0 = time.perf_counter()
        try:
            shape = solve_shape(self.model, key, mesh=self.mesh, healthy=self.healthy_line)
        except (ShapeError, ModelError) as exc:
            return Prepared(key, None, failure=exc, tcud_s=time.perf_counter() - t0)
        return Prepared(key, shape, tcud_s=time.perf_counter() - t0)

    def corrects(self, contact: Contact) -> bool:
        """Whether a start at contact is solved as a correction of the basis start: at the basis
        contact; or, every frame spring at rest at the static contact (the start is then the
        wire's equilibrium under the set forces, whatever the pantograph's data), with the heads
        where the basis's are, at any set forces: chord iterations from the basis land on the
        same equilibrium."""
        if self.basis is None or self.healthy is None:
            return False
        b = self.basis[0]
        return b == contact or (b.x_start_m == contact.x_start_m and all(
            p.frame_spring_rest == "static_contact" for p in b.train + contact.train))

    def start(self, shape: Shape, contact: Contact) -> StaticStart:
        x, f = np.array(contact.x_start_m), np.array(contact.set_force_N)
        if self.corrects(contact):
            return static_contact(shape, x, f, contact.train, self.basis[1], lu=self.basis_lu)
        return static_contact(shape, x, f, contact.train)

    def line(self, key, contact: Contact) -> Prepared:
        """The line's shape and its start at contact."""
        p = self.shape(key)
        if not p.ok:
            return p
        t1 = time.perf_counter()
        try:
            p.start = self.start(p.shape, contact)
        except (ShapeError, ModelError) as exc:
            p.shape, p.failure = None, type(exc)(f"static start: {exc}")
        p.static_s = time.perf_counter() - t1
        return p

    def run(self, job) -> Prepared | StaticStart:
        """One job of a pool: ("shape", key), ("start", key, shape, contact) or ("line", key,
        contact); shapes come back without their mesh (the parent holds it)."""
        kind, key = job[0], job[1]
        if kind == "start":
            shape = dataclasses.replace(job[2], mesh=self.mesh)
            return self.start(shape, job[3])
        out = self.shape(key) if kind == "shape" else self.line(key, job[2])
        if out.shape is not None:
            out.shape = dataclasses.replace(out.shape, mesh=None)
        return out


class Preparation:
    """The shapes and starts of one model's lines, solved once each (see the module).

    shapes: {defects key: Shape} and starts: {`statics.start_key`: StaticStart} already solved
    (kept and added to); workers: processes (default: every core this process may use; 1 keeps the work here)."""

    def __init__(self, model: Model, *, mesh: Mesh | None = None, workers: int | None = None,
                 shapes: dict | None = None, starts: dict | None = None, share_starts: bool = False,
                 pool: RunnerPool | None = None):
        if workers is not None and not (isinstance(workers, int) and 1 <= workers <= 1024):
            raise OptionError(f"workers {workers!r} is out of range: allowed 1 .. 1024", field="workers")
        self.model = model
        self.mesh = build_mesh(model.catenary) if mesh is None else mesh
        self.workers = workers
        self.shapes = {} if shapes is None else shapes
        self.starts = {} if starts is None else starts
        self.failures = {}  # defects key -> why the line cannot be built
        self.basis = None  # (Contact, StaticStart) whose starts are corrections of the healthy one
        # share_starts: a batch's starts become corrections of one basis start (`_share_start`)
        self.share_starts = share_starts
        # pool: one to use, that others share (close() leaves it open); else one opened by submit
        # and kept until close(), or one a synchronous call
        self._pool, self._own_pool = pool, pool is None
        self._solver = None
        self._submitted = {}  # tag -> (keys, futures or None, contact)

    # -- the healthy line and the basis --------------------------------------------------------
    @property
    def healthy(self) -> Shape:
        """The healthy line's shape (solved on first use)."""
        if () not in self.shapes:
            self.shapes[()] = solve_shape(self.model, mesh=self.mesh)
        return self.shapes[()]

    def basis_start(self, contact: Contact) -> StaticStart:
        """The healthy line's start at contact, made the basis: every later start at that contact
        is a correction of it (a study's samples, whose defects lie spans away from the start)."""
        start = static_contact(self.healthy, np.array(contact.x_start_m), np.array(contact.set_force_N),
                               contact.train)
        self.use_basis(contact, start)
        return start

    def use_basis(self, contact: Contact, start: StaticStart) -> None:
        """Make a healthy start already solved (at contact) the basis of later starts there."""
        self.basis = (contact, start)
        self.starts[contact.key(())] = start

    def solver(self) -> LineSolver:
        """A LineSolver with what is known here (the healthy line, the basis), the same one while
        they stay the same (its factorisations made once)."""
        healthy = self.shapes.get(())
        if self._solver is None or self._solver.healthy is not healthy or self._solver.basis is not self.basis:
            self._solver = LineSolver(self.model, self.mesh, healthy, self.basis)
        return self._solver

    def _open_pool(self) -> RunnerPool | None:
        """The pool kept open (made on first use), None where one worker is asked for."""
        if self._pool is None:
            self._pool = RunnerPool.open(host_workers(self.workers))
        return self._pool

    # -- synchronous: shapes, then starts --------------------------------------------------------
    def lines(self, defect_sets) -> list[Prepared]:
        """Each line's shape, or why it cannot be built (nothing raised)."""
        keys = [defect_key(d) for d in defect_sets]
        todo = [k for k in dict.fromkeys(keys) if k not in self.shapes and k not in self.failures]
        if () not in self.shapes and (() in todo or len(todo) >= HEALTHY_FIRST):
            _ = self.healthy
            todo = [k for k in todo if k != ()]
        for p in self._map([("shape", k) for k in todo]):
            if p.ok:
                self.shapes[p.key] = dataclasses.replace(p.shape, mesh=self.mesh)
            else:
                self.failures[p.key] = p.failure
        return [Prepared(k, self.shapes.get(k), failure=self.failures.get(k)) for k in keys]

    def shapes_of(self, defect_sets) -> list[Shape]:
        """Each line's shape; the first line that cannot be built raises its error."""
        return [p.check().shape for p in self.lines(defect_sets)]

    def starts_of(self, defect_sets, contacts) -> list[StaticStart]:
        """The static start of each line (its shape solved first) at its contact."""
        if self.share_starts:
            self._share_start(contacts)
        shapes = self.shapes_of(defect_sets)
        keys = [c.key(d) for d, c in zip(defect_sets, contacts)]
        todo = {}
        for k, d, s, c in zip(keys, defect_sets, shapes, contacts):
            if k not in self.starts and k not in todo:
                todo[k] = ("start", defect_key(d), dataclasses.replace(s, mesh=None), c)
        self.starts.update(zip(todo, self._map(list(todo.values()))))
        return [self.starts[k] for k in keys]

    def _share_start(self, contacts) -> None:
        """A batch of POOL_FROM or more starts not all corrections of the basis makes the healthy
        line's start at its most common contact the basis: identification's probes (one set force
        and pantograph, their defects spans away from where the run starts), and its other lines
        where `LineSolver.corrects` says so, are then corrections of it, not full static solves."""
        solver = self.solver()
        if len(contacts) < POOL_FROM or all(solver.corrects(c) for c in contacts):
            return
        contact = Counter(contacts).most_common(1)[0][0]
        known = self.starts.get(contact.key(()))
        if known is None:
            self.basis_start(contact)
        else:
            self.use_basis(contact, known)

    def _map(self, jobs) -> list:
        """The jobs in order: in a pool of processes where there are POOL_FROM or more, else here."""
        if not jobs:
            return []
        solver = self.solver()
        workers = host_workers(self.workers)
        chunk = max(1, len(jobs) // (4 * min(workers, len(jobs))))
        pool = None
        if len(jobs) >= POOL_FROM:
            pool = self._pool if self._pool is not None else RunnerPool.open(min(workers, len(jobs)))
        if pool is None:
            out = [solver.run(j) for j in jobs]
        else:
            try:
                out = pool.map(solver, jobs, chunksize=chunk)
            finally:
                if pool is not self._pool:
                    pool.close()
        for p in out:
            if isinstance(p, Prepared) and p.shape is not None:
                p.shape = dataclasses.replace(p.shape, mesh=self.mesh)
        return out

    # -- asynchronous: a study's batches ahead of the engine -------------------------------------
    def submit(self, tag, defect_sets, contact: Contact) -> None:
        """Start solving these lines and their starts at contact in the pool (kept open across
        batches; `take(tag)` collects them). Without a pool the work waits for `take`."""
        keys = list(dict.fromkeys(defect_key(d) for d in defect_sets))
        pool, solver = self._open_pool(), self.solver()
        futures = None if pool is None else [pool.submit(solver, ("line", k, contact)) for k in keys]
        self._submitted[tag] = (keys, futures, contact)

    def submitted(self, tag) -> bool:
        return tag in self._submitted

    def take(self, tag) -> dict:
        """{defects key: Prepared} of a submitted batch (not cached: a study's lines are its own)."""
        keys, futures, contact = self._submitted.pop(tag)
        if futures is None:
            solver = self.solver()
            out = [solver.line(k, contact) for k in keys]
        else:
            out = [f.result() for f in futures]
            for p in out:
                if p.shape is not None:
                    p.shape = dataclasses.replace(p.shape, mesh=self.mesh)
        return dict(zip(keys, out))

    def close(self) -> None:
        """End the pool kept open (one given by pool= stays open: its owner closes it)."""
        if self._pool is not None and self._own_pool:
            self._pool.close()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
