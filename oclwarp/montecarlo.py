"""Batched defect Monte Carlo: sample scenarios, run them B at a time, stream rows to Parquet.

A study lives in `OUT.parquet` plus a work folder `OUT.parquet.parts/` holding the study's
manifest, the healthy reference trace and one Parquet part per finished batch, each written
atomically. Run the same command again and finished batches are skipped; a batch cut off
mid-way has no part and is redone; the final table is the parts in sample order, written
atomically, so nothing is duplicated.
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import math
import os
import socket
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import analysis
from .analysis import STAT_KEYS
from .analysis.detector import locate_defect
from .io import atomic_savez, atomic_write_bytes, atomic_write_text
from .model import Defect, Model, ModelError
from .pool import host_pool, progress_bar
from .results import Scenario, defect_key, run_plan
from .simulate import simulate
from .statics import contact_wire_point_load, start_key, static_contact, stiffness_lu
from .tcud import HealthyLine, ShapeError, solve_shape

log = logging.getLogger("oclwarp.montecarlo")

LOOKAHEAD_BATCHES = 2  # batches whose host preparation runs ahead of the GPU


@dataclass(frozen=True)
class DzDistribution:
    """dz of a defect, m: normal:MEAN_MM:STD_MM, uniform:LO_MM:HI_MM or choice:A_MM,B_MM,..."""

    kind: str
    a: tuple

    @classmethod
    def parse(cls, text: str) -> "DzDistribution":
        try:
            kind, rest = text.split(":", 1)
            vals = tuple(float(v) for v in rest.replace(",", ":").split(":"))
        except ValueError:
            raise ModelError(f"--dz-mm {text!r}: expected normal:MEAN:STD, uniform:LO:HI or choice:A,B,...") from None
        if kind not in ("normal", "uniform", "choice") or (kind != "choice" and len(vals) != 2) or not vals:
            raise ModelError(f"--dz-mm {text!r}: expected normal:MEAN:STD, uniform:LO:HI or choice:A,B,...")
        if not all(math.isfinite(v) for v in vals):
            raise ModelError(f"--dz-mm {text!r}: every value must be a finite number of mm")
        for v in vals if kind != "normal" else vals[:1]:
            if abs(v) > 100.0:
                raise ModelError(f"--dz-mm {text!r}: values are out of range: allowed -100 .. 100 mm")
        if kind == "uniform" and not vals[0] < vals[1]:
            raise ModelError(f"--dz-mm {text!r}: uniform:LO:HI needs LO < HI")
        if kind == "normal" and not 0.0 < vals[1] <= 100.0:
            raise ModelError(f"--dz-mm {text!r}: normal:MEAN:STD needs 0 < STD <= 100 mm")
        return cls(kind, vals)

    def draw(self, rng, n) -> np.ndarray:
        if self.kind == "normal":
            v = rng.normal(self.a[0], self.a[1], n)
        elif self.kind == "uniform":
            v = rng.uniform(self.a[0], self.a[1], n)
        else:
            v = rng.choice(np.asarray(self.a), n)
        return np.clip(v, -100.0, 100.0) * 1e-3


def sample_defects(model: Model, n: int, seed: int, dz: DzDistribution, defects_per_line: int = 1,
                   spans=None) -> list[tuple]:
    """n defect sets, reproducible from the seed: spans inside the analysis section, droppers
    1-9, dz from the distribution; no dropper twice in one line."""
    c = model.catenary
    if spans is None:
        x0, x1 = analysis.central_section(c.spans, c.span_length_m)
        spans = [s for s in range(1, c.spans + 1)
                 if (s - 1) * c.span_length_m >= x0 - 1e-9 and s * c.span_length_m <= x1 + 1e-9]
    nd = len(c.dropper_positions_m)
    if defects_per_line < 1 or defects_per_line > len(spans) * nd:
        raise ModelError(f"--defects-per-line {defects_per_line} is out of range: allowed 1 .. {len(spans) * nd}")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        cells = rng.choice(len(spans) * nd, defects_per_line, replace=False)
        dzs = dz.draw(rng, defects_per_line)
        out.append(tuple(sorted((Defect(int(spans[k // nd]), int(k % nd + 1), float(round(z, 6))) for k, z in zip(cells, dzs)),
                                key=lambda d: (d.span, d.dropper))))
    return out


def grid_defects(model: Model, spans, droppers, dz_mm) -> list[tuple]:
    """Every combination (one defect per line): for sweeps. A span, dropper or dz outside the
    line is an error (ModelError, naming it) before anything runs."""
    grid = [(Defect(s, d, z * 1e-3),) for s in spans for d in droppers for z in dz_mm]
    for (d,) in grid:
        try:
            d.check(model.catenary)
        except ModelError as exc:
            raise ModelError(f"--grid: {exc}") from None
    return grid


def peak_near(xs, fs, x_m: float, half_width_m: float) -> tuple[float, float]:
    """Largest force fs within half_width_m of x_m and the position xs where it is; (nan, nan)
    where no sample lies that close."""
    near = np.flatnonzero(np.abs(xs - x_m) <= half_width_m)
    if not near.size:
        return float("nan"), float("nan")
    k = near[np.argmax(fs[near])]
    return float(fs[k]), float(xs[k])


def local_peak(x, force, rate_hz, defects, catenary, filtered: analysis.Filtered | None = None) -> float:
    """Largest 20 Hz force within one dropper interval of any defective dropper (paper Fig. 12).
    filtered: the trace's `analysis.Filtered`, where the caller has it."""
    if filtered is None:
        filtered = analysis.Filtered.of(np.arange(len(x)) / rate_hz, x, force, rate_hz)
    xs, fs = filtered.x_m, filtered.force_N
    peaks = [peak_near(xs, fs, catenary.dropper_x(d.span, d.dropper), catenary.dropper_interval_m)[0] for d in defects]
    peaks = [p for p in peaks if not np.isnan(p)]
    return max(peaks) if peaks else float("nan")


