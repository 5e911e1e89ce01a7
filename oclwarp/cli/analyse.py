"""`oclwarp analyse run.npz`: statistics, PSD peaks and the defect detector of a recorded trace."""
from __future__ import annotations

from .common import add_output_options, emit, writable


def run(args):
    from ..analysis.trace import analyse_trace, load_trace
    from ..model import load_model

    writable(args.png, "--png", folder=True)
    trace = load_trace(args.run)
    reference = load_trace(args.reference) if args.reference else None
    result = analyse_trace(trace, reference, geometry=None if trace.geometry else load_model(args.model).catenary)
    if args.png:
        from ..viz.plots import analysis_pngs  # matplotlib only when pictures are asked for

        analysis_pngs(args.png, result)
    rep = result.report()
    d, s = rep["detector"], rep["stats"]
    text = (f"mean {s['mean_N']:.1f} N, std {s['std_N']:.1f} N, max {s['max_N']:.1f} N, min {s['min_N']:.1f} N; "
            f"PSD peaks at " + ", ".join(f"{p['wavelength_m']:.2f} m" for p in rep["psd"]["peaks"]) +
            (f"; defect flagged at {d['location_m']:.1f} m (score {d['score']:.1f})" if d["flagged"]
             else f"; no defect flagged (score {d['score']:.1f})"))
    emit(args, rep, text)


def register(sub) -> None:
    p = sub.add_parser("analyse", help="statistics, PSD and defect detector of a contact-force trace (.npz)")
    p.add_argument("run", help=".npz with t_s, x_m, contact_force_N (optional speed_kmh, section_m and the line's "
                               "span_length_m, dropper_interval_m)")
    p.add_argument("--reference", help="a healthy run of the same line (.npz)")
    p.add_argument("--model", default="en50318",
                   help="the line's model, for its span and dropper interval where the trace file does not carry "
                        "them (a measured trace); a run file of oclwarp carries them")
    p.add_argument("--png", metavar="DIR", help="write force, PSD and SPWVD pictures to DIR")
    add_output_options(p)
    p.set_defaults(func=run)
