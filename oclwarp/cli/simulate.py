"""`oclwarp simulate`: one dynamic run on the CPU or a CUDA GPU (km/h only at this interface)."""
from __future__ import annotations

import dataclasses
import logging

from ..errors import OptionError
from .common import (add_device_option, add_model_options, add_output_options, add_precision_option, add_speed_option,
                     add_train_options, emit, engine_device, model_and_defects, pantograph_label, writable)

log = logging.getLogger("oclwarp")


def run(args):
    from ..reports import run_report
    from ..simulate import Scenario, simulate

    model, defects = model_and_defects(args)
    writable(args.out, "--out")
    writable(args.rerun, "--rerun")
    from ..prepare import Preparation

    prep = Preparation(model)
    if args.shape:
        from ..results import defect_key
        from ..tcud import load_shape

        shape = load_shape(args.shape, prep.mesh, model)
        if defects and defect_key(defects) != defect_key(shape.defects):
            raise OptionError(f"--shape {args.shape} holds the defects {list(shape.defects)}; --defect asks for "
                             f"others: give one or the other")
        defects = list(shape.defects)
        prep.shapes[defect_key(defects)] = shape
    record = {0: True} if args.rerun else None
    res = simulate(model, [Scenario(args.speed / 3.6, tuple(defects), args.set_force)], preparation=prep,
                   device=engine_device(args.device), precision=args.precision, dt_s=args.dt,
                   section_m=None if args.section is None else tuple(args.section), rate_hz=args.rate, record=record,
                   progress=not args.json)
    run_ = res.runs[0]
    if args.out:
        res.save(args.out)
        log.info("run saved to %s", args.out)
    if args.rerun:
        from ..viz.rerun_log import log_run  # rerun only when a recording is asked for

        log_run(res, 0, args.rerun)
    if run_.stats is None:
        text = f"run diverged at t = {run_.diverged_at_s} s"
    else:
        def stats_text(p):
            s = p.stats
            return (f"mean {s['mean_N']:.1f} N ({100 * (s['mean_N'] / p.set_force_N - 1):+.1f} % of set), "
                    f"std {s['std_N']:.1f} N, max {s['max_N']:.1f} N, min {s['min_N']:.1f} N, mean +- 3 std "
                    f"{s['stat_min_N']:.1f} .. {s['stat_max_N']:.1f} N, contact loss "
                    f"{s['contact_loss_pct']:.2f} %, max uplift {s['max_uplift_mm']:.1f} mm")

        cost = f"{res.steps} steps of {res.dt_s:.3e} s on {res.device}, {res.wall_s:.1f} s"
        where = f"section {res.section_m[0]:g}-{res.section_m[1]:g} m"
        if not run_.trailing:
            text = (f"{model.name} at {args.speed:g} km/h, set force {run_.set_force_N:.1f} N, {where}: "
                    f"{stats_text(run_.pantographs[0])} ({cost})")
        else:
            text = f"{model.name} at {args.speed:g} km/h, {where} ({cost}):" + "".join(
                f"\n  {pantograph_label(q, p.distance_m)}, set force {p.set_force_N:.1f} N: "
                f"{stats_text(p)}" for q, p in enumerate(run_.pantographs))
        for z in run_.zone_stats:  # a line of tension sections: each section's plain part and overlap
            text += (f"\n  {z['zone']} ({z['x_m'][0]:g}-{z['x_m'][1]:g} m): "
                     f"{stats_text(dataclasses.replace(run_.pantographs[0], stats=z['stats']))}")
    emit(args, run_report(res, run_), text)
    if run_.diverged_at_s is not None:
        raise OptionError(f"the run diverged at t = {run_.diverged_at_s:.4f} s; try a smaller --dt")


def register(sub) -> None:
    p = sub.add_parser("simulate", help="pantograph-OCL dynamic interaction at constant speed")
    add_model_options(p)
    add_train_options(p)
    add_output_options(p)
    add_speed_option(p, None, required=True)
    p.add_argument("--set-force", type=float, default=None, metavar="N",
                   help="the (leading) pantograph's set force, the constant force on its lower frame, N (default: "
                        "0.00097 v^2 + 70 with v in km/h, EN 50367's target mean)")
    add_device_option(p)
    add_precision_option(p, 64)
    p.add_argument("--dt", type=float, default=None, help="time step, s (default: from the stability limit)")
    p.add_argument("--rate", type=float, default=1000.0, help="contact-force sample rate, Hz")
    p.add_argument("--section", type=float, nargs=2, default=None, metavar=("X0_M", "X1_M"),
                   help="analysis section, m (default: the central two spans)")
    p.add_argument("--shape", metavar="FILE.npz", help="run on a shape that `oclwarp shape --out` saved (its defects)")
    p.add_argument("--out", help="save the run (.npz)")
    p.add_argument("--rerun", metavar="FILE.rrd", help="log the 3-D wire motion and force traces to a rerun recording (.rrd)")
    p.set_defaults(func=run)
