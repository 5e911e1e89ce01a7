"""`oclwarp identify trace.npz --model MODEL`: the dropper defects that best explain a trace."""
from __future__ import annotations

from .common import add_device_option, add_output_options, add_precision_option, emit, engine_device, speed_kmh, writable


def run(args):
    from ..analysis.trace import load_trace
    from ..identify import IdentifyOptions, identify
    from ..model import load_model

    writable(args.png, "--png", folder=True)
    model = load_model(args.model, args.spans)
    trace = load_trace(args.trace)
    speed = None if args.speed is None else speed_kmh(args.speed)
    opts = IdentifyOptions(max_defects=args.max_defects)
    res = identify(trace, model, section_m=None if args.section is None else tuple(args.section),
                   speeds_m_s=None if speed is None else [speed], options=opts,
                   device=engine_device(args.device), precision=args.precision)
    if args.png:
        from ..viz.plots import identification_png  # matplotlib only when pictures are asked for

        identification_png(args.png, res, model.catenary)
    rep = res.report()
    found = "; ".join(f"span {d['span']} (supports {d['supports'][0]}-{d['supports'][1]}) dropper {d['dropper']} "
                      f"({d['x_m']:.1f} m): dz {d['dz_mm']:+.1f} +- {d['dz_sigma_mm']:.1f} mm, confidence "
                      f"{100 * d['confidence']:.1f} %" for d in rep["defects"])
    text = ((f"defects: {found}" if found else "no defect: the line's own irregularity explains the trace within the noise")
            + f" (speed {rep['speed_kmh']:.1f} km/h, reported {rep['reported_speed_kmh']:.1f}; set force "
              f"{rep['set_force_N']:.1f} N; chi-square {rep['chi2_healthy']:.0f} healthy, {rep['chi2_final']:.0f} "
              f"identified, on {rep['independent_samples']:.0f} samples; {rep['lines_simulated']} lines simulated "
              f"in {rep['wall_s']:.1f} s)")
    emit(args, rep, text)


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
    add_device_option(p)
    add_precision_option(p, 64)
    p.add_argument("--png", metavar="DIR", help="write identify.png (trace, fits, ranked candidates) to DIR")
    add_output_options(p)
    p.set_defaults(func=run)
