"""`oclwarp identify trace.npz --model MODEL`: the dropper defects that best explain a trace."""
from __future__ import annotations

from .common import add_device_option, add_output_options, add_precision_option, emit, engine_device, speed_kmh, writable


def _unseen(unseen) -> str:
    """The droppers the trace does not see, span by span: '' where it sees every one searched."""
    by_span = {}
    for u in unseen:
        by_span.setdefault(u["span"], []).append(u["dropper"])
    if not by_span:
        return ""
    spans = "; ".join(f"span {k} dropper{'s' if len(v) > 1 else ''} {', '.join(map(str, sorted(v)))}"
                      for k, v in sorted(by_span.items()))
    return ("droppers the contact force does not see (no defect there within the search's range would be found: "
            f"a wire out of running over an overlap, say): {spans}")


def _limit(rep) -> str:
    """The section's detection limit: the smallest defect that would be found at each dropper the
    trace sees (candidates' detectable_dz_mm, the unseen left out), lowest to highest, with the
    band's noise it stands on: where the band is noisy (the line model erring there, its start,
    damping or tensions), "no defect" says only that there is none above this limit."""
    unseen = {(u["span"], u["dropper"]) for u in rep["unseen"]}
    dz = [c["detectable_dz_mm"] for c in rep["candidates"]
          if (c["span"], c["dropper"]) not in unseen and c["detectable_dz_mm"] is not None]
    if not dz:
        return "the trace sees none of the section's droppers"
    return (f"detection limit {min(dz):.1f}-{max(dz):.1f} mm at the droppers it sees, on the band's noise of "
            f"{rep['band_sigma_N']:.1f} N")


def _text(rep) -> str:
    found = "; ".join(f"span {d['span']} (supports {d['supports'][0]}-{d['supports'][1]}) dropper {d['dropper']} "
                      f"({d['x_m']:.1f} m): dz {d['dz_mm']:+.1f} +- {d['dz_sigma_mm']:.1f} mm, confidence "
                      f"{100 * d['confidence']:.1f} %" for d in rep["defects"])
    return ((f"defects: {found}" if found else "no defect: the line's own irregularity explains the trace within the noise")
            + f" (speed {rep['speed_kmh']:.1f} km/h, reported {rep['reported_speed_kmh']:.1f}; set force "
              f"{rep['set_force_N']:.1f} N; chi-square {rep['chi2_healthy']:.0f} healthy, {rep['chi2_final']:.0f} "
              f"identified, on {rep['independent_samples']:.0f} samples; {rep['lines_simulated']} lines simulated "
              f"in {rep['wall_s']:.1f} s)") + f"\n{_limit(rep)}" + (f"\n{_unseen(rep['unseen'])}" if rep["unseen"] else "")


