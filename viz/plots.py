"""Matplotlib pictures of a contact-force analysis (off-screen, Agg)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .png import pyplot, save_png


def analysis_pngs(out_dir, result, dpi=110) -> list[Path]:
    """force.png (raw and 20 Hz against position), psd.png (marked wavelengths), spwvd.png of an
    `analysis.trace.TraceAnalysis`."""
    from oclwarp.analysis import filtered_at_stats_rate
    from oclwarp.analysis.spwvd import spwvd

    tr, geo = result.trace, result.geometry
    t, x, f, rate, speed = tr.t_s, tr.x_m, tr.force_N, tr.rate_hz, tr.speed_m_s
    section, spec, peaks, det = result.section_m, result.spectrum, result.peaks, result.detection
    plt = pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ts, xs, fs = filtered_at_stats_rate(t, x, f, rate)
    written = []

    def save(fig, name):
        written.append(save_png(fig, out / name, dpi))

    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(x, f, lw=0.5, color="0.6", label="raw")
    ax.plot(xs, fs, lw=1.2, color="C0", label="0-20 Hz")
    if result.reference is not None:
        ref = result.reference
        _, rx, rf = filtered_at_stats_rate(ref.t_s, ref.x_m, ref.force_N, ref.rate_hz)
        ax.plot(rx, rf, lw=1.0, color="C1", ls="--", label="healthy reference, 0-20 Hz")
    ax.axvspan(*section, color="C2", alpha=0.08, label="analysis section")
    for k, (a, b) in enumerate(geo.overlaps_m):  # where the pantograph passes from one section's wire to the next
        ax.axvspan(a, b, color="0.5", alpha=0.15, hatch="//", label="overlap" if k == 0 else None)
    if det.flagged:
        ax.axvline(det.location_m, color="C3", ls="--", label=f"detected defect {det.location_m:.1f} m")
    ax.set_xlabel("pantograph position (m)")
    ax.set_ylabel("contact force (N)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save(fig, "force.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    sel = spec.frequency_hz > 0
    # per spatial frequency: S(k) = v S(f), N² m, so that the area under it is the variance
    spatial = spec.power[sel] * speed
    ax.semilogy(spec.spatial_frequency_per_m[sel], spatial, lw=1)
    top = ax.get_ylim()[1]
    spans = [(w, "span" if len(geo.passed_spans) == 1 else f"span {w:g} m") for w in geo.passed_spans]
    for w, name in spans + [(geo.dropper_interval_m, "dropper interval")]:
        ax.axvline(1 / w, color="C3", ls=":")  # the line's own wavelengths, where its peaks belong
        ax.annotate(f"{name}\n{w:g} m", (1 / w, top), fontsize=8, color="C3", va="top", ha="left",
                    xytext=(3, 0), textcoords="offset points")
    for p in peaks:
        if p.near:
            ax.plot(1 / p.wavelength_m, p.power * speed, "o", color="C3", ms=4)
    ax.set_xlim(0, 0.5)
    # the y range from the spectrum's peaks down three decades, not from its deepest dip
    shown = spatial[spec.spatial_frequency_per_m[sel] <= 0.5]
    if shown.size and np.max(shown) > 0:
        ax.set_ylim(np.max(shown) * 1e-3, np.max(shown) * 3)
    ax.set_xlabel("spatial frequency (1/m)")
    ax.set_ylabel("PSD of the contact force (N² m)")
    fig.tight_layout()
    save(fig, "psd.png")

    inside = (xs >= section[0] - geo.span_m) & (xs <= section[1] + geo.span_m)
    tf = spwvd(fs[inside] - fs[inside].mean(), 200.0, time_window=51, lag_window=255)  # 0.25 s, 1.3 s
    fig, ax = plt.subplots(figsize=(11, 4))
    keep = tf.frequency_hz <= 30
    power = np.maximum(tf.power[:, keep].T, 0)
    db = 10 * np.log10(np.maximum(power, power.max() * 1e-4) / power.max())  # dB below the peak, 40 dB shown
    mesh = ax.pcolormesh(xs[inside], tf.frequency_hz[keep], db, shading="auto", cmap="viridis", vmin=-40, vmax=0)
    fig.colorbar(mesh, ax=ax, label="SPWVD, dB relative to the peak")
    ax.axhline(speed / geo.dropper_interval_m, color="w", ls="--", lw=0.8, label="dropper interval")
    if det.flagged:
        ax.axvline(det.location_m, color="C3", ls="--", label="detected defect")
    ax.set_xlabel("pantograph position (m)")
    ax.set_ylabel("frequency (Hz)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save(fig, "spwvd.png")
    return written


def _plus_minus(dz_m: float, sigma_m: float) -> str:
    """dz ± sigma in mm, to the sigma's first significant digit (two where it starts with 1)."""
    dz, sigma = 1e3 * dz_m, 1e3 * sigma_m
    if not (np.isfinite(sigma) and sigma > 0):
        return f"{dz:+.1f}"
    lead = int(np.floor(np.log10(sigma)))
    digits = max(0, -lead + (1 if f"{sigma:e}"[0] == "1" else 0))
    return f"{dz:+.{digits}f} ± {sigma:.{digits}f}"


