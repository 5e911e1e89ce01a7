"""`oclwarp montecarlo`: a batched defect study to a Parquet table (resumable)."""
from __future__ import annotations

from pathlib import Path

from ..errors import OptionError
from .common import (add_device_option, add_model_options, add_output_options, add_precision_option, add_speed_option,
                     add_train_options, add_workers_option, emit, engine_device, model_and_defects, speed_kmh, writable)


def _samples(text):
    if not text:
        return ()
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise OptionError(f"--rerun-samples {text!r}: expected sample numbers like 0,5,17") from None


def _grid(model, text):
    try:
        spans, drops, dzs = text.split(":")
        spans, drops = [int(s) for s in spans.split(",")], [int(d) for d in drops.split(",")]
        dzs = [float(z) for z in dzs.split(",")]
    except ValueError:
        raise OptionError(f"--grid {text!r}: expected SPANS:DROPPERS:DZ_MM, e.g. 5:1,2,3:-5,-10") from None
    for what, values in (("span", spans), ("dropper", drops), ("dz", dzs)):
        twice = sorted({v for v in values if values.count(v) > 1})
        if twice:
            raise OptionError(f"--grid {text!r}: {what} {', '.join(f'{v:g}' for v in twice)} given twice: each "
                              f"line of the sweep once")
    from ..study import grid_defects

    return grid_defects(model, spans, drops, dzs)


def _release(args) -> None:
    from ..study.run import release_kept_actors

    if args.ray is None:
        raise OptionError("--ray-release needs --ray auto or --ray HOST:PORT: the running cluster whose kept "
                          "actors to end")
    names = release_kept_actors(args.ray)
    emit(args, {"released": names}, f"ended {len(names)} kept actor(s) on {args.ray}")


def _settings(args, speed_m_s: float, **kw):
    """The study's settings from the command line (a warm-up's too: the same spec, so that the
    studies after it find the actors' contexts built); speed_m_s: --speed checked (`speed_kmh`)."""
    from ..study import StudySettings

    return StudySettings(speed_m_s=speed_m_s, batch=args.batch, device=engine_device(args.device),
                         precision=args.precision, workers=args.workers, ray_address=args.ray, **kw)


def _warm_up(args) -> None:
    from ..study import warm_up_kept_actors

    if args.ray is None:
        raise OptionError("--ray-warm-up needs --ray auto or --ray HOST:PORT: the running cluster whose actors to "
                          "bring up")
    model, _ = model_and_defects(args)
    s = warm_up_kept_actors(model, _settings(args, speed_kmh(args.speed), ray_keep=True, progress=False))
    emit(args, s, f"{s['ray_engines']} engine(s) on {s['ray_engine_kind']} and {s['ray_host_actors']} host actor(s) "
                  f"up on {args.ray} in {s['ray_warm_up_s']:.1f} s ({'kept already' if s['ray_actors_kept'] else 'made'})"
                  f"; studies with --ray-keep take them up")


def run(args):
    from ..study import DzDistribution, run_study, sample_defects

    if args.ray_release and args.ray_warm_up:
        raise OptionError("--ray-release and --ray-warm-up: one at a time (the one ends the kept actors, the other "
                          "makes them)")
    if args.ray_release:
        return _release(args)
    if args.ray_warm_up:
        return _warm_up(args)

    args.interrupt_hint = (f"; the study keeps the batches it finished: run the same command again to resume "
                           f"{args.out}")
    model, _ = model_and_defects(args)
    if not args.out.endswith(".parquet"):
        raise OptionError(f"--out {args.out}: a study's table is Parquet: give a name ending in .parquet")
    writable(args.out, "--out")
    if args.seed < 0 or args.seed >= 2 ** 63:
        raise OptionError(f"--seed {args.seed} is out of range: allowed 0 .. 2^63 - 1")
    speed = speed_kmh(args.speed)
    if args.samples < 1 or args.samples > 10_000_000:
        raise OptionError(f"--samples {args.samples} is out of range: allowed 1 .. 10000000")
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
            raise OptionError(f"--rerun-samples {bad}: out of range: allowed 0 .. {len(defect_sets) - 1}")
        writable(args.rerun_dir, "--rerun-dir", folder=True)
        from ..viz.rerun_log import log_run  # rerun only when recordings are asked for

        def on_record(res, instance, sample):
            log_run(res, instance, Path(args.rerun_dir) / f"sample_{sample:06d}.rrd")

    settings = _settings(args, speed, ray_keep=args.ray_keep, record_samples=recorded, draw=study, progress=not args.json)
    summary = run_study(model, defect_sets, args.out, settings, on_record=on_record)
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
    add_speed_option(p, 320.0)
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
    add_device_option(p)
    add_precision_option(p, 32)
    add_workers_option(p, help="processes for the TCUD shapes and static starts (default: every core this process may use but one)")
    p.add_argument("--out", default="results.parquet",
                   help="the study's Parquet table; its parts, manifest and lock lie beside it (resumable)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the batches on Ray: alone, a Ray instance on this machine; auto, the cluster this "
                        "node belongs to (after `ray start`); ray://HOST:PORT, a remote one. Every GPU gets an "
                        "engine; --workers: host-preparation slots (CPU study: engines). Needs pip install "
                        "'oclwarp[cluster]'")
    p.add_argument("--ray-keep", action="store_true",
                   help="on a running cluster (--ray auto or HOST:PORT): the engines and host actors stay after "
                        "this command, and the next command's study takes them up with their devices and kernels "
                        "(no start-up); they hold their GPUs until --ray-release or `ray stop`")
    p.add_argument("--ray-warm-up", action="store_true",
                   help="make the kept actors on the cluster at --ray and bring them up for this model, speed, "
                        "device and precision (processes, devices, kernels, the healthy line), and run no study: "
                        "the next studies with --ray-keep there, the first included, pay none of their start-up")
    p.add_argument("--ray-release", action="store_true",
                   help="end the actors that --ray-keep left on the cluster at --ray, and run no study")
    p.add_argument("--rerun-samples", default="", metavar="N,N,...", help="samples to record for the viewer")
    p.add_argument("--rerun-dir", default="recordings", help="where their .rrd files go")
    p.set_defaults(func=run)
