"""A Monte Carlo study on Ray against the same study in one process, side by side.

    python scripts/bench_ray.py --device cpu --samples 16 --batch 4 --ray-workers 2 [--element-m 0.5] --out FILE.json
    python scripts/bench_ray.py --device cuda:0 --samples 1000 --batch 1000 --repeat 3 --out FILE.json   # one GPU
    python scripts/bench_ray.py --device cuda:0 --samples 1000 --batch 250 --drivers 3 --out FILE.json

The same distinct defects (seed 0, the study's default dz) run --repeat times each way, alternated,
each into a fresh table: in one process (`run_study`, host preparation in `--workers` processes
ahead of the engine), then on a local Ray instance started here (`ray_address="local"`: one
engine per GPU, or per CPU slot of `--ray-workers` on a CPU study). The first of each way is cold
(one process: its device and kernels come up; Ray: the instance started, the actors made); the
later ones warm (one process: its device and kernels up; Ray: this driver's actors kept from the
study before). Reports every wall time, the ratios cold and warm, whether the tables are equal
(where not, each differing column's largest difference and each way's kernel layouts),
and where Ray's time went (`cluster.RayRunner.summary`): connecting, the actors, the reference run
(a new engine's start-up in it), and in the batches the engines' own time, their waits for the
host actors, the rest of their gaps (Ray's scheduling, the samples moved in) and the rows back.

--drivers N: each study a driver of its own, as one command after another runs them: a Ray head
is started here (`ray start --head`), then N pairs alternate, each way a fresh process: the study
in one process, then a Ray driver joining the head with its actors kept (`ray_keep`), so the first
Ray driver makes the actors and each later one takes them up. Reports each study's own wall
(`run_study`, in its process; the interpreter's start and imports, the same both ways, left out)
and each process's wall, the report written after each pair. A driver that takes longer than
--driver-timeout seconds ends the bench with the end of its log (the study's stages, logged at INFO)
and of the head's (the raylet's and the actors' own, which do not reach their driver), and, where
py-spy is on PATH, every thread's Python stack of the driver and of the Ray workers.
--warm-up (with --drivers): before the pairs, a driver of its own brings the kept actors up with no
study (`warm_up_kept_actors`), so that every Ray driver takes them up, the first included; its
seconds in the report's `warm_up`.
Without --drivers, a study past --driver-timeout ends the bench the same way (exit 124).
"""
import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from oclwarp.cli.common import add_device_option, add_model_options, add_precision_option, add_speed_option, add_workers_option  # noqa: E402
from oclwarp.io import atomic_write_text  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.study import DzDistribution, StudySettings, run_study, sample_defects  # noqa: E402


DRIVER = """
import json, logging, sys, time
# the study's stages on stderr, so that a driver cut short by --driver-timeout shows where it waited
logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s: %(message)s")
logging.getLogger("oclwarp.tcud").setLevel(logging.WARNING)  # each shape's iterations: too many lines
from oclwarp.model import load_model
from oclwarp.study import DzDistribution, StudySettings, run_study, sample_defects, warm_up_kept_actors
a = json.loads(sys.argv[1])
m = load_model(a["model"]).with_element_length(a["element_m"])
sets = sample_defects(m, a["samples"], 0, DzDistribution.parse("uniform:-10:5"))
t = time.perf_counter()
if a.get("warm_up"):  # the actors brought up, no study (--warm-up)
    s = warm_up_kept_actors(m, StudySettings(**a["settings"]))
else:
    s = run_study(m, sets, a["out"], StudySettings(**a["settings"]))
print("RESULT", json.dumps(dict(study_s=time.perf_counter() - t, summary=s), default=str))
"""


def timing_summary(s: dict) -> dict:
    """A study's summary's seconds, Ray's figures and the kernel layouts: what a row keeps."""
    return {k: v for k, v in s.items() if k.endswith("_s") or k.startswith("ray_") or k == "engine_layouts"}