class HostPrep:
    """TCUD shape and static start of every sample, solved ahead of the GPU in worker processes.

    Each batch is submitted while an earlier one runs on the GPU, so the host's work hides
    behind the engine's. A sample's shape is a correction of the healthy line's with the healthy
    Jacobian factorised once per worker (`tcud.HealthyLine`), and its static start one of the
    healthy start's with that start's factorised stiffness (`statics.static_contact(lu=)`): the
    defects lie in the analysis section, spans away from the start.
    workers <= 1: everything in this process, when asked for."""

    def __init__(self, model: Model, healthy, x0, set_force_N, guess, workers: int):
        self.context = (model, healthy, x0, set_force_N, guess)  # x0, set_force_N: (P,) the train's
        self.submitted = {}  # batch -> its defect keys
        self.futures = {}  # batch -> their futures (in a pool only)
        self.pool = host_pool(workers, initializer=_init_worker, initargs=(self.context,))

    def submit(self, batch: int, keys) -> None:
        self.submitted[batch] = list(dict.fromkeys(keys))
        if self.pool is not None:
            self.futures[batch] = [self.pool.submit(_prepare_job, key) for key in self.submitted[batch]]

    def take(self, batch: int) -> dict:
        """{defects key: Prepared} of a submitted batch."""
        keys = self.submitted.pop(batch)
        if self.pool is None:
            _init_worker(self.context)
            out = [_prepare_job(key) for key in keys]
        else:
            out = [f.result() for f in self.futures.pop(batch)]
        return attach_mesh(dict(zip(keys, out)), self.context[1].mesh)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)


_WORKER = {}


def _init_worker(context):
    """Factorise the healthy line's TCUD Jacobian and its start's stiffness once per process
    (SuperLU objects do not pickle, and the factorisations are a few of a sample's cost)."""
    if _WORKER.get("context") is context:
        return
    model, healthy, x0, set_force_N, guess = context
    load = contact_wire_point_load(healthy.mesh, x0, guess.contact_force_N)
    _WORKER.update(context=context, healthy=HealthyLine(healthy),
                   static_lu=stiffness_lu(healthy, guess.U, healthy.cable_force, load))


@dataclass
class Prepared:
    """A sample's TCUD shape and static start, or why it has none, and what each took."""

    shape: object | None
    start: object | None
    error: str | None
    tcud_s: float
    static_s: float


