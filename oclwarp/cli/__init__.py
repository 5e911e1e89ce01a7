"""oclwarp command line. SI inside; mm and km/h only here, named in the option or key.

One module per subcommand, each with `register(subparsers)`; the shared options and output
helpers are in `common`. The command line composes the core (model, TCUD, engine, analysis)
with the pictures (`oclwarp.viz`); the core never imports the pictures.
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import sys

from ..errors import OclwarpError
from . import analyse, common, elasticity, identify, montecarlo, report, shape, simulate, view

COMMANDS = (shape, elasticity, simulate, analyse, identify, montecarlo, report, view)


class _Defaults(argparse.ArgumentDefaultsHelpFormatter):
    """Every default in the help, once: not where the help text already says its default, nor
    for an option without one (None) or a flag."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default in (None, False, [], ""):
            return text
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """argparse with every default in the help, no abbreviated options (an abbreviation that
    argparse would widen to another option is an error) and its errors on one line (exit 2),
    like the program's own."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Defaults)
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message):
        command = self.prog.partition(" ")[2]  # the subcommand, "" for the program itself
        where = f"{command}: " if command else ""
        self.exit(2, f"oclwarp: error: {where}{message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    ap = _Parser(prog="oclwarp", description=__doc__.splitlines()[0])
    ap.add_argument("--version", action="version", version=f"oclwarp {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for command in COMMANDS:
        command.register(sub)
    return ap


def main(argv=None) -> int:
    """Exit 0 on success; 2 with one line on stderr for input the program cannot take (a bad
    value, an unreadable or unwritable file), and for anything else that stops it (its
    traceback with -v)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(name)s: %(message)s", force=True)
    args.stdout = sys.stdout
    try:
        # libraries (Warp's start-up banner) print to stdout: keep it for our report alone
        with contextlib.redirect_stdout(sys.stderr):
            args.func(args)
    except OclwarpError as exc:
        print(f"oclwarp: error: {common.flagged(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader closed the pipe (`oclwarp shape | head -1`): not an error
        _quiet_stdout()
        return 0
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"oclwarp: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("oclwarp: error: interrupted" + getattr(args, "interrupt_hint", ""), file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the promise is one line, never a traceback
        logging.getLogger("oclwarp").info("traceback", exc_info=True)
        print(f"oclwarp: error: {type(exc).__name__}: {exc} (run with -v for the traceback)", file=sys.stderr)
        return 2
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _quiet_stdout()
    return 0


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush of a closed pipe says nothing."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