def _csv(rows, columns) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def run(args):
    from ..analysis.trace import load_trace
    from ..errors import OptionError, check_range
    from ..identify import SUSPECT_COLUMNS, MAX_PRIOR_M, IdentifyOptions, identify, identify_line, suspects
    from ..io import atomic_write_text
    from ..model import load_model

    writable(args.png, "--png", folder=True)
    csv_path = writable(args.csv, "--csv")
    if args.whole_run and args.section is not None:
        raise OptionError("--whole-run searches every section the trace covers: give it or --section, not both")
    if args.csv and not args.whole_run:
        raise OptionError("--csv writes the line's table of suspects: it needs --whole-run")
    model = load_model(args.model, args.spans)
    trace = load_trace(args.trace)
    speed = None if args.speed is None else speed_kmh(args.speed)
    check_range("--irregularity-mm", args.irregularity_mm, 0.0, 1e3 * MAX_PRIOR_M, "mm")
    # (the default is IdentifyOptions', read here: the identifier is imported only when it runs)
    lead = IdentifyOptions().lead_spans if args.lead_spans is None else args.lead_spans
    check_range("--lead-spans", lead, *IdentifyOptions.__dataclass_fields__["lead_spans"].metadata["range"], "spans")
    opts = IdentifyOptions(max_defects=args.max_defects, irregularity_std_m=args.irregularity_mm / 1e3, lead_spans=lead)
    common = dict(options=opts, device=engine_device(args.device), precision=args.precision)
    if args.whole_run:
        results = identify_line(trace, model, speed_m_s=speed, **common)
    else:
        results = [identify(trace, model, section_m=None if args.section is None else tuple(args.section),
                            speeds_m_s=None if speed is None else [speed], **common)]
    if args.png:
        from ..viz.plots import identification_png  # matplotlib only when pictures are asked for

        for r in results:
            name = "identify.png" if len(results) == 1 else f"identify_{r.section_m[0]:g}-{r.section_m[1]:g}.png"
            identification_png(args.png, r, model.catenary, name=name)
    if not args.whole_run:
        rep = results[0].report()
        emit(args, rep, _text(rep))
        return
    table = suspects(results)
    if csv_path is not None:
        atomic_write_text(csv_path, _csv(table, SUSPECT_COLUMNS))
    reps = [r.report() for r in results]
    lines = [f"{len(results)} sections, {results[0].section_m[0]:g} .. {results[-1].section_m[1]:g} m: "
             f"{len(table)} suspect(s)"]
    lines += [f"  span {row['span']} dropper {row['dropper']} at {row['x_m']:.1f} m (supports {row['support_before']}-"
              f"{row['support_after']}): dz {row['dz_mm']:+.1f} +- {row['dz_sigma_mm']:.1f} mm, confidence "
              f"{100 * row['confidence']:.1f} %" for row in table]
    lines += [f"  {rep['section_m'][0]:g}-{rep['section_m'][1]:g} m: {_limit(rep)}" for rep in reps]
    unseen = list({(u["span"], u["dropper"]): u for rep in reps for u in rep["unseen"]}.values())
    if unseen:
        lines.append(_unseen(unseen))
    emit(args, {"suspects": table, "sections": reps}, "\n".join(lines))


def register(sub) -> None:
    p = sub.add_parser("identify", help="the dropper defects (span, dropper, dz) that best explain a contact-force trace")
    p.add_argument("trace", help=".npz with t_s, x_m, contact_force_N (as `simulate --out` writes, or measured; "
                                 "optional speed_m_s or speed_kmh, section_m)")
    p.add_argument("--model", default="en50318", help="the line's design: preset (en50318, seed18) or a .toml")
    p.add_argument("--spans", type=int, default=None, help="override the number of spans")
    p.add_argument("--speed", type=float, default=None,
                   help="the reported train speed, km/h, searched +-3 %% (default: the trace's speed_kmh or "
                        "speed_m_s, else its x over t)")
    p.add_argument("--section", type=float, nargs=2, default=None, metavar=("X0_M", "X1_M"),
                   help="the section whose droppers are searched, m (default: the trace's section_m, else the "
                        "model's central two spans)")
    p.add_argument("--max-defects", type=int, default=3, help="the most defects looked for in the section (0 .. 20)")
    p.add_argument("--irregularity-mm", type=float, default=1.5,
                   help="the line's normal height irregularity at the droppers, mm rms, correlated over 20 m: the "
                        "prior a defect must depart from (0 .. 50; 0: the line as designed, each dropper within "
                        "0.5 mm)")
    p.add_argument("--lead-spans", type=float, default=None,
                   help="spans before the section where the identifier's lines start, clipped at the first "
                        "support: where the trace's pantograph began on this line (0 .. 1000; a run measured from "
                        "the wire's entry: the section's spans from the first support, or any larger number)")
    add_device_option(p)
    add_precision_option(p, 64)
    p.add_argument("--whole-run", action="store_true",
                   help="search every two-span section the trace covers (an inspection run), in the same batches; "
                        "one table of suspects for the line")
    p.add_argument("--csv", metavar="FILE", help="with --whole-run: write the table of suspects as CSV")
    p.add_argument("--png", metavar="DIR", help="write identify.png (trace, fits, ranked candidates) to DIR "
                                                "(identify_X0-X1.png a section with --whole-run)")
    add_output_options(p)
    p.set_defaults(func=run)