def _prepare_job(key) -> Prepared:
    model, healthy, x0, set_force_N, guess = _WORKER["context"]
    t0 = time.perf_counter()
    try:
        shape = solve_shape(model, key, mesh=healthy.mesh, healthy=_WORKER["healthy"])
    except (ShapeError, ModelError) as exc:
        return Prepared(None, None, str(exc), time.perf_counter() - t0, 0.0)
    t1 = time.perf_counter()
    try:
        start = static_contact(shape, x0, set_force_N, model.pantographs, guess, lu=_WORKER["static_lu"])
    except (ShapeError, ModelError) as exc:
        return Prepared(None, None, f"static start: {exc}", t1 - t0, time.perf_counter() - t1)
    # the parent holds the mesh: do not send it back with every shape
    return Prepared(dataclasses.replace(shape, mesh=None), start, None, t1 - t0, time.perf_counter() - t1)


def _write_parquet(table, path: Path) -> None:
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(table, buf)
    atomic_write_bytes(path, buf.getvalue())


def run_study(model: Model, defect_sets: list, out: str | Path, *, speed_m_s: float, batch: int = 256,
              device=None, precision: int = 32, workers=None, progress=True, stop_after_batches=None,
              study: dict | None = None, record_samples=(), on_record=None, ray_address: str | None = None) -> dict:
    """Run (or resume) a study; returns a summary. stop_after_batches: stop early (a test hook
    that stands for an interrupted run). record_samples: sample numbers whose node positions are
    kept; on_record(result, instance, sample) is called with each (the command line writes
    rerun recordings there). One process at a time per `out` (`StudyLock`); a resume must be
    the same study (`study_manifest`), else an error names what differs.
    ray_address: run the batches on Ray (`oclwarp.cluster`): "local" for a Ray instance on this
    machine, "auto" or "ray://host:port" for a running cluster; the same table either way."""
    if not 1 <= batch <= 65536:
        raise ModelError(f"--batch {batch} is out of range: allowed 1 .. 65536")
    if precision not in (32, 64):
        raise ModelError(f"--precision {precision} is out of range: allowed 32 or 64")
    if ray_address is not None and record_samples:
        raise ModelError("--rerun-samples with --ray: record those samples in one process (without --ray)")
    if ray_address is not None:
        try:
            from .cluster import check_address
        except ModuleNotFoundError as exc:
            if exc.name != "ray":
                raise
            raise ModelError("--ray needs Ray, which is not installed here: pip install 'oclwarp[cluster]'") from None
        check_address(ray_address)
    Scenario(speed_m_s).check(model)  # every input checked before anything is written
    for ds in defect_sets:
        Defect.check_all(ds, model.catenary)
    out = Path(out)
    parts = out.with_name(out.name + ".parts")
    manifest = study_manifest(model, defect_sets, speed_m_s=speed_m_s, batch=batch, precision=precision,
                              study=study or {})
    cluster = None
    if ray_address is not None:  # joined before anything is written
        from .cluster import RayStudy

        cluster = RayStudy(ray_address, device, workers)
    try:
        with StudyLock(out):
            _check_manifest(out, parts, manifest)
            return _run_locked(model, defect_sets, out, parts, manifest, speed_m_s=speed_m_s, batch=batch,
                               device=device, precision=precision, workers=workers, progress=progress,
                               stop_after_batches=stop_after_batches, record_samples=record_samples,
                               on_record=on_record, cluster=cluster)
    finally:
        if cluster is not None:
            cluster.close()


def study_manifest(model: Model, defect_sets, **options) -> dict:
    """What decides a study's table: the model's content (its TOML without the name), every
    option, the defect sets (the seed's draw) and the package version, with one fingerprint."""
    from . import __version__
    from .model import model_to_toml

    body = {"model_sha256": hashlib.sha256(model_to_toml(dataclasses.replace(model, name="")).encode()).hexdigest(),
            "model_name": model.name, "samples": len(defect_sets),
            "defects_sha256": hashlib.sha256(repr([defect_key(d) for d in defect_sets]).encode()).hexdigest(),
            "oclwarp_version": __version__,
            **{k: v for k, v in options.items() if k != "study"}, **options.get("study", {})}
    decides = {k: v for k, v in body.items() if k != "model_name"}
    body["fingerprint"] = hashlib.sha256(json.dumps(decides, sort_keys=True, default=str).encode()).hexdigest()
    return body


