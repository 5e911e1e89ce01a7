"""Contact force against the contact wire's irregularity: a study a user would run.

    python scripts/irregularity_study.py --model en50318 --speeds 250 320 --std-mm 0 2 4 6 8 10 \
        --lines 8 --corr-m 10 --pantographs 1 2 --spacing 100 --device cuda:0 --out DIR

For every standard deviation, `lines` random lines (`irregularity.random_lines`, seeds
(seed, i), the same lines at every speed and train; 0 mm: the design line), each run at every
speed with one pantograph and with a train of two `spacing` m apart, on the model's central
section. Lines a TCUD solve cannot build (a dropper would have to push) are counted and left
out. For each pantograph the contact-force std, max and min over the lines: mean, lowest and
highest. Writes DIR/irregularity_<model>.json (every run), DIR/irregularity_<model>.png and
prints the table as markdown.

    python scripts/irregularity_study.py --feasibility 10 55 110 --out DIR

counts instead, for each correlation length given, how many of the `lines` random lines of each
standard deviation a TCUD solve can build (DIR/irregularity_feasibility_<model>.json).
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option, add_element_option, add_model_options, add_workers_option, model_of  # noqa: E402
from oclwarp.irregularity import random_lines  # noqa: E402
from oclwarp.mesh import build_mesh  # noqa: E402
from oclwarp.results import defect_key  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402

STATS = ("std_N", "max_N", "min_N")


def summarise(runs, std_mm):
    """Rows (pantographs, speed, std, pantograph): each statistic's mean, lowest and highest over the lines."""
    rows = []
    for key in sorted({(r["pantographs"], r["speed_kmh"], r["std_mm"], r["pantograph"]) for r in runs}):
        rs = [r for r in runs if (r["pantographs"], r["speed_kmh"], r["std_mm"], r["pantograph"]) == key]
        row = dict(pantographs=key[0], speed_kmh=key[1], std_mm=key[2], pantograph=key[3], lines=len(rs))
        for s in STATS:
            v = np.array([r["stats"][s] for r in rs])
            row[s] = dict(mean=round(float(v.mean()), 2), lo=round(float(v.min()), 2), hi=round(float(v.max()), 2))
        row["contact_loss_pct_max"] = round(max(r["stats"]["contact_loss_pct"] for r in rs), 3)
        rows.append(row)
    return rows


def markdown(rows) -> str:
    out = ["| train | km/h | irregularity std (mm) | pantograph | lines | std_N mean (range) | max_N mean (range) | "
           "min_N mean (range) | contact loss max (%) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{r[s]['mean']:.1f} ({r[s]['lo']:.1f} .. {r[s]['hi']:.1f})" for s in STATS]
        train = "one pantograph" if r["pantographs"] == 1 else f"{r['pantographs']} pantographs"
        who = "leading" if r["pantograph"] == 1 else "trailing"
        out.append(f"| {train} | {r['speed_kmh']:g} | {r['std_mm']:g} | {who} | {r['lines']} | " + " | ".join(cells) +
                   f" | {r['contact_loss_pct_max']:g} |")
    return "\n".join(out)


