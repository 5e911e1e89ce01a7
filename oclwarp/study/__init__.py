"""Batched defect Monte Carlo: draw defect sets, run them a batch at a time, stream rows to Parquet.

- `draw`: the defect sets (random from a seed, or a grid);
- `storage`: the study on disk (manifest, lock, parts, reference, reading the table);
- `batch`: one batch on the engine, and what every batch shares (`StudyContext`);
- `metrics`: a sample's row (statistics, local peak, detector) and a batch's table;
- `local`, `cluster`: the runners, in this process or on Ray, behind one interface;
- `run`: `StudySettings` and `run_study`, the orchestration (and `warm_up_kept_actors`, a cluster's
  actors brought up before its first study);
- `reports`: what a finished table says.
"""
from .draw import DzDistribution, grid_defects, sample_defects
from .reports import failure_reason, report_summary
from .run import StudySettings, run_study, warm_up_kept_actors
from .storage import StudyLock, read_table

__all__ = ["DzDistribution", "grid_defects", "sample_defects", "StudySettings", "run_study", "StudyLock",
           "read_table", "report_summary", "failure_reason", "warm_up_kept_actors"]
