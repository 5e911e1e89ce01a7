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
    emit(args, rep, "\n".join(f"{k}: {v}" for k, v in rep.items()))


def register(sub) -> None:
    p = sub.add_parser("report", help="pictures and summary of a montecarlo table")
    p.add_argument("table", help="a montecarlo table (.parquet)")
    p.add_argument("--png", metavar="DIR", help="write the study's pictures to DIR")
    add_output_options(p)
    p.set_defaults(func=run)