def figure(rows, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    speeds = sorted({r["speed_kmh"] for r in rows})
    fig, axs = plt.subplots(len(STATS), len(speeds), figsize=(5.2 * len(speeds), 8.5), sharex=True, squeeze=False)
    styles = {(1, 1): ("one pantograph", "C0", "o"), (2, 1): ("two: leading", "C1", "s"),
              (2, 2): ("two: trailing", "C3", "^")}
    for j, v in enumerate(speeds):
        for i, s in enumerate(STATS):
            ax = axs[i, j]
            for (n, q), (label, color, marker) in styles.items():
                rs = sorted((r for r in rows if r["speed_kmh"] == v and r["pantographs"] == n and r["pantograph"] == q),
                            key=lambda r: r["std_mm"])
                if not rs:
                    continue
                x = [r["std_mm"] for r in rs]
                ax.plot(x, [r[s]["mean"] for r in rs], marker=marker, color=color, label=label)
                ax.fill_between(x, [r[s]["lo"] for r in rs], [r[s]["hi"] for r in rs], color=color, alpha=0.15)
            ax.set_ylabel(f"contact force {s[:-2]} (N)")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(f"{v:g} km/h")
            if i == len(STATS) - 1:
                ax.set_xlabel("contact-wire irregularity, standard deviation (mm)")
    axs[0, 0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def feasibility(a, model, mesh):
    """How many random lines of each std and correlation length can be built."""
    rows = []
    for corr in a.feasibility:
        for std in (x for x in a.std_mm if x > 0):
            keys = [defect_key(d) for d in random_lines(model.catenary, std / 1e3, corr, a.seed, a.lines)]
            built = sum(p.ok for p in Preparation(model, mesh=mesh, workers=a.workers).lines(keys))
            rows.append(dict(corr_m=corr, std_mm=std, lines=len(keys), buildable=built))
            print(json.dumps(rows[-1]), flush=True)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"irregularity_feasibility_{a.model}.json").write_text(json.dumps(
        dict(model=a.model, element_m=model.catenary.max_element_length_m, seed=a.seed, rows=rows), indent=1))


def main():
    ap = argparse.ArgumentParser()
    add_model_options(ap, defects=False, default="en50318")
    ap.add_argument("--speeds", type=float, nargs="+", default=[250.0, 320.0], help="km/h")
    ap.add_argument("--std-mm", type=float, nargs="+", default=[0, 2, 4, 6, 8, 10])
    ap.add_argument("--corr-m", type=float, default=10.0, help="correlation length of the random lines, m")
    ap.add_argument("--lines", type=int, default=8, help="random lines per standard deviation")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pantographs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--spacing", type=float, default=100.0, help="m between the two pantographs")
    add_element_option(ap)
    add_device_option(ap, None)
    add_workers_option(ap, None)
    ap.add_argument("--feasibility", type=float, nargs="+", default=None, metavar="CORR_M",
                    help="only count the buildable lines for these correlation lengths, m")
    ap.add_argument("--out", default=".")
    a = ap.parse_args()
    model = model_of(a)
    c = model.catenary
    mesh = build_mesh(c)
    if a.feasibility:
        return feasibility(a, model, mesh)
    t0 = time.perf_counter()
    lines = {0.0: [()]}
    for std in a.std_mm:
        if std > 0:
            lines[std] = [defect_key(d) for d in random_lines(c, std / 1e3, a.corr_m, a.seed, a.lines)]
    keys = list(dict.fromkeys(k for ks in lines.values() for k in ks))
    prep = Preparation(model, mesh=mesh, workers=a.workers)
    solved = dict(zip(keys, prep.lines(keys)))
    shapes = {k: p.shape for k, p in solved.items() if p.ok}
    infeasible = {std: sum(not solved[k].ok for k in ks) for std, ks in lines.items()}
    t_shapes = time.perf_counter() - t0
    runs, timing = [], []
    for n in a.pantographs:
        m = model.with_train(n, a.spacing)
        for v in a.speeds:
            cases = [(std, i, k) for std, ks in lines.items() for i, k in enumerate(ks) if k in shapes]
            t = time.perf_counter()
            res = simulate(m, [Scenario(v / 3.6, k) for _, _, k in cases], device=a.device,
                           preparation=Preparation(m, mesh=mesh, workers=a.workers, shapes=dict(shapes)))
            timing.append(dict(pantographs=n, speed_kmh=v, instances=len(cases), wall_s=round(time.perf_counter() - t, 1),
                               engine_s=round(res.engine_wall_s, 1)))
            print(json.dumps(timing[-1]), flush=True)
            for (std, i, _), run in zip(cases, res.runs):
                for q, p in enumerate(run.pantographs, start=1):
                    if p.stats is not None:
                        runs.append(dict(pantographs=n, speed_kmh=v, std_mm=std, line=i, pantograph=q,
                                         stats={k: round(x, 4) for k, x in p.stats.items()}))
    rows = summarise(runs, a.std_mm)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rep = dict(model=a.model, element_m=c.max_element_length_m, speeds_kmh=a.speeds, std_mm=a.std_mm, corr_m=a.corr_m,
               lines=a.lines, seed=a.seed, spacing_m=a.spacing, section_m=list(res.section_m), device=res.device,
               infeasible_lines=infeasible, shapes_s=round(t_shapes, 1), timing=timing, summary=rows, runs=runs)
    path = out / f"irregularity_{a.model}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(rep, indent=1))
    os.replace(tmp, path)
    figure(rows, out / f"irregularity_{a.model}.png",
           f"{a.model}, {c.max_element_length_m:g} m elements, section {res.section_m[0]:g}-{res.section_m[1]:g} m:\n"
           f"{a.lines} random lines per std (correlation {a.corr_m:g} m), two pantographs {a.spacing:g} m apart; "
           f"bands: lowest to highest line")
    print(markdown(rows))


if __name__ == "__main__":
    main()
