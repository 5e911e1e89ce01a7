"""Mesh and time-step convergence of the contact-force statistics, and the cost of the default.

    python scripts/convergence.py --device cuda:0 --out docs/measurements/convergence.json

For each speed: the default element length h and its halves (h/2, h/4) at the stability-limited
step, and the default at half its step; every statistic's change from one refinement to the
next. Then the cost per simulated second of the default against the former default (0.5 m
elements, stiffness damping on the whole tangent, two Newton corrections a step), measured one
after the other in this process.
float64.
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option, add_model_options  # noqa: E402
from oclwarp.analysis import STAT_KEYS  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.simulate import EngineOptions, Scenario, simulate  # noqa: E402

STATS = tuple(k for k in STAT_KEYS if k != "contact_loss_pct")  # a share that is 0 here


def main():
    ap = argparse.ArgumentParser()
    add_model_options(ap, defects=False, default="en50318")
    ap.add_argument("--speeds", type=float, nargs="+", default=[250.0, 320.0])
    add_device_option(ap, None)
    ap.add_argument("--levels", type=int, default=3, help="the default and this many - 1 halvings")
    ap.add_argument("--newton-iters", type=int, default=None)
    ap.add_argument("--cost-only", action="store_true", help="only the cost against the former default")
    ap.add_argument("--out", default="convergence.json")
    a = ap.parse_args()
    base = load_model(a.model)
    h0 = base.catenary.max_element_length_m
    kw = {} if a.newton_iters is None else {"engine": EngineOptions(newton_iters=a.newton_iters)}
    simulate(load_model(a.model, 2), [Scenario(80.0)], device=a.device, duration_s=0.01, **kw)  # compile
    rows = []

    def run(v, h, dt=None, axial_damping=False, label="", **extra):
        m = base.with_element_length(h)
        r = simulate(m, [Scenario(v / 3.6)], device=a.device, dt_s=dt, axial_damping=axial_damping, **{**kw, **extra})
        q = r.runs[0]
        row = {"speed_kmh": v, "element_m": h, "label": label, "axial_damping": axial_damping, "dt_s": r.dt_s,
               "steps": r.steps, "simulated_s": float(q.t_s[-1]), "engine_wall_s": r.engine_wall_s,
               "engine_s_per_simulated_s": r.engine_wall_s / float(q.t_s[-1]), "nodes": len(r.shapes[0].X),
               "set_force_N": q.set_force_N, "stats": q.stats, "device": r.device}
        rows.append(row)
        print(json.dumps(row), flush=True)
        return row

    out = {"model": a.model, "default_element_m": h0, "runs": rows, "refinement": [], "cost": {}}
    for v in [] if a.cost_only else a.speeds:
        ladder = [run(v, h0 / 2**k, label="default" if k == 0 else f"h/{2**k}") for k in range(a.levels)]
        run(v, h0, dt=ladder[0]["dt_s"] / 2, label="default, dt/2")
        for coarse, fine in zip(ladder[:-1], ladder[1:]):
            out["refinement"].append({"speed_kmh": v, "from_m": coarse["element_m"], "to_m": fine["element_m"],
                                      "rel_change": {k: (coarse["stats"][k] - fine["stats"][k]) / fine["stats"][k]
                                                     for k in STATS}})
    v = a.speeds[-1]
    new = run(v, h0, label="default") if a.cost_only else next(
        r for r in rows if r["speed_kmh"] == v and r["label"] == "default")
    old = run(v, 0.5, axial_damping=True, label="former default: 0.5 m, whole-tangent damping, 2 Newton iterations",
              engine=EngineOptions(newton_iters=2))
    new2 = run(v, h0, label="default (again, after the former)")
    out["cost"] = {"speed_kmh": v, "default_s_per_s": [new["engine_s_per_simulated_s"], new2["engine_s_per_simulated_s"]],
                   "former_s_per_s": old["engine_s_per_simulated_s"],
                   "ratio": min(new["engine_s_per_simulated_s"], new2["engine_s_per_simulated_s"])
                   / old["engine_s_per_simulated_s"]}
    print(json.dumps(out["cost"]), flush=True)
    Path(a.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
