"""A study from its settings to its table: `run_study(model, defect_sets, out, settings)`."""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

from ..errors import ClusterError, OptionError, check_range, check_speed
from ..model import Defect, Model
from ..pool import progress_bar, usable_cores
from ..results import Scenario
from .batch import TIMING_KEYS
from .local import LocalRunner
from .metrics import batch_table
from .reports import report_summary
from .storage import StudyFiles, StudyLock, study_manifest

log = logging.getLogger("oclwarp.study")

MAX_BATCH = 65536


@dataclass(frozen=True)
class StudySettings:
    """How a study runs. speed_m_s: the train's; batch: instances per engine launch; device None:
    CUDA where present; workers: host-preparation processes (default: every core this process
    may use but one, which drives the engine); ray_address: run the batches on Ray ("local" for a
    Ray instance on this machine, "auto" or "ray://host:port" for a running cluster; the same
    table either way; the actors stay for this process's next study on the cluster); ray_keep:
    on a running cluster, the actors also stay after this process ends, for the next driver's
    study (`cluster.release_kept_actors` ends them);
    record_samples: samples whose node positions are kept (for recordings); draw: how the defect
    sets were drawn (seed, distribution, ...), kept in the manifest; progress: a bar on stderr;
    stop_after_batches: stop early (a test hook that stands for an interrupted run)."""

    speed_m_s: float
    batch: int = 256
    device: str | None = None
    precision: int = 32
    workers: int | None = None
    ray_address: str | None = None
    ray_keep: bool = False
    record_samples: tuple = ()
    draw: dict = field(default_factory=dict)
    progress: bool = True
    stop_after_batches: int | None = None

    def check(self, model: Model) -> None:
        check_speed(self.speed_m_s)
        check_range("batch", self.batch, 1, MAX_BATCH, integer=True)
        if self.precision not in (32, 64):
            raise OptionError(f"precision {self.precision!r} is out of range: allowed 32 or 64", field="precision")
        if self.workers is not None:
            check_range("workers", self.workers, 1, 1024, integer=True)
        if self.ray_keep and self.ray_address is None:
            raise OptionError("ray_keep without ray_address: only actors on a Ray cluster can be kept",
                              field="ray_keep")
        if self.ray_address is not None and self.record_samples:
            raise OptionError("record_samples with ray_address: record those samples in one process (without Ray)",
                              field="record_samples")
        Scenario(self.speed_m_s).check(model)

    def host_workers(self) -> int:
        return max(1, usable_cores() - 1) if self.workers is None else self.workers

    def context_spec(self, model: Model) -> tuple:
        """What a study's context is built from (model, speed, device, precision): a runner's
        spec, which a warm-up and the studies after it must give alike for the actors to keep
        their contexts."""
        return model, self.speed_m_s, self.device, self.precision


def _cluster(what: str):
    """The module of the studies on Ray (`study.cluster`), imported only now; where Ray is not
    installed, an error that says `what` needs it."""
    try:
        from . import cluster
    except ModuleNotFoundError as exc:
        if exc.name != "ray":
            raise
        raise ClusterError(f"{what} needs Ray, which is not installed here: pip install 'oclwarp[cluster]'",
                           field="ray_address") from None
    return cluster


def _ray_runner(settings: StudySettings):
    return _cluster("a study on Ray").RayRunner(settings.ray_address, settings.device, settings.workers,
                                                settings.ray_keep)


def release_kept_actors(address: str) -> list:
    """End the actors that studies with ray_keep left on the Ray cluster at `address`
    (`cluster.release_kept_actors`); their names."""
    return _cluster("ending the kept actors").release_kept_actors(address)


def warm_up_kept_actors(model: Model, settings: StudySettings) -> dict:
    """Make the kept actors of settings.ray_address (a running cluster: ray_keep) and bring them up
    for a study of `model` at these settings (speed, device, precision), running none: the engines'
    processes, devices, kernels and contexts, the host actors' contexts (`cluster.RayRunner.warm_up`),
    so that the next studies with ray_keep there, the first included, pay none of their start-up.
    Returns where its time went (Ray's import and connection, the actors, their warm-up)."""
    if settings.ray_address is None:
        raise OptionError("a warm-up needs ray_address: the running cluster whose actors to bring up",
                          field="ray_address")
    if settings.ray_address == "local":
        raise ClusterError("a warm-up with ray_address local: a Ray instance started here ends with this process; "
                           "warm up a running cluster (auto or HOST:PORT)", field="ray_address")
    settings = dataclasses.replace(settings, ray_keep=True)
    settings.check(model)
    runner = _ray_runner(settings)
    try:
        return runner.warm_up(settings.context_spec(model))
    finally:
        runner.close()


