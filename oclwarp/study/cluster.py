"""A study's batches on a Ray cluster (`StudySettings.ray_address`), behind the interface of
`local.LocalRunner`.

Ray schedules, retries and moves the data; this module only says what runs where:
- one engine actor per GPU of the cluster (`num_gpus=1`: Ray gives each its own card, which it
  sees as cuda:0), or, for a study on the CPU, one per CPU slot asked for (`workers`); each
  keeps its Warp kernels compiled across batches;
- on a GPU study, host-preparation actors (each holding a `prepare.LineSolver`: the healthy
  factorisations made once per actor) on the CPU slots left, running LOOKAHEAD_BATCHES batches
  ahead of the engines; on a CPU study each engine prepares its own;
- the first engine runs the healthy line's reference (no process of its own, whose device,
  context and kernels would come up again);
- the driver (this process) alone writes the study's parts, atomically, as batches come back,
  so a resume, the table and the progress bar are those of a study in one process.
Faults: every actor restarts when its process or node dies, and the batch it held is retried
(`max_restarts`, `max_task_retries`); a batch is written once, when its result first arrives.
The cluster's nodes need oclwarp installed (the same version). Imported only for a study on Ray.
"""
from __future__ import annotations

import dataclasses
import logging
import time

import ray

from ..errors import ClusterError
from ..results import defect_key
from .batch import StudyContext, simulate_batch
from .local import LOOKAHEAD_BATCHES

log = logging.getLogger("oclwarp.study.cluster")

RETRIES = -1  # restart a dead actor, and retry what it held, as often as it takes


def _attach(solved: dict, mesh) -> dict:
    """Shapes back from another process carry no mesh (they share this one's)."""
    for p in solved.values():
        if p.shape is not None:
            p.shape = dataclasses.replace(p.shape, mesh=mesh)
    return solved


def _prepare(solver, keys, contact) -> list:
    return [solver.run(("line", key, contact)) for key in keys]


@ray.remote(max_restarts=RETRIES, max_task_retries=RETRIES)
class Engine:
    """One GPU's (or one CPU slot's) batches: the study's engine with its kernels kept compiled."""

    def __init__(self, spec: tuple, prepares: bool):
        self.ctx = StudyContext.build(*spec)
        self.solver = self.ctx.solver() if prepares else None

    def run(self, k, defect_sets, idx, reference, keys=None, *prepared):
        """Batch k: (k, rows, timing). reference: the healthy trace; keys, prepared: the host
        actors' results (lists, one per actor) for these defect keys in this order, or nothing
        (prepared here)."""
        t0 = time.perf_counter()
        self.ctx.reference = reference
        if keys is None:
            keys = list(dict.fromkeys(defect_key(defect_sets[i]) for i in idx))
            solved = dict(zip(keys, _prepare(self.solver, keys, self.ctx.contact)))
        else:
            solved = dict(zip(keys, [r for part in prepared for r in part]))
        _attach(solved, self.ctx.healthy.mesh)
        rows, timing, _, _ = simulate_batch(self.ctx, defect_sets, idx, solved)
        timing["in_engine_s"] = time.perf_counter() - t0
        return k, rows, timing

    def reference(self):
        """The healthy line's reference run, on this engine (its device and kernels already up)."""
        return self.ctx.reference_run()

    def pid(self):
        import os

        return os.getpid()


@ray.remote(max_restarts=RETRIES, max_task_retries=RETRIES)
class HostPrepActor:
    """TCUD shapes and static starts of samples (a CPU slot)."""

    def __init__(self, spec: tuple):
        ctx = StudyContext.build(*spec)
        self.solver, self.contact = ctx.solver(), ctx.contact

    def prepare(self, keys):
        return _prepare(self.solver, keys, self.contact)


def check_address(address: str) -> None:
    if not (address in ("local", "auto") or address.startswith("ray://") or ":" in address):
        raise ClusterError(f"ray_address {address!r} is out of range: allowed local (this machine), auto (the "
                           f"running cluster), ray://HOST:PORT or HOST:PORT", field="ray_address")


