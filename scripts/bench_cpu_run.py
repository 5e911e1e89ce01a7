"""One CPU run against an older checkout, side by side: the issue's "twice as fast" figure.

    git worktree add /tmp/before 87e19be
    python scripts/bench_cpu_run.py --before /tmp/before --pairs 6 --core 1 \
        --out docs/measurements/cpu_single_run_side_by_side.json

Each pair runs one en50318 run at 320 km/h (float64, default mesh, the CPU) from the older
checkout, then one from this one, each in a fresh process pinned to one core (`taskset`), so
the two share the machine's state of the moment; the ratio of their engine seconds is a pair's
speed-up. `--threads N`: this checkout's run takes N host threads (`EngineOptions(threads=N)`),
pinned to cores 0 .. N-1; the older one's as --core says. `--batch B`: B copies of the run in one
batch. Absolute CPU times differ between machines and from hour to hour on a shared one: compare
only the pairs.
"""
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_speed_option  # noqa: E402

HERE = Path(__file__).resolve().parents[1]
RUN = """
import json
from oclwarp.model import load_model
from oclwarp.simulate import simulate, Scenario
from oclwarp.engine import EngineOptions
opts = dict({options})
r = simulate(load_model("en50318"), [Scenario({speed} / 3.6)] * {batch}, device="cpu", **({{"engine": EngineOptions(**opts)}} if opts else {{}}))
s = r.runs[0].stats
print("RESULT", json.dumps(dict(engine_s=r.engine_wall_s, **{{k: s[k] for k in ("mean_N", "std_N", "max_N", "min_N")}})))
"""


def one_run(tree: Path, speed: float, core: int | None, kernel: str, threads: int | None = None, batch: int = 1) -> dict:
    options = {**({"kernel": kernel} if kernel else {}), **({"threads": threads} if threads else {})}
    cmd = [sys.executable, "-c", RUN.format(speed=speed, options=repr(options), batch=batch)]
    cores = ",".join(map(str, range(threads))) if threads else (None if core is None else str(core))
    if cores is not None:
        cmd = ["taskset", "-c", cores] + cmd
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(next(line for line in out.splitlines() if line.startswith("RESULT"))[7:])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", required=True, help="checkout of the older commit")
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--core", type=int, default=None, help="pin every run to this core")
    add_speed_option(ap, 320.0)
    ap.add_argument("--kernel", default="", choices=("", "steps", "fused"), help="a layout (default: the engine's)")
    ap.add_argument("--threads", type=int, default=None, help="this checkout's host threads, on cores 0 .. N-1")
    ap.add_argument("--batch", type=int, default=1, help="instances of the run in one batch")
    ap.add_argument("--out", default="cpu_single_run_side_by_side.json")
    a = ap.parse_args()
    before = Path(a.before).resolve()
    commit = lambda tree: subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                                         capture_output=True, text=True).stdout.strip()
    for tree, threads in ((before, None), (HERE, a.threads)):  # compile both trees' kernels before timing
        one_run(tree, a.speed, a.core, a.kernel, threads, a.batch)
    pairs = []
    for k in range(a.pairs):
        pair = [one_run(before, a.speed, a.core, a.kernel, None, a.batch),
                one_run(HERE, a.speed, a.core, a.kernel, a.threads, a.batch)]
        pairs.append(pair)
        print(json.dumps({"pair": k, "before_s": pair[0]["engine_s"], "after_s": pair[1]["engine_s"],
                          "ratio": pair[0]["engine_s"] / pair[1]["engine_s"]}), flush=True)
    ratios = sorted(p[0]["engine_s"] / p[1]["engine_s"] for p in pairs)
    n = len(ratios)
    rep = {"what": f"{'one en50318 run' if a.batch == 1 else f'a batch of {a.batch} en50318 runs'} at {a.speed:g} km/h, float64, default mesh, device cpu; engine seconds of "
                   f"commit {commit(before)} (before) and {commit(HERE)} (after, with the working tree's changes), "
                   f"alternated, each in a fresh process, kernel {a.kernel or 'the engine default'}"
                   + (f", the older pinned to core {a.core}" if a.core is not None else "")
                   + (f", this checkout on {a.threads} host threads (cores 0-{a.threads - 1})" if a.threads else
                      (f", this checkout pinned to core {a.core}" if a.core is not None else "")),
           "command": " ".join(["python", "scripts/bench_cpu_run.py"] + sys.argv[1:]),
           "pairs_engine_s": [[round(p[0]["engine_s"], 2), round(p[1]["engine_s"], 2)] for p in pairs],
           "statistics_before": pairs[0][0], "statistics_after": pairs[0][1],
           "ratio_median": round(0.5 * (ratios[(n - 1) // 2] + ratios[n // 2]), 2),
           "ratio_range": [round(ratios[0], 2), round(ratios[-1], 2)]}
    Path(a.out).write_text(json.dumps(rep, indent=1) + "\n")
    print(json.dumps({k: rep[k] for k in ("ratio_median", "ratio_range")}))


if __name__ == "__main__":
    main()
