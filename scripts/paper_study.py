"""The paper's defect study and its sensitivities, as batches of the engine (GPU: a minute).

    python scripts/paper_study.py run --device cuda:0 --out docs/measurements/paper_study.npz
    python scripts/paper_study.py report docs/measurements/paper_study.npz --out docs/measurements/paper_study.json --png docs/figures/paper

`run`: seed18, defects in span 10, d = -10, -5, +5, +10 mm at each of the nine droppers plus
the healthy line, one batch per sensitivity: the baseline (the model's defaults at 320 km/h),
bilateral droppers, another element length, 300 and 350 km/h, a 20 kN contact wire. Designs that
TCUD finds infeasible are listed and left out. Saves every trace (float32) in one .npz.

`report`: the local-peak change (20 Hz, and 10 Hz on the baseline's traces) at every dropper and
d for each sensitivity, each of the paper's findings checked, the defective dropper's static
tension before and after the defect, and the static contact force at the dropper point at which
it goes slack; with --png, a figure of the local-peak change against dropper and d per
sensitivity.
"""
import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option, add_model_options, add_precision_option, add_workers_option  # noqa: E402
from oclwarp.analysis import filtered_at_stats_rate  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.study.metrics import peak_near  # noqa: E402

SPAN = 10  # the paper's defective span of seed18
DZ_MM = (-10.0, -5.0, 5.0, 10.0)


def sensitivities(base, element_m):
    c, cw = base.catenary, base.catenary.contact_wire
    return {
        "baseline": (base, 320.0),
        "bilateral droppers": (dataclasses.replace(base, catenary=dataclasses.replace(
            c, dropper=dataclasses.replace(c.dropper, slack_in_compression=False))), 320.0),
        f"element {element_m:g} m": (dataclasses.replace(base, catenary=dataclasses.replace(
            c, max_element_length_m=element_m)), 320.0),
        "300 km/h": (base, 300.0),
        "350 km/h": (base, 350.0),
        "contact wire 20 kN": (dataclasses.replace(base, catenary=dataclasses.replace(
            c, contact_wire=dataclasses.replace(cw, tension_N=20000.0))), 320.0),
    }


def cmd_run(a):
    from oclwarp.prepare import Preparation
    from oclwarp.simulate import Scenario, simulate

    base = load_model(a.model, a.spans)
    cases = [()] + [(Defect(a.span, d, dz * 1e-3),) for dz in DZ_MM for d in range(1, 10)]
    out, meta = {}, {"device": None, "model": a.model, "spans": a.spans, "span": a.span, "sensitivities": {}}
    for k, (name, (model, kmh)) in enumerate(sensitivities(base, a.element_m).items()):
        t0 = time.perf_counter()
        prep = Preparation(model, workers=a.workers)
        solved = prep.lines(cases)
        infeasible = [{"dropper": p.key[0].dropper, "dz_mm": p.key[0].dz_m * 1e3, "why": p.error}
                      for p in solved if not p.ok]
        keys = [p.key for p in solved if p.ok]
        t1 = time.perf_counter()
        r = simulate(model, [Scenario(kmh / 3.6, key) for key in keys], device=a.device, precision=a.precision,
                     preparation=prep, duration_s=a.duration_s)
        meta["device"] = r.device
        tag = f"s{k}"
        out[f"{tag}_x_m"] = np.stack([q.x_m for q in r.runs]).astype(np.float32)
        out[f"{tag}_force_N"] = np.stack([q.contact_force_N for q in r.runs]).astype(np.float32)
        meta["sensitivities"][name] = {
            "tag": tag, "speed_kmh": kmh, "rate_hz": r.rate_hz, "section_m": list(r.section_m),
            "rows": [[key[0].dropper, key[0].dz_m * 1e3] if key else [0, 0.0] for key in keys],
            "infeasible": infeasible, "dt_s": r.dt_s, "steps": r.steps, "kernel": r.kernel,
            "diverged": [b for b, q in enumerate(r.runs) if q.diverged_at_s is not None],
            "healthy_stats": r.runs[0].stats, "set_force_N": r.runs[0].set_force_N,
            "host_s": t1 - t0, "engine_s": r.engine_wall_s, "model": dataclasses.asdict(model)}
        print(json.dumps({k: v for k, v in meta["sensitivities"][name].items() if k not in ("rows", "model")}),
              flush=True)
    np.savez_compressed(a.out, meta=json.dumps(meta), **out)


def study_model(meta):
    """The baseline's model exactly as the study ran it (stored in the study file)."""
    from oclwarp.model import model_from_dict

    d = json.loads(json.dumps(meta["sensitivities"]["baseline"]["model"]))
    # study files written before the pantograph's force fields were named 'set force'
    for old, new in (("uplift_static_N", "static_force_N"), ("uplift_aero_N_s2_per_m2", "aero_force_N_s2_per_m2")):
        if old in d["pantograph"]:
            d["pantograph"][new] = d["pantograph"].pop(old)
    return model_from_dict(d)


