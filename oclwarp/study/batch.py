"""One batch of a study on the engine, and what every batch shares (`StudyContext`)."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import analysis
from ..model import Model
from ..prepare import Contact, LineSolver, Preparation
from ..results import Scenario, defect_key, run_plan
from ..simulate import simulate
from ..statics import StaticStart
from ..tcud import Shape
from .metrics import sample_row

# a batch's time: the host's shapes and starts (summed over its processes), the engine's own time,
# the simulate call around it (the instances' set-up, the traces' filtering) and the rows' analysis
TIMING_KEYS = ("tcud_s", "static_s", "shapes", "engine_s", "gpu_call_s", "analysis_s")


@dataclass
class StudyContext:
    """What every batch of a study shares: the line, its speed, the train's contact at the start
    (every pantograph's start position and set force), the healthy shape and static start (from
    which each sample's are corrections), the engine's settings and the healthy reference trace
    (the leading pantograph's) the detector compares against."""

    model: Model
    speed_m_s: float
    contact: Contact
    healthy: Shape
    healthy_start: StaticStart
    device: str | None
    precision: int
    reference: tuple | None = None  # (x_m, contact_force_N)
    _filtered_reference: tuple | None = None  # (rate_hz, its analysis.Filtered)

    @staticmethod
    def build(model: Model, speed_m_s: float, device, precision: int) -> "StudyContext":
        """The healthy line, its start at the train's contact (the leading pantograph `run_plan`'s
        lead ahead of the section, the others behind it) and the engine's settings: the same in
        every process that builds it (a Ray actor builds its own)."""
        prep = Preparation(model, workers=1)
        _, x0, _ = run_plan(model.catenary, speed_m_s, train_length_m=model.train_length_m)
        contact = Contact.of(x0 - np.array(model.distances_m), Scenario(speed_m_s).set_forces_N(model),
                             model.pantographs)
        healthy_start = prep.basis_start(contact)
        return StudyContext(model, speed_m_s, contact, prep.healthy, healthy_start, device, precision)

    def solver(self) -> LineSolver:
        """The host preparation's solver: shapes and starts as corrections of the healthy ones."""
        return LineSolver(self.model, self.healthy.mesh, self.healthy, (self.contact, self.healthy_start))

    def preparation(self, shapes=None, starts=None) -> Preparation:
        """A Preparation that holds these lines (a batch's), solving nothing more in processes."""
        return Preparation(self.model, mesh=self.healthy.mesh, workers=1, shapes=shapes, starts=starts)

    def filtered_reference(self, rate_hz: float):
        """The reference trace's `analysis.Filtered` (made once; None without a reference)."""
        if self.reference is None:
            return None
        if self._filtered_reference is None or self._filtered_reference[0] != rate_hz:
            x, f = self.reference
            self._filtered_reference = (rate_hz, analysis.Filtered.of(np.arange(len(x)) / rate_hz, x, f, rate_hz))
        return self._filtered_reference[1]

    def reference_run(self) -> tuple:
        prep = Preparation(self.model, mesh=self.healthy.mesh, shapes={(): self.healthy},
                           starts={self.contact.key(()): self.healthy_start})
        r = simulate(self.model, [Scenario(self.speed_m_s)], device=self.device, precision=self.precision,
                     preparation=prep)
        return r.runs[0].x_m, r.runs[0].contact_force_N


def run_batch_on_engine(ctx: StudyContext, defect_sets, idx, solved: dict, record_samples=()):
    """One batch on the engine: the samples `idx` whose shapes and starts are `solved` ({defects
    key: prepare.Prepared}), each sample's status row; returns (rows {sample: row}, timing, the
    SimulationResult or None, the samples it ran in its instance order). Their rows' statistics
    follow in `analyse_batch`, which a runner may run beside the engine's next batch."""
    timing = {"tcud_s": sum(r.tcud_s for r in solved.values()), "static_s": sum(r.static_s for r in solved.values()),
              "shapes": len(solved), "engine_s": 0.0, "gpu_call_s": 0.0, "analysis_s": 0.0}
    rows = {i: {"status": solved[defect_key(defect_sets[i])].error or "ok"} for i in idx}
    ok = [i for i in idx if rows[i]["status"] == "ok"]
    if not ok:
        return rows, timing, None, ok
    prep = ctx.preparation({key: v.shape for key, v in solved.items() if v.ok},
                           {ctx.contact.key(key): v.start for key, v in solved.items() if v.ok})
    record = {q: True for q, i in enumerate(ok) if i in set(record_samples)}
    tg = time.perf_counter()
    res = simulate(ctx.model, [Scenario(ctx.speed_m_s, defect_sets[i]) for i in ok], device=ctx.device,
                   precision=ctx.precision, preparation=prep, record=record)
    timing["gpu_call_s"] = time.perf_counter() - tg
    timing["engine_s"] = res.engine_wall_s
    timing["layout"] = res.kernel["layout"]  # the study's summary names it
    return rows, timing, res, ok


def analyse_batch(ctx: StudyContext, defect_sets, rows, timing, res, ok) -> None:
    """The rows of the samples `ok` that `res` ran: statistics, local peak, detector (in place)."""
    if res is None:
        return
    # each run's leading trace was filtered by simulate (in one call for the batch), the reference once a study
    ta = time.perf_counter()
    for i, run in zip(ok, res.runs):
        rows[i].update(sample_row(run, res.rate_hz, defect_sets[i], ctx.filtered_reference(res.rate_hz),
                                  ctx.model.catenary, run.filtered))
    timing["analysis_s"] = time.perf_counter() - ta
