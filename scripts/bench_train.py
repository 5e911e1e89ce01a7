"""What a train of pantographs costs, side by side in one shell:

    python scripts/bench_train.py --device cpu --base OLD_CHECKOUT --pairs 3 --out FILE.json

1. one pantograph, this tree against an older checkout (--base, its own engine): one en50318
   run at 320 km/h, float64, default mesh, alternated `pairs` times (engine seconds);
2. a second pantograph: seed18 at 320 km/h with one pantograph and with two 200 m apart,
   alternated `pairs` times, engine seconds per step (the train's run is longer: its last
   pantograph must cross the section too), with every pantograph's statistics.
Each run is a fresh process (`python -c`), so compile caches are warm but nothing else is
shared. Writes FILE.json after every run.
"""
import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

RUN = """
import json, sys, logging
from oclwarp.model import load_model
from oclwarp.simulate import Scenario, simulate
m = load_model({model!r})
if {pantographs} > 1:
    m = m.with_train({pantographs}, {spacing})
r = simulate(m, [Scenario(320 / 3.6)], device={device!r}, workers=1)
run = r.runs[0]
trains = getattr(run, "pantographs", None)
print(json.dumps(dict(engine_s=r.engine_wall_s, steps=r.steps, dt_s=r.dt_s, kernel=r.kernel,
                      stats=[p.stats for p in trains] if trains else [run.stats])))
"""


def one(tree: Path, device: str, model: str, pantographs: int = 1, spacing: float = 200.0) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), os.environ.get("PYTHONPATH", "")]))
    code = RUN.format(model=model, pantographs=pantographs, spacing=spacing, device=device)
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=str(tree))
    if p.returncode != 0:
        return dict(error=p.stderr[-1500:])
    out = json.loads(p.stdout.strip().splitlines()[-1])
    out.update(wall_s=time.perf_counter() - t, us_per_step=1e6 * out["engine_s"] / out["steps"])
    return out


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cpu")
    ap.add_argument("--base", default=None, help="an older checkout: one pantograph on its engine, side by side")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--out", default="bench_train.json")
    a = ap.parse_args()
    rep = dict(device=a.device, host=os.uname().nodename, cpus=os.cpu_count(), base=a.base, one_pantograph=[],
               second_pantograph=[])
    out = Path(a.out)

    def save():
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(rep, indent=1))
        os.replace(tmp, out)

    if a.base:
        for _ in range(a.pairs):
            before = one(Path(a.base), a.device, "en50318")
            after = one(ROOT, a.device, "en50318")
            rep["one_pantograph"].append(dict(before=before, after=after))
            save()
            print("en50318, one pantograph: before", before.get("engine_s"), "s, after", after.get("engine_s"), "s",
                  flush=True)
    for _ in range(a.pairs):
        pair = dict(one=one(ROOT, a.device, "seed18", 1), two=one(ROOT, a.device, "seed18", 2, 200.0))
        rep["second_pantograph"].append(pair)
        save()
        print("seed18, us a step: one pantograph", pair["one"].get("us_per_step"), ", two",
              pair["two"].get("us_per_step"), flush=True)

    def ratios(pairs, a_, b_, key):
        r = sorted(p[b_][key] / p[a_][key] for p in pairs if key in p[a_] and key in p[b_])
        return dict(median=r[len(r) // 2], range=[r[0], r[-1]], pairs=len(r)) if r else None

    rep["one_pantograph_after_over_before"] = ratios(rep["one_pantograph"], "before", "after", "engine_s")
    rep["two_over_one_pantograph_per_step"] = ratios(rep["second_pantograph"], "one", "two", "us_per_step")
    save()
    print(json.dumps({k: v for k, v in rep.items() if k not in ("one_pantograph", "second_pantograph")}, indent=1))


if __name__ == "__main__":
    main()