def run_driver(args: dict, what: str, timeout_s: float) -> dict:
    """One study in a driver of its own (DRIVER, a fresh process): its RESULT line. A driver that
    fails or takes longer than timeout_s ends the bench with the tail of its log (and, where py-spy
    is installed, the stacks of the stalled driver and of every Ray worker on this machine)."""
    t = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-c", DRIVER, json.dumps(args)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=os.pathsep.join(
                             [str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])))
    try:
        out, err = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stacks = python_stacks([p.pid])  # before the driver is ended: where it and the actors wait
        p.kill()
        _, err = p.communicate()
        raise SystemExit(f"{what}: no result in {timeout_s:.0f} s (--driver-timeout); its log ends:\n{err[-3000:]}"
                         f"\n{stacks}")
    if p.returncode:
        raise SystemExit(f"{what}: failed (exit {p.returncode}); its log ends:\n{err[-3000:]}")
    print(f"{what}: {time.perf_counter() - t:.2f} s", file=sys.stderr, flush=True)
    return json.loads(next(x for x in out.splitlines() if x.startswith("RESULT"))[7:])


def python_stacks(pids: list) -> str:
    """Every thread's Python stack of these processes and of this machine's Ray
    workers (the actors and idle workers: their titles begin with ray::), by py-spy where it is on
    PATH; and which processes hold the GPUs (nvidia-smi, where there is one)."""
    out = []
    if shutil.which("nvidia-smi"):
        try:  # a GPU that hangs may hang nvidia-smi too: the stacks still come
            r = subprocess.run(["nvidia-smi"], capture_output=True, text=True, timeout=60)
            out.append(f"--- nvidia-smi:\n{r.stdout[-3000:]}")
        except subprocess.TimeoutExpired:
            out.append("--- nvidia-smi: no answer in 60 s")
    spy = shutil.which("py-spy")
    if spy is None:
        return "\n".join([*out, "(no stacks: py-spy is not on PATH)"])
    workers = subprocess.run(["pgrep", "-f", "^ray::(Engine|HostPrepActor|IDLE)"], capture_output=True,
                             text=True).stdout.split()
    for pid in [*map(str, pids), *workers]:
        try:  # Python frames only: a native dump's Ray and CUDA frames would crowd the threads out of the log
            r = subprocess.run([spy, "dump", "--pid", pid], capture_output=True, text=True, timeout=60)
            out.append(f"--- stacks of {pid}:\n{(r.stdout + r.stderr)[:6000]}")
        except subprocess.TimeoutExpired:
            out.append(f"--- stacks of {pid}: py-spy gave none in 60 s")
    return "\n".join(out)


def ray_log_tails(temp: str, files: int = 6, chars: int = 1500) -> str:
    """The ends of the head's logs that say why an actor stalls (the actors' stderr does not reach
    their driver: `log_to_driver` is off): the raylet's, and the most recent non-empty worker logs."""
    logs = max(Path(temp).glob("ray/session_*/logs"), key=lambda d: d.stat().st_mtime, default=None)
    if logs is None:
        return "(none written)"
    workers = sorted((f for f in logs.glob("worker-*") if f.stat().st_size), key=lambda f: f.stat().st_mtime)
    out = []
    for f in [logs / "raylet.out", *workers[-files:]]:
        if f.is_file():
            out.append(f"--- {f.name}:\n{f.read_text(errors='replace')[-chars:]}")
    return "\n".join(out)


@contextmanager
def watchdog(seconds: float, what: str):
    """A study in this process (the plain bench) that takes longer than `seconds` ends the bench
    (exit 124) with what a stalled driver of --drivers shows: every thread's stack of this process
    and of the Ray workers, and the ends of the Ray session's logs."""
    def stalled():
        temp = os.environ.get("RAY_TMPDIR") or tempfile.gettempdir()
        print(f"{what}: no result in {seconds:.0f} s (--driver-timeout)\n{python_stacks([os.getpid()])}\n"
              f"the Ray session's logs:\n{ray_log_tails(temp)}", file=sys.stderr, flush=True)
        os._exit(124)

    timer = threading.Timer(seconds, stalled)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def write_report(rep: dict, out: str | None) -> None:
    """The report to `out`, whole or not at all."""
    if out:
        atomic_write_text(Path(out), json.dumps(rep, indent=1))


