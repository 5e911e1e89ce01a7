"""`oclwarp analyse run.npz`: statistics, PSD peaks and the defect detector of a recorded trace."""
from __future__ import annotations

from .common import add_output_options, emit, pantograph_label, warn, writable


def run(args):
    """Every pantograph of the file (a train's run file holds several): the leading one's report
    at the top, as for a single pantograph, and each one's in `pantographs`, leading first; a
    reference file's pantograph q is the reference of pantograph q."""
    from ..analysis.trace import analyse_trace, load_trace, pantograph_count
    from ..model import load_model

    writable(args.png, "--png", folder=True)
    n = pantograph_count(args.run)
    n_ref = pantograph_count(args.reference) if args.reference else 0
    results, lines = [], []
    for q in range(n):
        trace = load_trace(args.run, pantograph=q)
        reference = load_trace(args.reference, pantograph=min(q, n_ref - 1)) if args.reference else None
        if trace.geometry and args.model and q == 0:
            warn(f"--model {args.model} is not used: {args.run} carries its line's span and dropper interval")
        results.append(analyse_trace(trace, reference, geometry=None if trace.geometry
                                     else load_model(args.model or "en50318").catenary))
    if args.png:
        from ..viz.plots import analysis_pngs  # matplotlib only when pictures are asked for

        for q, result in enumerate(results):
            analysis_pngs(args.png if n == 1 else f"{args.png}/pantograph{q + 1}", result)
    reports = [r.report() for r in results]
    for q, rep in enumerate(reports):
        d, s = rep["detector"], rep["stats"]
        lines.append(("" if n == 1 else f"{pantograph_label(q, rep['distance_m'])}: ") +
                     f"mean {s['mean_N']:.1f} N, std {s['std_N']:.1f} N, max {s['max_N']:.1f} N, "
                     f"min {s['min_N']:.1f} N; PSD peaks at " +
                     ", ".join(f"{p['wavelength_m']:.2f} m" for p in rep["psd"]["peaks"]) +
                     (f"; defect flagged at {d['location_m']:.1f} m (score {d['score']:.1f})" if d["flagged"]
                      else f"; no defect flagged (score {d['score']:.1f})"))
    emit(args, dict(reports[0], pantographs=reports), "\n".join(lines))


def register(sub) -> None:
    p = sub.add_parser("analyse", help="statistics, PSD and defect detector of a contact-force trace (.npz)")
    p.add_argument("run", help=".npz with t_s, x_m, contact_force_N (optional speed_kmh, section_m and the line's "
                               "span_length_m, dropper_interval_m)")
    p.add_argument("--reference", help="a healthy run of the same line (.npz)")
    p.add_argument("--model", default=None,
                   help="the line's model, for its span and dropper interval where the trace file does not carry "
                        "them (a measured trace; default en50318); a run file of oclwarp carries them")
    p.add_argument("--png", metavar="DIR", help="write force, PSD and SPWVD pictures to DIR")
    add_output_options(p)
    p.set_defaults(func=run)
