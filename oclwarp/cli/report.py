"""`oclwarp report`: summary and pictures of a Monte Carlo table."""
from __future__ import annotations

from .common import add_output_options, emit, writable


def run(args):
    from ..study import report_summary

    writable(args.png, "--png", folder=True)
    rep = report_summary(args.table)
    if args.png:
        from ..viz.montecarlo import report_pngs  # matplotlib only when pictures are asked for

        rep["pictures"] = [str(p) for p in report_pngs(args.table, args.png)]
    emit(args, rep, report_text(rep))


def report_text(rep: dict) -> str:
    """The summary as lines a person reads."""
    fails = ", ".join(f"{n} {why}" for why, n in sorted(rep["failures"].items()))
    lines = [f"{rep['ok'] + rep['failed']} samples: {rep['ok']} ok, {rep['failed']} failed" + (f" ({fails})" if fails else "")]
    if rep["detector_hit_rate"] is not None:
        lines.append(f"detector hit rate: {100 * rep['detector_hit_rate']:.1f} % of the samples ok")
    if rep["local_peak_N_range"]:
        lo, hi = rep["local_peak_N_range"]
        lines.append(f"local peak at the defects: {lo:.1f} .. {hi:.1f} N")
    lines += [f"picture: {p}" for p in rep.get("pictures", [])]
    return "\n".join(lines)


def register(sub) -> None:
    p = sub.add_parser("report", help="pictures and summary of a montecarlo table")
    p.add_argument("table", help="a montecarlo table (.parquet)")
    p.add_argument("--png", metavar="DIR", help="write the study's pictures to DIR")
    add_output_options(p)
    p.set_defaults(func=run)