def _check_manifest(out: Path, parts: Path, manifest: dict) -> None:
    """A resume must be the same study: refuse one that differs, naming what differs."""
    mpath = parts / "manifest.json"
    if not mpath.exists():
        if out.exists():
            raise ModelError(f"--out {out}: a file is there that no study of this kind left; remove it or use "
                             f"another --out")
        return
    try:
        old = json.loads(mpath.read_text())
    except (OSError, ValueError) as exc:
        raise ModelError(f"{mpath}: unreadable study manifest ({exc}); remove {parts} to start afresh") from None
    if old.get("fingerprint") == manifest["fingerprint"]:
        return
    keys = sorted(k for k in set(old) | set(manifest)
                  if k not in ("fingerprint", "model_name") and old.get(k) != manifest.get(k))
    what = ", ".join(f"{k}: {old.get(k)!r} there, {manifest.get(k)!r} now" for k in keys)
    state = "a finished" if out.exists() else "an unfinished"
    raise ModelError(f"--out {out}: {state} study with other inputs is there ({what}); "
                     f"use another --out, or remove {out} and {parts}")


class StudyLock:
    """One process at a time on a study's --out: an OS file lock (filelock: fcntl/msvcrt,
    released by the OS when the holder dies, even by SIGKILL) beside it, and who holds it."""

    def __init__(self, out: Path):
        from filelock import FileLock

        self.path = out.with_name(out.name + ".lock")
        self.owner = out.with_name(out.name + ".lock.owner")
        self.lock = FileLock(str(self.path))

    def __enter__(self):
        from filelock import Timeout

        try:
            self.lock.acquire(timeout=0)
        except Timeout:
            try:
                who = self.owner.read_text().strip()
            except OSError:
                who = "another process"
            raise ModelError(f"{self.path.with_suffix('')}: {who} is running this study; wait for it to end "
                             f"or use another --out") from None
        atomic_write_text(self.owner, f"process {os.getpid()} on {socket.gethostname()} "
                                      f"(since {time.strftime('%Y-%m-%d %H:%M:%S')})")
        return self

    def __exit__(self, *exc):
        try:
            self.owner.unlink()
        except OSError:
            pass
        self.lock.release()
        return False


@dataclass
class StudyContext:
    """What every batch of a study shares: the line, its speed and its pantographs' set forces
    and start positions, the healthy shape and static start (from which each sample's are
    corrections), the engine's settings and the healthy reference trace (the leading
    pantograph's) the detector compares against."""

    model: Model
    speed_m_s: float
    set_force_N: np.ndarray  # (P,) every pantograph's, leading first
    x0: np.ndarray  # (P,) their start positions, m
    healthy: object  # tcud.Shape
    healthy_start: object  # statics.StaticStart
    device: str | None
    precision: int
    reference: tuple | None = None  # (x_m, contact_force_N)
    _filtered_reference: tuple | None = None  # (rate_hz, its analysis.Filtered)

    @property
    def host(self) -> tuple:
        """The host preparation's context (`_init_worker`)."""
        return (self.model, self.healthy, self.x0, self.set_force_N, self.healthy_start)

    def filtered_reference(self, rate_hz: float):
        """The reference trace's `analysis.Filtered` (made once; None without a reference)."""
        if self.reference is None:
            return None
        if self._filtered_reference is None or self._filtered_reference[0] != rate_hz:
            x, f = self.reference
            self._filtered_reference = (rate_hz, analysis.Filtered.of(np.arange(len(x)) / rate_hz, x, f, rate_hz))
        return self._filtered_reference[1]

    def reference_run(self) -> tuple:
        key = start_key((), self.set_force_N, self.model.pantographs)
        r = simulate(self.model, [Scenario(self.speed_m_s)], device=self.device, precision=self.precision,
                     shapes={(): self.healthy}, starts={key: self.healthy_start})
        return r.runs[0].x_m, r.runs[0].contact_force_N


