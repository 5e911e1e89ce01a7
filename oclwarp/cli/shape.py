"""`oclwarp shape`: TCUD shape-finding, its report, a saved shape and a picture."""
from __future__ import annotations

import logging
from pathlib import Path

from .common import add_model_options, add_output_options, emit, model_and_defects, writable

log = logging.getLogger("oclwarp")


def run(args):
    from ..reports import shape_report
    from ..tcud import solve_shape

    model, defects = model_and_defects(args)
    writable(args.out, "--out")
    writable(args.png, "--png", folder=True)
    shape = solve_shape(model, defects)
    if args.out:
        shape.save(args.out, model)
        log.info("shape saved to %s", args.out)
    if args.png:
        from ..viz.static import render_shape  # pyvista only when a picture is asked for

        png = Path(args.png) / "shape.png"
        png.parent.mkdir(parents=True, exist_ok=True)
        render_shape(shape, png, healthy=solve_shape(model) if defects else None)
        log.info("picture written to %s", png)
    rep = shape_report(shape)
    lines = [f"TCUD {model.name}: {model.catenary.spans} spans, converged={rep['converged']} in "
             f"{rep['iterations']} iterations, max residual {rep['max_residual_N']:.2e} N, {shape.wall_s:.2f} s",
             "span  dropper pre-sag, mm (droppers 1..n)          unstrained lengths, m        steady arm at its "
             "start support, deg"]
    arms = {p["index"]: p["steady_arm_angle_deg"] for p in rep["supports"]}
    for span in range(1, model.catenary.spans + 1):
        ds = [d for d in rep["droppers"] if d["span"] == span]
        lines.append(f"{span:4d}  " + " ".join(f"{d['presag_mm']:5.1f}" for d in ds)
                     + f"   {min(d['unstrained_length_m'] for d in ds):.3f} .. "
                       f"{max(d['unstrained_length_m'] for d in ds):.3f}   {arms[span]:+.2f}")
    emit(args, rep, "\n".join(lines))


def register(sub) -> None:
    p = sub.add_parser("shape", help="TCUD shape-finding of the overhead contact line")
    add_model_options(p)
    add_output_options(p)
    p.add_argument("--out", help="save the shape (.npz); `simulate --shape` runs on it")
    p.add_argument("--png", metavar="DIR", help="render the configuration off-screen to DIR/shape.png (pyvista)")
    p.set_defaults(func=run)
