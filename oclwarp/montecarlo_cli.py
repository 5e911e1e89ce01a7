"""`oclwarp montecarlo` and `oclwarp report` (Parquet tables of defect studies)."""
from __future__ import annotations

from .model import ModelError


def cmd_montecarlo(args):
    from .cli import _emit, _model_and_defects
    from .montecarlo import DzDistribution, grid_defects, run_study, sample_defects
    from .simulate_cli import _device

    model, _ = _model_and_defects(args)
    if args.samples < 1 or args.samples > 10_000_000:
        raise ModelError(f"--samples {args.samples} is out of range: allowed 1 .. 10000000")
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise ModelError(f"--workers {args.workers} is out of range: allowed 1 .. 1024")
    study = {"seed": args.seed, "dz_mm": args.dz_mm, "defects_per_line": args.defects_per_line, "grid": args.grid}
    if args.grid:
        spans, drops, dzs = args.grid.split(":")
        defect_sets = grid_defects(model, [int(s) for s in spans.split(",")], [int(d) for d in drops.split(",")],
                                   [float(z) for z in dzs.split(",")])
    else:
        defect_sets = sample_defects(model, args.samples, args.seed, DzDistribution.parse(args.dz_mm),
                                     args.defects_per_line)
    summary = run_study(model, defect_sets, args.out, speed_m_s=args.speed / 3.6, batch=args.batch,
                        device=_device(args.device), precision=args.precision, progress=not args.json,
                        study=study, rerun_samples=_samples(args.rerun_samples), rerun_dir=args.rerun_dir,
                        workers=args.workers)
    text = (f"{summary['samples']} samples in {summary['batches']} batches -> {summary['out']} "
            f"({summary['wall_s']:.1f} s, {summary['samples_per_hour']:.0f} samples/h; "
            f"complete: {summary['complete']})")
    _emit(args, summary, text)


def _samples(text):
    if not text:
        return ()
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ModelError(f"--rerun-samples {text!r}: expected sample numbers like 0,5,17") from None


def cmd_report(args):
    from .cli import _emit
    from .montecarlo import report_pngs, report_summary

    rep = report_summary(args.table)
    if args.png:
        rep["pictures"] = [str(p) for p in report_pngs(args.table, args.png)]
    _emit(args, rep, "\n".join(f"{k}: {v}" for k, v in rep.items()))


def add_commands(sub, common):
    p = sub.add_parser("montecarlo", help="batched defect Monte Carlo to a Parquet table (resumable)")
    common(p, defects=False)
    p.add_argument("--speed", type=float, default=320.0, help="train speed, km/h")
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dz-mm", default="uniform:-10:5",
                   help="defect dz distribution, mm: normal:MEAN:STD | uniform:LO:HI | choice:A,B,...")
    p.add_argument("--defects-per-line", type=int, default=1)
    p.add_argument("--grid", default=None, metavar="SPANS:DROPPERS:DZ_MM",
                   help="a sweep instead of sampling, e.g. 5:1,2,3,4,5,6,7,8,9:-5,-10")
    p.add_argument("--batch", type=int, default=256, help="instances per launch")
    p.add_argument("--device", default=None)
    p.add_argument("--precision", type=int, default=32, choices=(32, 64))
    p.add_argument("--workers", type=int, default=None,
                   help="processes for the TCUD shapes and static starts (default: all cores but one)")
    p.add_argument("--out", default="results.parquet")
    p.add_argument("--rerun-samples", default="", metavar="N,N,...", help="samples to record for the viewer")
    p.add_argument("--rerun-dir", default="recordings", help="where their .rrd files go")
    p.set_defaults(func=cmd_montecarlo)
    p = sub.add_parser("report", help="pictures and summary of a montecarlo table")
    p.add_argument("table")
    p.add_argument("--png", metavar="DIR")
    p.add_argument("--json", action="store_true")
    p.add_argument("-v", "--verbose", action="store_true")
    p.set_defaults(func=cmd_report)