def attach_mesh(solved: dict, mesh) -> dict:
    """Prepared samples back from a worker carry no mesh (they share the parent's)."""
    for r in solved.values():
        if r.shape is not None:
            r.shape.mesh = mesh
    return solved


def simulate_batch(ctx: StudyContext, defect_sets, idx, solved: dict, record_samples=()):
    """One batch: the samples `idx` whose shapes and starts are `solved` ({defects key:
    Prepared}) on the engine. Returns (rows {sample: row}, timing, the SimulationResult or None,
    the samples in its instance order)."""
    timing = {"tcud_s": sum(r.tcud_s for r in solved.values()), "static_s": sum(r.static_s for r in solved.values()),
              "shapes": len(solved), "engine_s": 0.0, "gpu_call_s": 0.0}
    rows = {i: {"status": solved[defect_key(defect_sets[i])].error or "ok"} for i in idx}
    ok = [i for i in idx if rows[i]["status"] == "ok"]
    if not ok:
        return rows, timing, None, ok
    train = ctx.model.pantographs
    shapes = {key: v.shape for key, v in solved.items() if v.shape is not None}
    starts = {start_key(key, ctx.set_force_N, train): v.start for key, v in solved.items() if v.shape is not None}
    record = {q: True for q, i in enumerate(ok) if i in set(record_samples)}
    tg = time.perf_counter()
    res = simulate(ctx.model, [Scenario(ctx.speed_m_s, defect_sets[i]) for i in ok], device=ctx.device,
                   precision=ctx.precision, shapes=shapes, starts=starts, workers=1, record=record)
    timing["gpu_call_s"] = time.perf_counter() - tg
    timing["engine_s"] = res.engine_wall_s
    # each run's leading trace was filtered by simulate (in one call for the batch), the reference once a study
    for i, run in zip(ok, res.runs):
        rows[i].update(_sample_row(run, res.rate_hz, defect_sets[i], ctx.filtered_reference(res.rate_hz),
                                   ctx.model.catenary, run.filtered))
    return rows, timing, res, ok


def _submit_ahead(prep, todo, j, defect_sets, batch_idx) -> None:
    """Keep the workers a batch or two ahead of batch todo[j]."""
    for ahead in todo[j:j + LOOKAHEAD_BATCHES + 1]:
        if ahead not in prep.futures:
            prep.submit(ahead, [defect_key(defect_sets[i]) for i in batch_idx[ahead]])


def _run_in_process(ctx, defect_sets, todo, batch_idx, finish, prep, record_samples, on_record, timing):
    """The batches one after another on this process's engine, their host preparation in
    `prep`'s pool LOOKAHEAD_BATCHES ahead."""
    for j, k in enumerate(todo):
        _submit_ahead(prep, todo, j, defect_sets, batch_idx)
        tw = time.perf_counter()
        solved = prep.take(k)
        timing["wait_s"] += time.perf_counter() - tw
        rows, t, res, ok = simulate_batch(ctx, defect_sets, batch_idx[k], solved, record_samples)
        if on_record is not None and res is not None:
            for q, i in enumerate(ok):
                if i in set(record_samples):
                    on_record(res, q, i)
        finish(k, rows, t)


def _run_locked(model, defect_sets, out, parts, manifest, *, speed_m_s, batch, device, precision, workers, progress,
                stop_after_batches, record_samples, on_record, cluster=None) -> dict:
    import pyarrow as pa

    parts.mkdir(parents=True, exist_ok=True)
    mpath = parts / "manifest.json"
    if not mpath.exists():
        atomic_write_text(mpath, json.dumps(manifest, indent=1))
    t0 = time.perf_counter()
    c = model.catenary
    healthy = solve_shape(model)
    train = model.pantographs
    set_force_N = Scenario(speed_m_s).set_forces_N(model)
    _, x0, _ = run_plan(c, speed_m_s, train_length_m=model.train_length_m)
    x_start = x0 - np.array(model.distances_m)
    ctx = StudyContext(model, speed_m_s, set_force_N, x_start, healthy,
                       static_contact(healthy, x_start, set_force_N, train), device, precision)
    if cluster is not None:
        cluster.ctx = ctx
    return _run_batches(ctx, cluster, defect_sets, out, parts, batch, workers, progress, stop_after_batches,
                        record_samples, on_record, t0, pa)