class RayRunner:
    """The study's engines and host actors on the cluster at `address`: connected first (before
    the study writes anything), the actors made as the study begins (`begin`), each building the
    study's context from its spec; the reference goes to the engines with every batch."""

    def __init__(self, address: str, device: str | None, workers: int | None):
        check_address(address)
        self.engines, self.hosts = [], []
        # where the time goes beside the engines' own (`summary`)
        self.seconds = {"connect": 0.0, "reference": 0.0, "batches": 0.0, "in_engines": 0.0}
        t0 = time.perf_counter()
        self.started_here = not ray.is_initialized()
        if self.started_here:
            kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
            try:
                if address == "local":
                    ray.init(num_cpus=workers, **kwargs)
                else:
                    ray.init(address=address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ClusterError(f"ray_address {address}: no Ray cluster to join there ({exc}); start one with "
                                   f"`ray start --head`, or use local for one on this machine",
                                   field="ray_address") from None
        self.seconds["connect"] = time.perf_counter() - t0
        res = ray.cluster_resources()
        self.cpus, self.gpus = int(res.get("CPU", 0)), int(res.get("GPU", 0))
        self.on_gpu = device is None and self.gpus > 0 or (device or "").startswith("cuda")
        if self.on_gpu and self.gpus == 0:
            self.close()
            raise ClusterError("the Ray cluster has no GPU; run the study on the CPU (device cpu)", field="device")
        self.ctx = None
        self.workers = workers
        self.defect_sets = self.todo = self.batch_idx = None

    def begin(self, ctx: StudyContext, defect_sets, todo, batch_idx) -> None:
        # each GPU engine sees its own card as cuda:0
        self.ctx = dataclasses.replace(ctx, device="cuda:0" if self.on_gpu else "cpu")
        self.spec = (ctx.model, ctx.speed_m_s, self.ctx.device, ctx.precision)  # what an actor builds it from
        self.defect_sets, self.todo, self.batch_idx = defect_sets, todo, batch_idx
        # the actors start now (where there are batches to run): their processes, devices and
        # contexts come up while the driver goes on, and the first engine runs the reference
        if todo:
            self._start()

    def _start(self) -> None:
        # each actor builds the study's context from its small spec (the healthy line, solved
        # the same way everywhere): constructor arguments inline, none in the object store that
        # a restart could lose
        ctx = self.spec
        if self.on_gpu:
            self.engines = [Engine.options(num_gpus=1, num_cpus=1).remote(ctx, False) for _ in range(self.gpus)]
            n_host = max(1, self.cpus - self.gpus if self.workers is None else self.workers)
            self.hosts = [HostPrepActor.options(num_cpus=1).remote(ctx) for _ in range(n_host)]
        else:
            n = max(1, self.cpus if self.workers is None else min(self.workers, self.cpus))
            self.engines = [Engine.options(num_cpus=1).remote(ctx, True) for _ in range(n)]
        log.info("Ray: %d engine(s) on %s, %d host actor(s)", len(self.engines), "GPU" if self.on_gpu else "CPU",
                 len(self.hosts))

    @property
    def host_processes(self) -> int:
        return len(self.hosts) or len(self.engines)

    def reference_run(self):
        t0 = time.perf_counter()
        if not self.engines:
            self._start()
        out = ray.get(self.engines[0].reference.remote())
        self.seconds["reference"] = time.perf_counter() - t0
        return out

    def _prepare(self, idx):
        """The batch's distinct samples split over the host actors: a list of result refs."""
        keys = list(dict.fromkeys(defect_key(self.defect_sets[i]) for i in idx))
        n = len(self.hosts)
        chunks = [keys[j::n] for j in range(n)]
        # interleaved chunks; the engine rebuilds the keys' order from them
        refs = [h.prepare.remote(c) for h, c in zip(self.hosts, chunks) if c]
        return refs, [c for c in chunks if c]

    def run(self, finish) -> None:
        """Every batch of `todo` on the engines, two in flight per engine, each finished (written)
        by `finish(k, rows, timing)` in the order they come back."""
        t0 = time.perf_counter()
        if not self.engines:
            self._start()
        sets, reference = ray.put(self.defect_sets), ray.put(self.ctx.reference)
        queue = list(self.todo)
        prepared = {}  # batch -> (refs, chunks) of its host preparation, submitted ahead
        inflight = {}  # result ref -> (batch, engine)

        def prepare_ahead():
            if not self.hosts:
                return
            for k in queue[:LOOKAHEAD_BATCHES * len(self.engines) + len(self.engines)]:
                if k not in prepared:
                    prepared[k] = self._prepare(self.batch_idx[k])

        def submit(e):
            k = queue.pop(0)
            if self.hosts:
                refs, chunks = prepared.pop(k)
                ref = self.engines[e].run.remote(k, sets, self.batch_idx[k], reference,
                                                 [key for c in chunks for key in c], *refs)
            else:
                ref = self.engines[e].run.remote(k, sets, self.batch_idx[k], reference)
            inflight[ref] = (k, e)

        prepare_ahead()
        for e in range(len(self.engines)):
            for _ in range(2):
                if queue:
                    submit(e)
        prepare_ahead()
        while inflight:
            ref = ray.wait(list(inflight), num_returns=1)[0][0]
            k, e = inflight.pop(ref)
            _, rows, t = ray.get(ref)
            self.seconds["in_engines"] += t.pop("in_engine_s")
            finish(k, rows, t)
            if queue:
                submit(e)
                prepare_ahead()
        self.seconds["batches"] = time.perf_counter() - t0

    def summary(self) -> dict:
        """The engines, and where the time went: connecting to the cluster; the reference run
        (the first engine's start-up in it); the batches from the first submitted to the last
        back, and the engines' time in them (the rest: the engines idle, scheduling and moving
        the data, less what one engine's overlap with another's hides)."""
        return {"ray_engines": len(self.engines), "ray_host_actors": len(self.hosts),
                "ray_engine_kind": "GPU" if self.on_gpu else "CPU",
                **{f"ray_{k}_s": v for k, v in self.seconds.items()}}

    def engine_pids(self) -> list:
        return ray.get([e.pid.remote() for e in self.engines])

    def close(self) -> None:
        for a in self.engines + self.hosts:
            ray.kill(a, no_restart=True)
        if self.started_here:
            ray.shutdown()