def drivers(a, common, tmp, rep: dict) -> dict:
    """--drivers: fresh processes alternated against a Ray head started here (see the module),
    after a one-batch study in one process that compiles the kernels into Warp's cache (on a
    fresh GPU machine seconds to tens of seconds, which neither way's first driver should pay).
    The report is written after each pair, so that a bench cut short keeps the pairs
    it finished; a SIGTERM (`timeout`) ends the head as a normal exit does."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    run_driver(dict(model=a.model, element_m=a.element_m, samples=a.batch, out=str(Path(tmp) / "compile.parquet"),
                    settings=dict(common, workers=a.workers)), "the kernels' compilation (one batch in one process)",
               a.driver_timeout)
    port = 6400 + os.getpid() % 1000
    address = f"127.0.0.1:{port}"
    temp = f"/tmp/oclwarp-ray-{port}"  # the head's files apart from any other Ray on this machine
    cpus = ["--num-cpus", str(a.ray_workers)] if a.ray_workers else []
    from oclwarp.errors import ClusterError
    from oclwarp.study.cluster import start_head, stop_head

    head_log = open(Path(tmp) / "head.log", "w+")
    head = None
    try:
        t0 = time.perf_counter()
        try:
            head = start_head(port, temp, *cpus, log=head_log)
        except ClusterError as exc:  # (the head ended already)
            raise SystemExit(str(exc)) from None
        print(f"the Ray head at {address} up in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
        runs = []
        try:
            if a.warm_up:
                t = time.perf_counter()
                res = run_driver(dict(model=a.model, element_m=a.element_m, samples=a.batch, warm_up=True,
                                      settings=dict(common, **ray_way(a, address))), "the actors' warm-up",
                                 a.driver_timeout)
                rep["warm_up"] = dict(process_s=time.perf_counter() - t, s=res["study_s"],
                                      summary=timing_summary(res["summary"]))
            pairs(a, common, tmp, rep, address, runs)
        except SystemExit as exc:  # a driver failed or stalled: what the head's logs say beside its own
            raise SystemExit(f"{exc.code}\nthe Ray head's logs:\n{ray_log_tails(temp)}") from None
        subprocess.run([sys.executable, "-m", "oclwarp", "montecarlo", "--ray", address, "--ray-release"],
                       capture_output=True)
    finally:
        if head is not None:
            stop_head(head)
        head_log.close()
        shutil.rmtree(temp, ignore_errors=True)
    return _drivers_report(runs)


def ray_way(a, address: str) -> dict:
    """A Ray driver's settings beside the common ones: the head at `address`, the actors kept."""
    return dict(workers=a.ray_workers, ray_address=address, ray_keep=True)


def pairs(a, common, tmp, rep: dict, address: str, runs: list) -> None:
    """--drivers' pairs against the head at `address`, appended to `runs` as they finish."""
    for r in range(a.drivers):
        row = {}
        for way, extra in (("in_process", dict(workers=a.workers)),
                           ("ray", ray_way(a, address))):
            out = str(Path(tmp) / f"{way}_{r}.parquet")
            args = dict(model=a.model, element_m=a.element_m, samples=a.samples, out=out,
                        settings=dict(common, **extra))
            t = time.perf_counter()
            res = run_driver(args, f"pair {r}, {way.replace('_', ' ')}", a.driver_timeout)
            row[f"{way}_process_s"] = time.perf_counter() - t
            row[f"{way}_s"], row[f"{way}_summary"] = res["study_s"], timing_summary(res["summary"])
            row[f"{way}_table"] = pq.read_table(out).to_pydict()
        row["ray_over_in_process"] = row["ray_s"] / row["in_process_s"]
        compare_tables(row)
        runs.append(row)
        write_report(dict(rep, **_drivers_report(runs)), a.out)
        print(f"driver pair {r}: in one process {row['in_process_s']:.2f} s, on Ray {row['ray_s']:.2f} s "
              f"({row['ray_over_in_process']:.3f} times; actors kept {row['ray_summary']['ray_actors_kept']}), "
              f"tables equal {row['tables_equal']}{_layouts(row)}", file=sys.stderr)


