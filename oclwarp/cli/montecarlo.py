"""`oclwarp montecarlo`: a batched defect study to a Parquet table (resumable)."""
from __future__ import annotations

from pathlib import Path

from ..model import ModelError
from .common import add_model_options, add_output_options, add_train_options, emit, engine_device, model_and_defects, writable


def _samples(text):
    if not text:
        return ()
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ModelError(f"--rerun-samples {text!r}: expected sample numbers like 0,5,17") from None


def _grid(model, text):
    try:
        spans, drops, dzs = text.split(":")
        spans, drops = [int(s) for s in spans.split(",")], [int(d) for d in drops.split(",")]
        dzs = [float(z) for z in dzs.split(",")]
    except ValueError:
        raise ModelError(f"--grid {text!r}: expected SPANS:DROPPERS:DZ_MM, e.g. 5:1,2,3:-5,-10") from None
    from ..montecarlo import grid_defects

    return grid_defects(model, spans, drops, dzs)


def run(args):
    from ..montecarlo import DzDistribution, run_study, sample_defects

    model, _ = model_and_defects(args)
    writable(args.out, "--out")
    if args.seed < 0 or args.seed >= 2 ** 63:
        raise ModelError(f"--seed {args.seed} is out of range: allowed 0 .. 2^63 - 1")
    if not 1.0 <= args.speed <= 540.0:  # NaN fails too
        raise ModelError(f"--speed {args.speed:g} km/h is out of range: allowed 1 .. 540")
    if args.samples < 1 or args.samples > 10_000_000:
        raise ModelError(f"--samples {args.samples} is out of range: allowed 1 .. 10000000")
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise ModelError(f"--workers {args.workers} is out of range: allowed 1 .. 1024")
    study = {"seed": args.seed, "dz_mm": args.dz_mm, "defects_per_line": args.defects_per_line, "grid": args.grid,
             "irregularity": args.irregularity}
    if args.grid:
        defect_sets = _grid(model, args.grid)
    elif args.irregularity and args.defects_per_line == 0:
        defect_sets = [()] * args.samples
    else:
        defect_sets = sample_defects(model, args.samples, args.seed, DzDistribution.parse(args.dz_mm),
                                     args.defects_per_line)
    if args.irregularity:  # a random line for every sample, with its drawn defects added
        from ..irregularity import combine, parse_random, random_lines

        lines = random_lines(model.catenary, *parse_random(args.irregularity), args.seed, len(defect_sets))
        defect_sets = [combine(line, ds) for line, ds in zip(lines, defect_sets)]
    on_record = None
    recorded = _samples(args.rerun_samples)
    if recorded:
        bad = [n for n in recorded if not 0 <= n < len(defect_sets)]
        if bad:
            raise ModelError(f"--rerun-samples {bad}: out of range: allowed 0 .. {len(defect_sets) - 1}")
        writable(args.rerun_dir, "--rerun-dir", folder=True)
        from ..viz.rerun_log import log_run  # rerun only when recordings are asked for

        def on_record(res, instance, sample):
            log_run(res, instance, Path(args.rerun_dir) / f"sample_{sample:06d}.rrd")

    summary = run_study(model, defect_sets, args.out, speed_m_s=args.speed / 3.6, batch=args.batch,
                        device=engine_device(args.device), precision=args.precision, progress=not args.json,
                        study=study, record_samples=recorded, on_record=on_record, workers=args.workers,
                        ray_address=args.ray)
    if summary["complete"]:
        fails = ", ".join(f"{n} {why}" for why, n in summary["failures"].items())
        state = (f"finished: {summary['ok']} ok, {summary['failed']} failed" + (f" ({fails})" if fails else ""))
    else:
        state = f"unfinished: {summary['batches_run_now']} batch(es) run now; run the same command again to resume"
    emit(args, summary, f"{summary['samples']} samples in {summary['batches']} batches -> {summary['out']} "
                        f"({summary['wall_s']:.1f} s, {summary['samples_per_hour']:.0f} samples/h); {state}")


def register(sub) -> None:
    p = sub.add_parser("montecarlo", help="batched defect Monte Carlo to a Parquet table (resumable)")
    add_model_options(p, defects=False)
    add_train_options(p)
    add_output_options(p)
    p.add_argument("--speed", type=float, default=320.0, help="train speed, km/h")
    p.add_argument("--samples", type=int, default=1000, help="lines with defects drawn at random")
    p.add_argument("--seed", type=int, default=0, help="seed of the draw: the same seed, the same samples")
    p.add_argument("--dz-mm", default="uniform:-10:5",
                   help="defect dz distribution, mm: normal:MEAN:STD | uniform:LO:HI | choice:A,B,...")
    p.add_argument("--defects-per-line", type=int, default=1,
                   help="defective droppers in each line (0 with --irregularity: the random lines alone)")
    p.add_argument("--irregularity", default=None, metavar="random:STD_MM:CORR_M",
                   help="every sample on its own random line: the contact wire off its design height at every "
                        "dropper (standard deviation, mm; exponential correlation length, m), seeded from --seed "
                        "and the sample number")
    p.add_argument("--grid", default=None, metavar="SPANS:DROPPERS:DZ_MM",
                   help="a sweep instead of sampling, e.g. 5:1,2,3,4,5,6,7,8,9:-5,-10")
    p.add_argument("--batch", type=int, default=256, help="instances per launch")
    p.add_argument("--device", default=None, help="cpu | cuda | cuda:N (default: CUDA where present)")
    p.add_argument("--precision", type=int, default=32, choices=(32, 64), help="float width of the engine")
    p.add_argument("--workers", type=int, default=None,
                   help="processes for the TCUD shapes and static starts (default: all cores but one)")
    p.add_argument("--out", default="results.parquet",
                   help="the study's Parquet table; its parts, manifest and lock lie beside it (resumable)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the batches on Ray: alone, a Ray instance on this machine; auto, the cluster this "
                        "node belongs to (after `ray start`); ray://HOST:PORT, a remote one. Every GPU gets an "
                        "engine; --workers: host-preparation slots (CPU study: engines). Needs pip install "
                        "'oclwarp[cluster]'")
    p.add_argument("--rerun-samples", default="", metavar="N,N,...", help="samples to record for the viewer")
    p.add_argument("--rerun-dir", default="recordings", help="where their .rrd files go")
    p.set_defaults(func=run)
