"""Batched defect Monte Carlo: sample scenarios, run them B at a time, stream rows to Parquet.

A study lives in `OUT.parquet` plus a work folder `OUT.parquet.parts/` holding the study's
manifest, the healthy reference trace and one Parquet part per finished batch, each written
atomically. Run the same command again and finished batches are skipped; a batch cut off
mid-way has no part and is redone; the final table is the parts in sample order, written
atomically, so nothing is duplicated.
"""
from __future__ import annotations

import io
import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import analysis
from .analysis.detector import DROPPER_INTERVAL_M, locate_defect
from .io import atomic_savez, atomic_write_bytes, atomic_write_text
from .model import Defect, Model, ModelError
from .simulate import Scenario, _map, defect_key, simulate
from .tcud import ShapeError, solve_shape

log = logging.getLogger("oclwarp.montecarlo")

STAT_KEYS = ("mean_N", "std_N", "max_N", "min_N", "stat_max_N", "stat_min_N", "contact_loss_pct", "max_uplift_mm")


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
        for v in vals if kind != "normal" else vals[:1]:
            if abs(v) > 100.0:
                raise ModelError(f"--dz-mm {text!r}: values are out of range: allowed -100 .. 100 mm")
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
    """Every combination (one defect per line): for sweeps."""
    return [(Defect(s, d, z * 1e-3),) for s in spans for d in droppers for z in dz_mm]


def local_peak(x, force, rate_hz, defects, catenary) -> float:
    """Largest 20 Hz force within one dropper interval of any defective dropper (paper Fig. 12)."""
    t = np.arange(len(x)) / rate_hz
    _, xs, fs = analysis.filtered_at_stats_rate(t, x, force, rate_hz)
    peaks = []
    for d in defects:
        xd = catenary.dropper_x(d.span, d.dropper)
        sel = np.abs(xs - xd) <= DROPPER_INTERVAL_M
        if sel.any():
            peaks.append(float(fs[sel].max()))
    return max(peaks) if peaks else float("nan")


def _shape_job(job):
    # from the design geometry, not warm from the healthy shape: measured, the warm start needs
    # 3-17 Newton iterations against a steady 6 from the design (the defect's kink is far from
    # the healthy solution), so it is no faster
    model, key, mesh = job
    try:
        return solve_shape(model, key, mesh=mesh), None
    except (ShapeError, ModelError) as exc:
        return None, str(exc)


class Progress:
    """A one-line progress bar on stderr: samples done, samples per second, time left."""

    def __init__(self, total, done=0, stream=sys.stderr):
        self.total, self.done, self.t0, self.start_done, self.stream = total, done, time.perf_counter(), done, stream

    def update(self, n):
        self.done += n
        dt = time.perf_counter() - self.t0
        rate = (self.done - self.start_done) / dt if dt > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        width = 30
        fill = int(width * self.done / max(self.total, 1))
        self.stream.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} samples, "
                          f"{rate:.1f} samples/s, {left:.0f} s left ")
        self.stream.flush()
        if self.done >= self.total:
            self.stream.write("\n")


def _write_parquet(table, path: Path) -> None:
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(table, buf)
    atomic_write_bytes(path, buf.getvalue())