def local_peaks(meta, meta_s, x, F, cutoff_hz):
    """Local peak of the filtered force within one dropper interval of each defective dropper,
    for every row, and the healthy line's at the same dropper."""
    base = study_model(meta).catenary
    span = meta["span"]
    rate = meta_s["rate_hz"]
    t = np.arange(x.shape[1]) / rate
    rows = meta_s["rows"]
    filt = [filtered_at_stats_rate(t, x[b].astype(float), F[b].astype(float), rate, cutoff_hz=cutoff_hz)
            for b in range(len(rows))]
    out = []
    x0, x1 = meta_s["section_m"]
    for b, (d, dz) in enumerate(rows):
        _, xs, fs = filt[b]
        sel = (xs >= x0) & (xs <= x1)
        row = {"dropper": int(d), "dz_mm": float(dz), "std_N": float(fs[sel].std())}
        if d:
            xd = base.dropper_x(span, int(d))
            peak, at = peak_near(xs, fs, xd, base.dropper_interval_m)
            healthy = peak_near(filt[0][1], filt[0][2], xd, base.dropper_interval_m)[0]
            row.update(local_peak_N=peak, healthy_local_peak_N=healthy, peak_change_N=peak - healthy,
                       peak_offset_m=at - xd)
        out.append(row)
    return out


def dropper_statics(model, span, dz_list, workers=None):
    """The defective dropper's static tension in the healthy and the defective line, and the
    upward static force at its contact-wire point at which it goes slack: the root of its
    stretch k (|l| - l0) under that force (nonlinear statics, slack droppers elsewhere), found by
    regula falsi (Illinois) to 0.1 N: the stretch falls almost linearly with the force. One
    worker process per dropper."""
    import functools

    from oclwarp.pool import map_in_pool

    n = model.catenary.droppers_in(span)
    rows = map_in_pool(functools.partial(_dropper_statics_one, model, span, tuple(dz_list)), range(1, n + 1), workers)
    return [r for per_dropper in rows for r in per_dropper]


def _dropper_statics_one(model, span, dz_list, d):
    from oclwarp.statics import static_equilibrium
    from oclwarp.tcud import ShapeError, solve_shape

    healthy = solve_shape(model)
    mesh = healthy.mesh
    out = []
    e = mesh.dropper_element(span, d)
    i, j = mesh.dropper_nodes[e]
    for dz in (0.0,) + tuple(dz_list):
        try:
            s = healthy if dz == 0 else solve_shape(model, (Defect(span, d, dz * 1e-3),))
        except ShapeError:
            out.append({"dropper": d, "dz_mm": dz, "infeasible": True})
            continue

        def stretch_force(F):
            load = np.zeros((mesh.n_nodes, 3))
            load[i, 2] = F
            X = static_equilibrium(s, load)[0]
            return float(mesh.dropper_k[e] * (np.linalg.norm(X[j] - X[i]) - s.dropper_l0[e]))

        a_, fa = 0.0, float(s.dropper_tension[e])
        b_ = 1.2 * 100.0 * fa / max(fa - stretch_force(100.0), 1e-9)
        fb = stretch_force(b_)
        while fb > 0.0:
            a_, fa, b_ = b_, fb, 1.5 * b_
            fb = stretch_force(b_)
        side = 0
        for _ in range(40):
            c_ = (a_ * fb - b_ * fa) / (fb - fa)
            fc = stretch_force(c_)
            if fc > 0.0:
                a_, fa = c_, fc
                fb, side = (fb / 2, side) if side == 1 else (fb, 1)
            else:
                b_, fb = c_, fc
                fa, side = (fa / 2, side) if side == -1 else (fa, -1)
            if b_ - a_ < 0.1 or abs(fc) < 1e-3:
                break
        out.append({"dropper": d, "dz_mm": dz, "tension_N": float(s.dropper_tension[e]), "slack_at_force_N": c_})
    return out


def findings(rows):
    """The paper's findings on one set of local peaks."""
    by = {(r["dropper"], r["dz_mm"]): r for r in rows[1:]}
    ch = lambda d, dz: by[(d, dz)]["peak_change_N"] if (d, dz) in by else None
    sag5 = {d: ch(d, -5.0) for d in range(1, 10) if ch(d, -5.0) is not None}
    healthy_std = rows[0]["std_N"]
    return {
        "std_change_max_pct": max(abs(r["std_N"] - healthy_std) / healthy_std * 100 for r in rows[1:]),
        "first_last_peak_change_N": {f"{d}:{dz:+g}": ch(d, dz) for d in (1, 9) for dz in DZ_MM},
        "peak_rises_as_first_last_lowered": all(ch(d, -10.0) is not None and ch(d, -5.0) is not None
                                                and ch(d, -10.0) > ch(d, -5.0) > 0 for d in (1, 9)),
        "first_or_last_rise_most_at_minus5": bool(sag5) and max(sag5, key=sag5.get) in (1, 9),
        "change_by_dropper_at_minus5_N": sag5,
        "reverse_sag_lowers_first_last": all(ch(d, dz) is not None and ch(d, dz) < 0 for d in (1, 9)
                                             for dz in (5.0, 10.0)),
        "mean_peak_offset_m": float(np.mean([r["peak_offset_m"] for r in rows[1:] if r["dz_mm"] < 0])),
    }


