"""The paper's defect study (Figs. 7, 8, 10-15 equivalents) through the batch engine.

    python scripts/reproduce_paper.py [--sweep sweep.npz] [--device cuda:0] [--out docs/figures/paper]

Without --sweep it first runs the batch: seed18 at 320 km/h, healthy plus every dropper of span
10 at d = -5, -10 (more sag) and +5, +10 mm (reverse sag), via scripts/defect_sweep.py's code
path (slow on the CPU, seconds on a GPU). Writes the figures and findings.json.
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.analysis import filtered_at_stats_rate  # noqa: E402
from oclwarp.analysis.psd import welch_psd  # noqa: E402
from oclwarp.analysis.spwvd import spwvd  # noqa: E402
from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.study.metrics import peak_near  # noqa: E402
from oclwarp.tcud import solve_shape  # noqa: E402

SPAN = 10


def findings(z, catenary):
    """The paper's qualitative findings, each checked on the sweep."""
    x, F, rate = z["x_m"], z["contact_force_N"], float(z["rate_hz"])
    t = np.arange(x.shape[1]) / rate
    filt = [filtered_at_stats_rate(t, x[b], F[b], rate) for b in range(len(F))]
    x0, x1 = z["section_m"]
    rows = []
    for b in range(len(F)):
        _, xs, fs = filt[b]
        sel = (xs >= x0) & (xs <= x1)
        d, dz = int(z["dropper"][b]), float(z["dz_mm"][b])
        row = {"dropper": d, "dz_mm": dz, "std_N": float(fs[sel].std()), "local_peak_N": None, "peak_offset_m": None}
        if d:
            xd = catenary.dropper_x(SPAN, d)
            peak, at = peak_near(xs, fs, xd, catenary.dropper_interval_m)
            row.update(local_peak_N=peak, peak_offset_m=at - xd)
        rows.append(row)
    healthy = rows[0]
    _, xs0, fs0 = filt[0]
    for r in rows[1:]:
        r["healthy_local_peak_N"] = peak_near(xs0, fs0, catenary.dropper_x(SPAN, r["dropper"]),
                                              catenary.dropper_interval_m)[0]
        r["peak_rise_N"] = r["local_peak_N"] - r["healthy_local_peak_N"]
    sag = [r for r in rows[1:] if r["dz_mm"] < 0]
    by = {(r["dropper"], r["dz_mm"]): r for r in rows[1:]}
    out = {
        "std_change_max_pct": max(abs(r["std_N"] - healthy["std_N"]) / healthy["std_N"] * 100 for r in rows[1:]),
        "peak_rises_with_abs_dz": [
            {"dropper": d, "rise_5mm_N": by[(d, -5.0)]["peak_rise_N"], "rise_10mm_N": by[(d, -10.0)]["peak_rise_N"]}
            for d in range(1, catenary.droppers_in(SPAN) + 1) if (d, -5.0) in by and (d, -10.0) in by],
        "rise_by_dropper_at_minus5_N": {r["dropper"]: r["peak_rise_N"] for r in sag if r["dz_mm"] == -5.0},
        "mean_peak_offset_m": float(np.mean([r["peak_offset_m"] for r in sag])),
        "reverse_sag": {f"{r['dropper']}:{r['dz_mm']:+g}": r["peak_rise_N"] for r in rows[1:] if r["dz_mm"] > 0},
        "rows": rows,
    }
    rise5 = out["rise_by_dropper_at_minus5_N"]
    out["first_last_raise_most"] = bool(rise5) and max(rise5, key=rise5.get) in (1, 9)
    return out