def run_study(model: Model, defect_sets: list, out: str | Path, *, speed_m_s: float, batch: int = 256,
              device=None, precision: int = 32, workers=None, progress=True, stop_after_batches=None,
              study: dict | None = None, rerun_samples=(), rerun_dir=None) -> dict:
    """Run (or resume) a study; returns a summary. stop_after_batches: stop early (a test hook
    that stands for an interrupted run). rerun_samples: sample numbers whose wire motion is
    written to rerun recordings rerun_dir/sample_NNNNNN.rrd."""
    import pyarrow as pa

    if not 1 <= batch <= 65536:
        raise ModelError(f"--batch {batch} is out of range: allowed 1 .. 65536")
    out = Path(out)
    parts = out.with_name(out.name + ".parts")
    parts.mkdir(parents=True, exist_ok=True)
    manifest = {"model": model.name, "spans": model.catenary.spans, "speed_m_s": speed_m_s, "batch": batch,
                "precision": precision, "samples": len(defect_sets), **(study or {})}
    mpath = parts / "manifest.json"
    if mpath.exists():
        old = json.loads(mpath.read_text())
        if old != manifest:
            raise ModelError(f"{out}: an unfinished study with other settings is there ({parts}); "
                             f"remove it or use another --out")
    else:
        atomic_write_text(mpath, json.dumps(manifest, indent=1))
    t0 = time.perf_counter()
    c = model.catenary
    healthy = solve_shape(model)
    ref_path = parts / "reference.npz"
    if ref_path.exists():
        z = np.load(ref_path)
        reference = (z["x_m"], z["contact_force_N"])
    else:
        r = simulate(model, [Scenario(speed_m_s)], device=device, precision=precision, shapes={(): healthy})
        reference = (r.runs[0].x_m, r.runs[0].contact_force_N)
        atomic_savez(ref_path, x_m=reference[0], contact_force_N=reference[1])
    n_batches = (len(defect_sets) + batch - 1) // batch
    done_batches = {k for k in range(n_batches) if (parts / f"batch_{k:05d}.parquet").exists()}
    bar = Progress(len(defect_sets), sum(min(batch, len(defect_sets) - k * batch) for k in done_batches)) \
        if progress else None
    shape_time, shape_count, ran = 0.0, 0, 0
    for k in range(n_batches):
        if k in done_batches:
            continue
        if stop_after_batches is not None and ran >= stop_after_batches:
            break
        idx = list(range(k * batch, min(len(defect_sets), (k + 1) * batch)))
        keys = [defect_key(defect_sets[i]) for i in idx]
        todo = list(dict.fromkeys(keys))
        ts = time.perf_counter()
        solved = dict(zip(todo, _map(_shape_job, [(model, key, healthy.mesh) for key in todo], workers)))
        shape_time += time.perf_counter() - ts
        shape_count += len(todo)
        ok = [i for i, key in zip(idx, keys) if solved[key][0] is not None]
        shapes = {key: s for key, (s, _) in solved.items() if s is not None}
        rows = {i: {"status": solved[defect_key(defect_sets[i])][1] or "ok"} for i in idx}
        if ok:
            record = {j: True for j, i in enumerate(ok) if i in set(rerun_samples)}
            res = simulate(model, [Scenario(speed_m_s, defect_sets[i]) for i in ok], device=device,
                           precision=precision, shapes=shapes, workers=workers, record=record)
            if record:
                from viz.rerun_log import log_run  # rerun only when recordings are asked for

                for j in record:
                    log_run(res, j, Path(rerun_dir) / f"sample_{ok[j]:06d}.rrd")
            for i, run in zip(ok, res.runs):
                row = rows[i]
                if run.diverged_at_s is not None or run.stats is None:
                    row["status"] = f"diverged at t = {run.diverged_at_s} s"
                    continue
                row.update(run.stats)
                row["local_peak_N"] = local_peak(run.x_m, run.contact_force_N, res.rate_hz, defect_sets[i], c)
                det = locate_defect(run.x_m, run.contact_force_N, res.rate_hz, reference=reference)
                row["detector_flagged"] = det.flagged
                row["detector_location_m"] = det.location_m
                row["detector_score"] = det.score
                true = [c.dropper_x(d.span, d.dropper) for d in defect_sets[i]]
                row["detector_hit"] = bool(det.flagged and min(abs(det.location_m - x) for x in true)
                                           <= DROPPER_INTERVAL_M)
        cols = {"sample": idx,
                "defect_span": [[d.span for d in defect_sets[i]] for i in idx],
                "defect_dropper": [[d.dropper for d in defect_sets[i]] for i in idx],
                "defect_dz_mm": [[d.dz_m * 1e3 for d in defect_sets[i]] for i in idx]}
        for key in STAT_KEYS + ("local_peak_N", "detector_score", "detector_location_m"):
            cols[key] = pa.array([rows[i].get(key) for i in idx], type=pa.float64())
        for key in ("detector_flagged", "detector_hit"):
            cols[key] = pa.array([rows[i].get(key) for i in idx], type=pa.bool_())
        cols["status"] = [rows[i]["status"] for i in idx]
        _write_parquet(pa.table(cols), parts / f"batch_{k:05d}.parquet")
        done_batches.add(k)
        ran += 1
        if bar:
            bar.update(len(idx))
    complete = len(done_batches) == n_batches
    if complete:
        import pyarrow.parquet as pq

        table = pa.concat_tables([pq.read_table(parts / f"batch_{k:05d}.parquet") for k in range(n_batches)])
        _write_parquet(table, out)
    summary = {"out": str(out), "complete": complete, "samples": len(defect_sets), "batches": n_batches,
               "batches_run_now": ran, "wall_s": time.perf_counter() - t0,
               "shapes_per_s": shape_count / shape_time if shape_time > 0 else None}
    if complete:
        summary.update(report_summary(out))
    return summary