def cmd_report(a):
    z = np.load(a.study)
    meta = json.loads(str(z["meta"]))
    rep = {"device": meta["device"], "sensitivities": {}}
    for name, m in meta["sensitivities"].items():
        x, F = z[f"{m['tag']}_x_m"], z[f"{m['tag']}_force_N"]
        for cutoff, label in ((20.0, name), (10.0, f"{name}, 10 Hz") if name == "baseline" else (None, None)):
            if cutoff is None:
                continue
            rows = local_peaks(meta, m, x, F, cutoff)
            rep["sensitivities"][label] = {"speed_kmh": m["speed_kmh"], "cutoff_hz": cutoff, "dt_s": m["dt_s"],
                                           "element_m": m["model"]["catenary"]["max_element_length_m"],
                                           "infeasible": [(q["dropper"], q["dz_mm"]) for q in m["infeasible"]],
                                           "diverged": m["diverged"], "healthy_stats": m["healthy_stats"],
                                           "findings": findings(rows), "rows": rows}
    if a.statics:
        t = time.perf_counter()
        rep["dropper_statics"] = dropper_statics(study_model(meta), meta["span"], DZ_MM)
        rep["dropper_statics_wall_s"] = time.perf_counter() - t
    elif Path(a.out).exists():  # keep the statics of an earlier report (they need no new run)
        old = json.loads(Path(a.out).read_text())
        rep.update({k: old[k] for k in ("dropper_statics", "dropper_statics_wall_s") if k in old})
    Path(a.out).write_text(json.dumps(rep, indent=1))
    if a.png:
        figure(rep, Path(a.png) / "paper_study_peak_change.png")
        import reproduce_paper  # the paper's figures (Figs. 7-15) from the baseline's traces

        base = meta["sensitivities"]["baseline"]
        rows = np.array(base["rows"])
        sweep = {"x_m": z[f"{base['tag']}_x_m"].astype(float), "contact_force_N": z[f"{base['tag']}_force_N"].astype(float),
                 "rate_hz": base["rate_hz"], "speed_kmh": base["speed_kmh"], "section_m": np.array(base["section_m"]),
                 "dropper": rows[:, 0].astype(int), "dz_mm": rows[:, 1]}
        reproduce_paper.figures(sweep, study_model(meta), a.png)
    for label, s in rep["sensitivities"].items():
        print(label, json.dumps(s["findings"]["first_last_peak_change_N"]))


def figure(rep, path):
    from oclwarp.viz.png import pyplot, save_png

    plt = pyplot()

    names = list(rep["sensitivities"])
    fig, axs = plt.subplots(2, (len(names) + 1) // 2, figsize=(4 * ((len(names) + 1) // 2), 7), sharey=True)
    for ax, name in zip(axs.ravel(), names):
        rows = rep["sensitivities"][name]["rows"][1:]
        for dz, color in zip(DZ_MM, ("C3", "C1", "C2", "C0")):
            y = np.full(9, np.nan)  # infeasible designs stay gaps
            for r in rows:
                if r["dz_mm"] == dz:
                    y[r["dropper"] - 1] = r["peak_change_N"]
            ax.plot(range(1, 10), y, "o-", color=color, ms=3, label=f"d = {dz:+g} mm")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_title(name, fontsize=9)
        ax.set_xticks(range(1, 10))
        ax.grid(alpha=0.3)
    for ax in axs.ravel()[len(names):]:
        ax.set_visible(False)
    axs[0, 0].legend(fontsize=7)
    fig.supxlabel("defective dropper of span 10")
    fig.supylabel("change of the local contact-force peak (N)")
    fig.suptitle("seed18, span 10: the local peak with a defect minus the healthy line's "
                 "(d = -10 mm is infeasible at droppers 2-8)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path, dpi=100)


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    add_device_option(r, None)
    add_model_options(r, defects=False, default="seed18")
    r.add_argument("--span", type=int, default=SPAN, help="the span whose droppers are defective")
    r.add_argument("--duration-s", type=float, default=None, help="shorter runs, for a smoke test")
    add_precision_option(r, 64)
    r.add_argument("--element-m", type=float, default=0.5, help="the element-length sensitivity's elements")
    add_workers_option(r, None)
    r.add_argument("--out", default="paper_study.npz")
    q = sub.add_parser("report")
    q.add_argument("study")
    q.add_argument("--statics", action="store_true")
    q.add_argument("--png", default=None)
    q.add_argument("--out", default="paper_study.json")
    a = ap.parse_args()
    cmd_run(a) if a.cmd == "run" else cmd_report(a)


if __name__ == "__main__":
    main()
