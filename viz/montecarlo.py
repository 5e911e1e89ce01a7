"""Pictures of a Monte Carlo table (`oclwarp report --png`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .png import pyplot, save_png


def report_pngs(path, out_dir) -> list[Path]:
    """Local peak against dropper position and dz (paper Fig. 12 over the whole sample),
    distributions of the statistics, detector hit rate by dropper."""
    from oclwarp.study import read_table

    plt = pyplot()

    t = read_table(path)
    ok = [i for i, s in enumerate(t["status"]) if s == "ok"]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        written.append(save_png(fig, out / name))

    drop = np.array([t["defect_dropper"][i][0] for i in ok])
    dz = np.array([t["defect_dz_mm"][i][0] for i in ok])
    peak = np.array([t["local_peak_N"][i] for i in ok])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    sc = ax.scatter(drop + np.random.default_rng(0).uniform(-0.2, 0.2, drop.size), peak, c=dz, cmap="coolwarm", s=10)
    fig.colorbar(sc, ax=ax, label="dz (mm)")
    ax.set_xlabel("defective dropper")
    ax.set_ylabel("local peak of the 20 Hz contact force (N)")
    droppers = range(1, int(drop.max()) + 1) if drop.size else range(1, 2)  # as many as the line has
    ax.set_xticks(list(droppers))
    fig.tight_layout()
    save(fig, "local_peak.png")
    keys = {"mean_N": "mean contact force (N)", "std_N": "standard deviation (N)", "max_N": "maximum (N)",
            "min_N": "minimum (N)", "max_uplift_mm": "steady-arm uplift, max (mm)",
            "local_peak_N": "local peak at the defect (N)"}
    fig, axs = plt.subplots(2, 3, figsize=(12, 7))
    for ax, (k, label) in zip(axs.ravel(), keys.items()):
        ax.hist([t[k][i] for i in ok], bins=30, color="C0")
        ax.set_xlabel(label, fontsize=10)
        ax.set_ylabel("samples", fontsize=10)
        ax.tick_params(labelsize=9)
        ax.xaxis.set_major_locator(plt.MaxNLocator(5))
        ax.yaxis.set_major_locator(plt.MaxNLocator(integer=True))  # counts
        ax.ticklabel_format(axis="x", useOffset=False, style="plain")  # no offset text over the label
    fig.suptitle(f"{len(ok)} samples", fontsize=11)
    fig.tight_layout()
    save(fig, "statistics.png")
    hit = np.array([bool(t["detector_hit"][i]) for i in ok])
    fig, ax = plt.subplots(figsize=(7, 4))
    counts = [int(np.sum(drop == d)) for d in droppers]
    rates = [hit[drop == d].mean() if n else 0.0 for d, n in zip(droppers, counts)]
    bars = ax.bar(list(droppers), rates, color=["C2" if n else "none" for n in counts],
                  edgecolor=["C2" if n else "0.6" for n in counts], hatch=None)
    for b, d, n, r in zip(bars, droppers, counts, rates):  # a dropper without samples is not a 0 % rate
        ax.annotate(f"{100 * r:.0f} % of {n}" if n else "no samples", (b.get_x() + b.get_width() / 2, max(r, 0.0)),
                    ha="center", va="bottom", fontsize=8, color="k" if n else "0.5")
    ax.set_ylim(0, 1.1)
    ax.set_xticks(list(droppers))
    ax.set_xlabel("defective dropper")
    ax.set_ylabel("detector hit rate")
    fig.tight_layout()
    save(fig, "detector.png")
    return written