def _run_batches(ctx, cluster, defect_sets, out, parts, batch, workers, progress, stop_after_batches, record_samples,
                 on_record, t0, pa) -> dict:
    n_batches = (len(defect_sets) + batch - 1) // batch
    done_batches = {k for k in range(n_batches) if (parts / f"batch_{k:05d}.parquet").exists()}
    todo = [k for k in range(n_batches) if k not in done_batches]
    if stop_after_batches is not None:
        todo = todo[:stop_after_batches]
    workers = max(1, (os.cpu_count() or 2) - 1) if workers is None else workers  # one core drives the GPU
    batch_idx = {k: list(range(k * batch, min(len(defect_sets), (k + 1) * batch))) for k in todo}
    timing = {"tcud_s": 0.0, "static_s": 0.0, "shapes": 0, "wait_s": 0.0, "engine_s": 0.0, "gpu_call_s": 0.0}
    ran = []
    failed = 0
    bar = None

    def finish(k, rows, t):
        """A batch's rows: its part written atomically (the driver alone writes), the bar moved."""
        nonlocal failed
        idx = batch_idx[k]
        _write_parquet(_batch_table(idx, defect_sets, rows, len(ctx.model.train)), parts / f"batch_{k:05d}.parquet")
        done_batches.add(k)
        ran.append(k)
        for key in t:
            timing[key] += t[key]
        failed += sum(rows[i]["status"] != "ok" for i in idx)
        if bar:
            bar.set_postfix(failed=failed, refresh=False)
            bar.update(len(idx))

    # in one process the host's workers start on the first batches while the engine runs the
    # healthy reference
    prep = None if cluster is not None or not todo else HostPrep(ctx.model, ctx.healthy, ctx.x0, ctx.set_force_N,
                                                                 ctx.healthy_start, workers)
    try:
        if prep is not None:
            _submit_ahead(prep, todo, 0, defect_sets, batch_idx)
        ref_path = parts / "reference.npz"
        if ref_path.exists():
            z = np.load(ref_path)
            ctx.reference = (z["x_m"], z["contact_force_N"])
        else:
            log.info("the healthy line's reference run")
            ctx.reference = ctx.reference_run() if cluster is None else cluster.reference_run()
            atomic_savez(ref_path, x_m=ctx.reference[0], contact_force_N=ctx.reference[1])
        bar = progress_bar(total=len(defect_sets), initial=sum(min(batch, len(defect_sets) - k * batch)
                                                               for k in done_batches),
                           unit="sample", desc="montecarlo") if progress else None
        if cluster is not None:
            cluster.run(defect_sets, todo, batch_idx, finish)
        elif prep is not None:  # None: nothing left to run
            _run_in_process(ctx, defect_sets, todo, batch_idx, finish, prep, record_samples, on_record, timing)
    finally:
        if prep is not None:
            prep.close()
        if bar:
            bar.close()
    complete = len(done_batches) == n_batches
    if complete:
        import pyarrow.parquet as pq

        table = pa.concat_tables([pq.read_table(parts / f"batch_{k:05d}.parquet") for k in range(n_batches)])
        _write_parquet(table, out)
    n = timing["shapes"]
    wall = time.perf_counter() - t0
    run_now = sum(len(batch_idx[k]) for k in ran)
    summary = {"out": str(out), "complete": complete, "samples": len(defect_sets), "batches": n_batches,
               "batches_run_now": len(ran), "wall_s": wall, "samples_run_now": run_now,
               "samples_per_hour": 3600.0 * run_now / wall,
               "host_processes": workers if cluster is None else cluster.host_processes,
               # one process's rate; the host's is about host_processes times it
               "shapes_per_s_per_process": n / timing["tcud_s"] if timing["tcud_s"] > 0 else None,
               "static_starts_per_s_per_process": n / timing["static_s"] if timing["static_s"] > 0 else None,
               "gpu_wait_for_host_s": timing["wait_s"], "engine_s": timing["engine_s"],
               "simulate_calls_s": timing["gpu_call_s"]}
    if cluster is not None:
        summary.update(cluster.summary())
    if complete:
        summary.update(report_summary(out))
    return summary