def identification_png(out_dir, result, catenary, dpi=110, truth=(), name="identify.png") -> Path:
    """identify.png of an `identify.Identification`: the trace's band against the healthy and the
    identified line (top), and the round-1 ranking, how much each dropper as the one defect
    lowers the fit's objective (bottom; the droppers the trace does not see in grey). truth:
    (span, dropper, dz_m) of a synthetic trace's defects, marked."""
    plt = pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r = result
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(11, 7), gridspec_kw=dict(height_ratios=(3, 2)))
    ax.plot(r.x_m, r.measured_N, color="0.3", lw=1.2, label="trace (0-20 Hz)")
    ax.plot(r.x_m, r.healthy_N, color="C0", lw=1, label=f"healthy line at {3.6 * r.speed_m_s:.1f} km/h")
    if r.defects:
        ax.plot(r.x_m, r.fitted_N, color="C3", lw=1, ls="--", label="identified line")
    for d in r.defects:
        ax.axvline(d.x_m, color="C3", ls=":", lw=1)
        ax.annotate(f"{d.span}:{d.dropper}\n{_plus_minus(d.dz_m, d.dz_sigma_m)} mm\n{100 * d.confidence:.1f} %",
                    (d.x_m, ax.get_ylim()[1]),
                    fontsize=8, color="C3", va="top", ha="left")
    ax.set_xlabel("pantograph position (m)")
    ax.set_ylabel("contact force (N)")
    ax.set_title("no defect found" if not r.defects else
                 "found: " + ", ".join(f"span {d.span} dropper {d.dropper} {_plus_minus(d.dz_m, d.dz_sigma_m)} mm"
                                       for d in r.defects), fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)  # off the trace
    cands = sorted(r.candidates, key=lambda c: c["x_m"])
    xs = np.array([c["x_m"] for c in cands])
    drop = np.array([c["chi2_drop"] for c in cands])
    found = {(d.span, d.dropper) for d in r.defects}
    unseen = {(u["span"], u["dropper"]) for u in r.unseen}
    colors = ["C3" if (c["span"], c["dropper"]) in found else "0.75" if (c["span"], c["dropper"]) in unseen else "C0"
              for c in cands]
    bx.bar(xs, np.maximum(drop, 0.1), width=1.5, color=colors)
    bx.set_yscale("log")
    for t in truth:
        bx.axvline(catenary.dropper_x(t[0], t[1]), color="k", ls="--", lw=0.8)
    bx.set_xlim(ax.get_xlim())
    bx.set_xlabel("candidate dropper position (m); red: found" + ("; grey: not seen (no defect within the search "
                                                                   "would show)" if unseen else "")
                  + ("; dashed: the true defect" if truth else ""))
    bx.set_ylabel("objective drop as a defect")
    fig.tight_layout()
    return save_png(fig, out / name, dpi)


def line_force_png(runs, out_png, dpi=110) -> Path:
    """The 20 Hz contact force over a whole line, one panel per run (dicts of label, x_m,
    force_20Hz_N, wire_force_N, overlaps_m, support_x_m, section_m), each tension section's
    stretch and each overlap shaded, every support ticked."""
    plt = pyplot()
    fig, axes = plt.subplots(len(runs), 1, figsize=(14, 3.2 * len(runs)), sharex=True, squeeze=False)
    for ax, r in zip(axes[:, 0], runs):
        ax.plot(r["x_m"], r["force_20Hz_N"], lw=0.8, color="C0", label="contact force, 0-20 Hz")
        for k, (a, b) in enumerate(np.asarray(r["overlaps_m"]).reshape(-1, 2)):
            ax.axvspan(a, b, color="C3", alpha=0.12, label="overlap" if k == 0 else None)
        for x in r["support_x_m"]:
            ax.axvline(x, color="0.85", lw=0.5, zorder=0)
        edges = [r["x_m"][0]] + [v for ab in np.asarray(r["overlaps_m"]).reshape(-1, 2) for v in ab] + [r["x_m"][-1]]
        for k in range(0, len(edges), 2):
            ax.annotate(f"section {k // 2 + 1}", (0.5 * (edges[k] + edges[k + 1]), 1.0), xycoords=("data", "axes fraction"),
                        ha="center", va="bottom", fontsize=8)
        ax.set_ylabel("N")
        ax.set_title(r["label"], fontsize=9, loc="left")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("pantograph position (m)")
    fig.tight_layout()
    return save_png(fig, Path(out_png), dpi)