def figures(z, m, out_dir):
    from oclwarp.viz.png import pyplot, save_png

    plt = pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = m.catenary
    x, F, rate, speed = z["x_m"], z["contact_force_N"], float(z["rate_hz"]), float(z["speed_kmh"]) / 3.6
    t = np.arange(x.shape[1]) / rate
    rows = list(zip(z["dropper"].tolist(), z["dz_mm"].tolist()))
    idx = {r: b for b, r in enumerate(rows)}
    filt = {b: filtered_at_stats_rate(t, x[b], F[b], rate) for b in range(len(F))}
    # Figs. 7-8: the configuration with a defect
    try:
        from oclwarp.viz.static import render_shape

        render_shape(solve_shape(m, [Defect(SPAN, 1, -0.010)]), out / "fig07_08_configuration.png",
                     healthy=solve_shape(m))
    except ImportError:
        pass
    # Figs. 10-11: force around each defective dropper for d = 0, -5, -10 mm
    fig, axs = plt.subplots(3, 3, figsize=(12, 8), sharey=True)
    for d, ax in zip(range(1, c.droppers_in(SPAN) + 1), axs.ravel()):
        xd = c.dropper_x(SPAN, d)
        for key, style in (((0, 0.0), "k-"), ((d, -5.0), "C0-"), ((d, -10.0), "C3-")):
            if key in idx:
                _, xs, fs = filt[idx[key]]
                sel = np.abs(xs - xd) <= 3 * c.dropper_interval_m
                ax.plot(xs[sel], fs[sel], style, lw=1, label=f"d = {key[1]:g} mm")
        ax.axvline(xd, color="0.5", ls=":")
        ax.set_title(f"dropper {d}", fontsize=9)
    axs[0, 0].legend(fontsize=7)
    fig.supxlabel("pantograph position (m)")
    fig.supylabel("contact force, 0-20 Hz (N)")
    fig.tight_layout()
    save_png(fig, out / "fig10_11_force_around_defects.png", dpi=100)
    # Fig. 12: local peaks against dropper position
    f = findings(z, c)
    fig, ax = plt.subplots(figsize=(7, 4))
    for dz, color in ((-5.0, "C0"), (-10.0, "C3"), (5.0, "C2"), (10.0, "C1")):
        pts = [(r["dropper"], r["local_peak_N"]) for r in f["rows"][1:] if r["dz_mm"] == dz]
        if pts:
            ax.plot(*zip(*pts), "o-", color=color, label=f"d = {dz:+g} mm")
    hp = sorted({(r["dropper"], r["healthy_local_peak_N"]) for r in f["rows"][1:]})
    ax.plot(*zip(*hp), "k--", label="healthy")
    ax.set_xlabel("defective dropper")
    ax.set_ylabel("local peak of contact force (N)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, out / "fig12_local_peaks.png", dpi=100)
    # Fig. 13: PSD, global (whole recorded run) and local (the defective span)
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, color, label in (((0, 0.0), "k", "healthy"), ((1, -10.0), "C3", "dropper 1, -10 mm")):
        b = idx[key]
        spec = welch_psd(F[b], rate, speed)
        ax.semilogy(spec.spatial_frequency_per_m[1:], spec.power[1:], color=color, lw=1, label=f"global, {label}")
        sel = (x[b] >= c.support_x(SPAN - 1)) & (x[b] <= c.support_x(SPAN))
        spec = welch_psd(F[b][sel], rate, speed)
        ax.semilogy(spec.spatial_frequency_per_m[1:], spec.power[1:], color=color, lw=1, ls="--",
                    label=f"local (span {SPAN}), {label}")
    for w in (c.span_length(SPAN), c.dropper_interval_m):
        ax.axvline(1 / w, color="0.5", ls=":")
    ax.set_xlim(0, 0.3)
    ax.set_xlabel("spatial frequency (1/m)")
    ax.set_ylabel("PSD (N²/Hz)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, out / "fig13_psd.png", dpi=100)
    # Fig. 14: SPWVD without and with defects (dropper 3, 5, 9 at -5 mm)
    keys = [(0, 0.0), (3, -5.0), (5, -5.0), (9, -5.0)]
    fig, axs = plt.subplots(len(keys), 1, figsize=(10, 10), sharex=True)
    for key, ax in zip(keys, axs):
        _, xs, fs = filt[idx[key]]
        tf = spwvd(fs - fs.mean(), 200.0, time_window=51, lag_window=255)
        keep = tf.frequency_hz <= 25
        ax.pcolormesh(xs, tf.frequency_hz[keep], np.maximum(tf.power[:, keep].T, 0), shading="auto")
        ax.axhline(speed / c.dropper_interval_m, color="w", ls="--", lw=0.7)
        if key[0]:
            ax.axvline(c.dropper_x(SPAN, key[0]), color="C3", ls="--", lw=0.8)
        ax.set_ylabel("Hz")
        ax.set_title("healthy" if not key[0] else f"dropper {key[0]} of span {SPAN}, d = {key[1]:g} mm", fontsize=9)
    axs[-1].set_xlabel("pantograph position (m)")
    fig.tight_layout()
    save_png(fig, out / "fig14_spwvd.png", dpi=100)
    # Fig. 15 (section V): reverse sag
    fig, ax = plt.subplots(figsize=(8, 4))
    xd = c.dropper_x(SPAN, 1)
    for key, style in (((0, 0.0), "k-"), ((1, 5.0), "C2-"), ((1, 10.0), "C1-"), ((1, -10.0), "C3-")):
        if key in idx:
            _, xs, fs = filt[idx[key]]
            sel = np.abs(xs - xd) <= 4 * c.dropper_interval_m
            ax.plot(xs[sel], fs[sel], style, lw=1, label=f"d = {key[1]:+g} mm")
    ax.axvline(xd, color="0.5", ls=":")
    ax.set_xlabel("pantograph position (m)")
    ax.set_ylabel("contact force, 0-20 Hz (N)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, out / "fig15_reverse_sag.png", dpi=100)
    return f


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sweep", default=None)
    add_device_option(ap, None)
    ap.add_argument("--out", default="docs/figures/paper")
    a = ap.parse_args()
    sweep = a.sweep
    if sweep is None:
        sweep = str(Path(a.out) / "sweep_seed18_320.npz")
        cmd = [sys.executable, str(Path(__file__).with_name("defect_sweep.py")), "--model", "seed18", "--span",
               str(SPAN), "--dz-mm", "-5", "-10", "5", "10", "--out", sweep]
        if a.device:
            cmd += ["--device", a.device]
        subprocess.run(cmd, check=True)
    z = np.load(sweep)
    f = figures(z, load_model("seed18"), a.out)
    Path(a.out, "findings.json").write_text(json.dumps(f, indent=1))
    print(json.dumps({k: v for k, v in f.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