def _sample_row(run, rate_hz, defects, reference, c, filtered=None) -> dict:
    """A sample's row; reference: the healthy trace, raw (x, force) or `analysis.Filtered`;
    filtered: the run's leading trace's `analysis.Filtered`, where the caller has it (else the
    local peak and the detector each filter it)."""
    if run.diverged_at_s is not None or run.stats is None:
        return {"status": f"diverged at t = {run.diverged_at_s} s"}
    row = dict(run.stats)
    for q, p in enumerate(run.trailing, start=2):  # the leading pantograph's are the plain columns
        row.update({f"pantograph{q}_{k}": v for k, v in (p.stats or {}).items()})
    row["local_peak_N"] = local_peak(run.x_m, run.contact_force_N, rate_hz, defects, c, filtered)
    det = locate_defect(run.x_m, run.contact_force_N, rate_hz, span_m=c.span_length_m,
                        dropper_interval_m=c.dropper_interval_m, reference=reference, filtered=filtered)
    row["detector_flagged"] = det.flagged
    row["detector_location_m"] = det.location_m
    row["detector_score"] = det.score
    true = [c.dropper_x(d.span, d.dropper) for d in defects]
    row["detector_hit"] = bool(det.flagged and min(abs(det.location_m - x) for x in true) <= c.dropper_interval_m)
    return row


def _batch_table(idx, defect_sets, rows, pantographs: int = 1):
    """The batch's columns: the defects, the leading pantograph's statistics, each further
    pantograph q's as pantograph{q}_<statistic>, the local peak and the detector (both on the
    leading pantograph's trace), the status."""
    import pyarrow as pa

    cols = {"sample": idx,
            "defect_span": [[d.span for d in defect_sets[i]] for i in idx],
            "defect_dropper": [[d.dropper for d in defect_sets[i]] for i in idx],
            "defect_dz_mm": [[d.dz_m * 1e3 for d in defect_sets[i]] for i in idx]}
    trailing = tuple(f"pantograph{q}_{k}" for q in range(2, pantographs + 1) for k in STAT_KEYS)
    for key in STAT_KEYS + trailing + ("local_peak_N", "detector_score", "detector_location_m"):
        cols[key] = pa.array([rows[i].get(key) for i in idx], type=pa.float64())
    for key in ("detector_flagged", "detector_hit"):
        cols[key] = pa.array([rows[i].get(key) for i in idx], type=pa.bool_())
    cols["status"] = [rows[i]["status"] for i in idx]
    return pa.table(cols)


def read_table(path) -> dict:
    """A study's Parquet table as columns, or a ModelError that names the file and the fault."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not Path(path).is_file():
        raise ModelError(f"{path}: no such file")
    try:
        t = pq.read_table(path).to_pydict()
    except (pa.ArrowException, OSError) as exc:
        raise ModelError(f"{path}: not a readable Parquet table ({exc})") from None
    missing = [k for k in ("status", "detector_hit", "local_peak_N") if k not in t]
    if missing:
        raise ModelError(f"{path}: not an oclwarp montecarlo table (no column {', '.join(missing)})")
    return t


def failure_reason(status: str) -> str:
    """A failed sample's status reduced to its kind (divergence, infeasible design, ...)."""
    return "diverged" if status.startswith("diverged") else status.split(":")[0].strip()


def report_summary(path) -> dict:
    t = read_table(path)
    status = t["status"]
    ok = [i for i, s in enumerate(status) if s == "ok"]
    hits = [t["detector_hit"][i] for i in ok]
    failures = dict(Counter(failure_reason(s) for s in status if s != "ok"))
    return {"ok": len(ok), "failed": len(status) - len(ok), "failures": failures,
            "detector_hit_rate": float(np.mean(hits)) if hits else None,
            "local_peak_N_range": [float(np.min([t["local_peak_N"][i] for i in ok])),
                                   float(np.max([t["local_peak_N"][i] for i in ok]))] if ok else None}
