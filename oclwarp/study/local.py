"""A study's batches in this process: one after another on this process's engine, their host
preparation in a pool of processes LOOKAHEAD_BATCHES ahead (`prepare.Preparation.submit`), their
rows and writing in a thread one batch behind."""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

from ..prepare import Preparation
from .batch import StudyContext, analyse_batch, run_batch_on_engine

LOOKAHEAD_BATCHES = 2  # batches whose host preparation runs ahead of the engine


class LocalRunner:
    """The study's runner in one process (the same interface as `cluster.RayRunner`)."""

    def __init__(self, workers: int, record_samples=(), on_record=None):
        self.ctx, self.workers = None, workers
        self.record_samples, self.on_record = set(record_samples), on_record
        self.wait_s = 0.0  # the engine waiting for the host
        self.prep = None
        self.defect_sets = self.todo = self.batch_idx = None

    @property
    def host_processes(self) -> int:
        return self.workers

    def begin(self, spec: tuple, defect_sets, todo, batch_idx) -> None:
        """The study's context from its spec (model, speed, device, precision), and the host's
        work started on the first batches (while the engine runs the reference)."""
        self.ctx = ctx = StudyContext.build(*spec)
        self.defect_sets, self.todo, self.batch_idx = defect_sets, todo, batch_idx
        if todo:
            self.prep = Preparation(ctx.model, mesh=ctx.healthy.mesh, workers=self.workers,
                                    shapes={(): ctx.healthy})
            self.prep.use_basis(ctx.contact, ctx.healthy_start)
            self._submit_ahead(0)

    def _submit_ahead(self, j: int) -> None:
        for ahead in self.todo[j:j + LOOKAHEAD_BATCHES + 1]:
            if not self.prep.submitted(ahead):  # the slice starts at the batch not yet taken
                self.prep.submit(ahead, [self.defect_sets[i] for i in self.batch_idx[ahead]], self.ctx.contact)

    def reference_run(self) -> tuple:
        return self.ctx.reference_run()

    def run(self, finish, reference) -> None:
        """Every batch of `todo` against the healthy `reference` trace, each finished (written) by
        finish(k, rows, timing) in order. A batch's rows (its analysis) and their writing run in a
        thread while the engine runs the next batch (one batch behind at most: its error is
        raised before the batch after it runs)."""
        self.ctx.reference = reference
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="oclwarp-rows") as rows_thread:
            behind = None
            for j, k in enumerate(self.todo):
                self._submit_ahead(j)
                tw = time.perf_counter()
                solved = self.prep.take(k)
                self.wait_s += time.perf_counter() - tw
                rows, t, res, ok = run_batch_on_engine(self.ctx, self.defect_sets, self.batch_idx[k], solved,
                                                       self.record_samples)
                if self.on_record is not None and res is not None:
                    for q, i in enumerate(ok):
                        if i in self.record_samples:
                            self.on_record(res, q, i)
                if behind is not None:
                    behind.result()
                behind = rows_thread.submit(self._finish, finish, k, rows, t, res, ok)
            if behind is not None:
                behind.result()

    def _finish(self, finish, k, rows, t, res, ok) -> None:
        analyse_batch(self.ctx, self.defect_sets, rows, t, res, ok)
        finish(k, rows, t)

    def summary(self) -> dict:
        return {}

    def close(self) -> None:
        if self.prep is not None:
            self.prep.close()
