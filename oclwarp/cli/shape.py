"""`oclwarp shape`: TCUD shape-finding, its report, a saved shape and a picture."""
from __future__ import annotations

import logging

from .common import add_model_options, add_output_options, emit, model_and_defects, writable

log = logging.getLogger("oclwarp")


def run(args):
    from ..reports import shape_report
    from ..tcud import solve_shape

    model, defects = model_and_defects(args)
    writable(args.out, "--out")
    writable(args.png, "--png")
    shape = solve_shape(model, defects)
    if args.out:
        shape.save(args.out)
        log.info("shape saved to %s", args.out)
    if args.png:
        from ..viz.static import render_shape  # pyvista only when a picture is asked for

        render_shape(shape, args.png, healthy=solve_shape(model) if defects else None)
        log.info("picture written to %s", args.png)
    rep = shape_report(shape)
    emit(args, rep, f"TCUD {model.name}: {model.catenary.spans} spans, converged={rep['converged']} in "
                    f"{rep['iterations']} iterations, max residual {rep['max_residual_N']:.2e} N, {shape.wall_s:.2f} s")


def register(sub) -> None:
    p = sub.add_parser("shape", help="TCUD shape-finding of the overhead contact line")
    add_model_options(p)
    add_output_options(p)
    p.add_argument("--out", help="save the shape (.npz) for the dynamic stage")
    p.add_argument("--png", help="render the configuration off-screen to a PNG (pyvista)")
    p.set_defaults(func=run)
