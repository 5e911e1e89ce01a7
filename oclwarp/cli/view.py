"""`oclwarp view`: a rerun recording, or a run's traces, in the rerun viewer."""
from __future__ import annotations

from .common import add_output_options


def run(args):
    from ..viz.rerun_log import view

    view(args.file, serve=args.serve, bind=args.bind)


def register(sub) -> None:
    p = sub.add_parser("view", help="open a rerun recording (.rrd) or a run (.npz) in the rerun viewer")
    p.add_argument("file", help="FILE.rrd, or run.npz (its force traces)")
    p.add_argument("--serve", action="store_true", help="serve to a web browser instead of a native window")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                   help="address the viewer's servers listen on; another than this machine's exposes the "
                        "recording to the network (a warning says so)")
    add_output_options(p)
    p.set_defaults(func=run)