def compare_tables(row: dict) -> None:
    """The two ways' tables of a row (popped): whether they are equal and, where not, each
    differing column's largest difference (numbers) or count of differing rows, beside each
    way's kernel layouts (the layouts' float32 results differ in their rounding)."""
    a, b = row.pop("in_process_table"), row.pop("ray_table")
    row["tables_equal"] = a == b
    if not row["tables_equal"]:
        diff = {}
        for col in sorted(set(a) | set(b)):
            x, y = a.get(col), b.get(col)
            if x == y:
                continue
            try:
                diff[col] = float(np.nanmax(np.abs(np.asarray(x, float) - np.asarray(y, float))))
            except (TypeError, ValueError):  # not numbers, or not of one length
                diff[col] = f"{sum(p != q for p, q in zip(x or [], y or []))} rows differ"
        row["table_differences"] = diff
        row["layouts"] = {w: row[f"{w}_summary"].get("engine_layouts") for w in ("in_process", "ray")}


def _layouts(row: dict) -> str:
    return "; layouts " + " / ".join(",".join(row[f"{w}_summary"].get("engine_layouts") or ["?"])
                                     for w in ("in_process", "ray"))


def _drivers_report(runs: list) -> dict:
    return dict(address="a head started here", runs=runs, first_ratio=runs[0]["ray_over_in_process"],
                kept_ratios=[r["ray_over_in_process"] for r in runs[1:]],
                tables_equal=all(r["tables_equal"] for r in runs))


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
    ap.add_argument("--repeat", type=int, default=2, help="studies each way: the first cold, the others warm")
    ap.add_argument("--drivers", type=int, default=0,
                    help="instead: N pairs of fresh processes against a Ray head started here, the actors kept")
    ap.add_argument("--warm-up", action="store_true",
                    help="with --drivers: the actors made and brought up first by a warm-up driver of their own "
                         "(`warm_up_kept_actors`, the command line's --ray-warm-up), so that the first pair's Ray "
                         "study, the cluster's first, takes them up")
    ap.add_argument("--driver-timeout", type=float, default=240.0,
                    help="seconds a study (with --drivers, a driver) may take before the bench ends with its log, "
                         "the stacks and the Ray logs (default 240)")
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
        if a.drivers:
            rep.update(drivers(a, common, tmp, rep))
            print(json.dumps(rep, indent=1))
            write_report(rep, a.out)
            return
        runs = []
        for r in range(a.repeat):
            row = {}
            for way, settings in (("in_process", StudySettings(workers=a.workers, **common)),
                                  ("ray", StudySettings(workers=a.ray_workers, ray_address="local", **common))):
                out = Path(tmp) / f"{way}_{r}.parquet"
                t = time.perf_counter()
                with watchdog(a.driver_timeout, f"run {r}, {way.replace('_', ' ')}"):
                    s = run_study(m, sets, out, settings)
                row[f"{way}_s"] = time.perf_counter() - t  # Ray's start-up included
                row[f"{way}_summary"] = timing_summary(s)
                row[f"{way}_table"] = pq.read_table(out).to_pydict()
            row["ray_over_in_process"] = row["ray_s"] / row["in_process_s"]
            compare_tables(row)
            runs.append(row)
            print(f"run {r} ({'cold' if r == 0 else 'warm'}): in one process {row['in_process_s']:.2f} s, on Ray "
                  f"{row['ray_s']:.2f} s ({row['ray_over_in_process']:.3f} times), tables equal {row['tables_equal']}"
                  f"{_layouts(row)}", file=sys.stderr)
        rep["runs"] = runs
        rep["cold_ratio"] = runs[0]["ray_over_in_process"]
        if len(runs) > 1:
            rep["warm_ratios"] = [r["ray_over_in_process"] for r in runs[1:]]
        rep["tables_equal"] = all(r["tables_equal"] for r in runs)
    print(json.dumps(rep, indent=1))
    write_report(rep, a.out)


if __name__ == "__main__":
    main()
