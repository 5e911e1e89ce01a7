"""A Monte Carlo study on Ray against the same study in one process, side by side.

    python scripts/bench_ray.py --device cpu --samples 16 --batch 4 --ray-workers 2 [--element-m 0.5] --out FILE.json
    python scripts/bench_ray.py --device cuda:0 --samples 1000 --batch 1000 --out FILE.json   # one GPU

The same distinct defects (seed 0, the study's default dz) run twice, each into a fresh table:
in one process (`run_study`, host preparation in `--workers` processes ahead of the engine),
then on a local Ray instance started here (`ray_address="local"`: one engine per GPU, or per
CPU slot of `--ray-workers` on a CPU study). Reports both wall times, their ratio, whether the
two tables are equal, and where Ray's time went: connecting (starting the local instance), the
reference run (the first engine's start-up in it), the batches and the engines' time in them.
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pyarrow.parquet as pq  # noqa: E402

from oclwarp.cli.common import add_device_option, add_model_options, add_precision_option, add_speed_option, add_workers_option  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.study import DzDistribution, StudySettings, run_study, sample_defects  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    add_model_options(ap, defects=False, default="en50318")
    ap.add_argument("--element-m", type=float, default=0.5)
    add_device_option(ap, "cpu")
    add_precision_option(ap, None, help="default: 64 on the CPU, 32 on CUDA")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--batch", type=int, default=4)
    add_workers_option(ap, None, help="host processes of the in-process study")
    ap.add_argument("--ray-workers", type=int, default=None, help="Ray's CPU slots (default: all cores)")
    add_speed_option(ap, 320.0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    m = load_model(a.model)
    m = m.with_element_length(a.element_m)
    prec = a.precision or (64 if a.device == "cpu" else 32)
    sets = sample_defects(m, a.samples, 0, DzDistribution.parse("uniform:-10:5"))
    rep = dict(model=a.model, element_m=a.element_m, device=a.device, precision=prec, samples=a.samples,
               batch=a.batch)
    with tempfile.TemporaryDirectory() as tmp:
        common = dict(speed_m_s=a.speed / 3.6, batch=a.batch, device=a.device, precision=prec, progress=False)
        t = time.perf_counter()
        one = run_study(m, sets, Path(tmp) / "one.parquet", StudySettings(workers=a.workers, **common))
        rep["in_process_s"] = time.perf_counter() - t
        t = time.perf_counter()
        ray_ = run_study(m, sets, Path(tmp) / "ray.parquet",
                         StudySettings(workers=a.ray_workers, ray_address="local", **common))
        rep["ray_s"] = time.perf_counter() - t  # Ray's start-up included
        rep["ray_over_in_process"] = rep["ray_s"] / rep["in_process_s"]
        rep["in_process_engine_s"], rep["ray_engines"] = one["engine_s"], ray_["ray_engines"]
        rep["tables_equal"] = pq.read_table(Path(tmp) / "one.parquet").to_pydict() == \
            pq.read_table(Path(tmp) / "ray.parquet").to_pydict()
        rep["ok"] = (one["ok"], ray_["ok"])
        # where Ray's time went (`cluster.RayRunner.summary`), beside the in-process study's engine
        rep["ray_seconds"] = {k[4:-2]: v for k, v in ray_.items() if k.startswith("ray_") and k.endswith("_s")}
        rep["ray_engine_s"] = ray_["engine_s"]
    print(json.dumps(rep, indent=1))
    if a.out:
        Path(a.out).write_text(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