def run_study(model: Model, defect_sets: list, out, settings: StudySettings, on_record=None) -> dict:
    """Run (or resume) a study; returns a summary. on_record(result, instance, sample) is called
    with each of settings.record_samples (the command line writes rerun recordings there). One
    process at a time per `out` (`storage.StudyLock`); a resume must be the same study
    (`storage.study_manifest`), else an error names what differs."""
    settings.check(model)  # every input checked before anything is written
    for ds in defect_sets:
        Defect.check_all(ds, model.catenary)
    files = StudyFiles(out)
    manifest = study_manifest(model, defect_sets, speed_m_s=settings.speed_m_s, batch=settings.batch,
                              precision=settings.precision, study=settings.draw)
    # a cluster is joined before anything is written
    runner = (_ray_runner(settings) if settings.ray_address is not None
              else LocalRunner(settings.host_workers(), settings.record_samples, on_record))
    try:
        with StudyLock(files.out):
            files.check_manifest(manifest)
            files.begin(manifest)
            return _run(model, defect_sets, files, settings, runner)
    finally:
        runner.close()


def _run(model, defect_sets, files: StudyFiles, settings: StudySettings, runner) -> dict:
    t0 = time.perf_counter()
    spec = settings.context_spec(model)
    batch = settings.batch
    n_batches = (len(defect_sets) + batch - 1) // batch
    batch_idx = {k: list(range(k * batch, min(len(defect_sets), (k + 1) * batch))) for k in range(n_batches)}
    done = files.done(batch_idx)
    todo = [k for k in range(n_batches) if k not in done]
    if settings.stop_after_batches is not None:
        todo = todo[:settings.stop_after_batches]
    timing = dict.fromkeys(TIMING_KEYS, 0.0)
    seconds = dict.fromkeys(("start", "reference", "writing"), 0.0)  # the driver's own, beside the batches'
    ran, failed, bar = [], 0, None
    layouts = set()  # the engine's kernel layouts of the batches run now (kernel:block_dim:parts)

    def finish(k, rows, t):
        """A batch's rows: its part written atomically (the driver alone writes), the bar moved."""
        nonlocal failed
        idx = batch_idx[k]
        tw = time.perf_counter()
        files.write_part(k, batch_table(idx, defect_sets, rows, len(model.train)))
        seconds["writing"] += time.perf_counter() - tw
        done.add(k)
        ran.append(k)
        if "layout" in t:  # (none where no sample of the batch could run)
            layouts.add(t.pop("layout"))
        for key in t:
            timing[key] += t[key]
        failed += sum(rows[i]["status"] != "ok" for i in idx)
        if bar:
            bar.set_postfix(failed=failed, refresh=False)
            bar.update(len(idx))

    try:
        ts = time.perf_counter()
        runner.begin(spec, defect_sets, todo, batch_idx)
        seconds["start"] = time.perf_counter() - ts
        reference = files.read_reference()
        if reference is None:
            log.info("the healthy line's reference run")
            ts = time.perf_counter()
            reference = runner.reference_run()
            files.write_reference(reference)
            seconds["reference"] = time.perf_counter() - ts
        if settings.progress:
            bar = progress_bar(total=len(defect_sets), unit="sample", desc="montecarlo",
                               initial=sum(min(batch, len(defect_sets) - k * batch) for k in done))
        if todo:
            runner.run(finish, reference)
    finally:
        if bar:
            bar.close()
    complete = len(done) == n_batches
    if complete:
        tw = time.perf_counter()
        files.write_table(n_batches)
        seconds["writing"] += time.perf_counter() - tw
    n = timing["shapes"]
    wall = time.perf_counter() - t0
    run_now = sum(len(batch_idx[k]) for k in ran)
    summary = {"out": str(files.out), "complete": complete, "samples": len(defect_sets), "batches": n_batches,
               "batches_run_now": len(ran), "wall_s": wall, "samples_run_now": run_now,
               "samples_per_hour": 3600.0 * run_now / wall, "host_processes": runner.host_processes,
               # one process's rate; the host's is about host_processes times it
               "shapes_per_s_per_process": n / timing["tcud_s"] if timing["tcud_s"] > 0 else None,
               "static_starts_per_s_per_process": n / timing["static_s"] if timing["static_s"] > 0 else None,
               # where the wall went: the runner's start (in one process the healthy line and the host's
               # pool), the reference run, then each batch's wait for the host and its simulate call (the
               # engine's own time in it); its rows' analysis and the parts' writing (in one process in
               # a thread beside the engine's next batch), and the table's
               "start_s": seconds["start"], "reference_s": seconds["reference"],
               "gpu_wait_for_host_s": getattr(runner, "wait_s", 0.0), "engine_s": timing["engine_s"],
               "simulate_calls_s": timing["gpu_call_s"], "analysis_s": timing["analysis_s"],
               "writing_s": seconds["writing"], "engine_layouts": sorted(layouts), **runner.summary()}
    if complete:
        summary.update(report_summary(files.out))
    return summary