def report_summary(path) -> dict:
    import pyarrow.parquet as pq

    t = pq.read_table(path).to_pydict()
    status = t["status"]
    ok = [i for i, s in enumerate(status) if s == "ok"]
    hits = [t["detector_hit"][i] for i in ok]
    return {"ok": len(ok), "failed": len(status) - len(ok),
            "detector_hit_rate": float(np.mean(hits)) if hits else None,
            "local_peak_N_range": [float(np.min([t["local_peak_N"][i] for i in ok])),
                                   float(np.max([t["local_peak_N"][i] for i in ok]))] if ok else None}


def report_pngs(path, out_dir) -> list[Path]:
    """Local peak against dropper position and dz (paper Fig. 12 over the whole sample),
    distributions of the statistics, detector hit rate by dropper."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyarrow.parquet as pq

    t = pq.read_table(path).to_pydict()
    ok = [i for i, s in enumerate(t["status"]) if s == "ok"]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        atomic_write_bytes(out / name, buf.getvalue())
        written.append(out / name)

    drop = np.array([t["defect_dropper"][i][0] for i in ok])
    dz = np.array([t["defect_dz_mm"][i][0] for i in ok])
    peak = np.array([t["local_peak_N"][i] for i in ok])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    sc = ax.scatter(drop + np.random.default_rng(0).uniform(-0.2, 0.2, drop.size), peak, c=dz, cmap="coolwarm", s=10)
    fig.colorbar(sc, ax=ax, label="dz (mm)")
    ax.set_xlabel("defective dropper")
    ax.set_ylabel("local peak of the 20 Hz contact force (N)")
    ax.set_xticks(range(1, 10))
    fig.tight_layout()
    save(fig, "local_peak.png")
    keys = [k for k in ("mean_N", "std_N", "max_N", "min_N", "max_uplift_mm", "local_peak_N")]
    fig, axs = plt.subplots(2, 3, figsize=(11, 6))
    for ax, k in zip(axs.ravel(), keys):
        ax.hist([t[k][i] for i in ok], bins=30, color="C0")
        ax.set_title(k, fontsize=9)
    fig.tight_layout()
    save(fig, "statistics.png")
    hit = np.array([bool(t["detector_hit"][i]) for i in ok])
    fig, ax = plt.subplots(figsize=(7, 4))
    rates = [hit[drop == d].mean() if np.any(drop == d) else np.nan for d in range(1, 10)]
    ax.bar(range(1, 10), rates, color="C2")
    ax.set_ylim(0, 1)
    ax.set_xlabel("defective dropper")
    ax.set_ylabel("detector hit rate")
    fig.tight_layout()
    save(fig, "detector.png")
    return written
