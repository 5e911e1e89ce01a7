"""Options and output shared by the subcommands."""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from ..errors import OptionError, check_speed
from ..model import Defect, load_model


# the core's field names and the options that set them: an error about a field gets its flag
FLAGS = {"model": "--model", "spans": "--spans", "defect": "--defect", "irregularity": "--irregularity",
         "seed": "--seed", "pantographs": "--pantographs", "spacing_m": "--spacing", "speed_m_s": "--speed",
         "set_force_N": "--set-force", "dt_s": "--dt", "rate_hz": "--rate", "section_m": "--section",
         "shape": "--shape", "span": "--span", "force_N": "--force", "precision": "--precision",
         "dz_distribution": "--dz-mm", "defects_per_line": "--defects-per-line", "grid": "--grid",
         "batch": "--batch", "workers": "--workers", "ray_address": "--ray", "ray_keep": "--ray-keep",
         "record_samples": "--rerun-samples",
         "out": "--out", "device": "--device", "max_defects": "--max-defects", "reference": "--reference"}


def flagged(exc) -> str:
    """An error's line in the command line's words: the option that sets its field in place of
    the field's name where the line starts with it, else after the line."""
    field, text = getattr(exc, "field", None), str(exc)
    flag = FLAGS.get(field)
    if not flag or flag in text:
        return text
    for name in (field, flag.lstrip("-").replace("-", "_")):  # speed_m_s, or speed for --speed
        if text.startswith(name + " "):
            return flag + text[len(name):]
    return f"{text} ({flag})"


def speed_kmh(value: float) -> float:
    """--speed (km/h) as m/s, in the core's range (`errors.check_speed`)."""
    return check_speed(value / 3.6)


def add_model_options(p: argparse.ArgumentParser, defects: bool = True, default: str = "en50318") -> None:
    """--model and --spans (and, with defects, --defect, --irregularity and --seed)."""
    p.add_argument("--model", default=default, help="preset (en50318, seed18) or a .toml description")
    p.add_argument("--spans", type=int, default=None, help="override the number of spans")
    if defects:
        p.add_argument("--defect", action="append", default=[], metavar="SPAN:DROPPER:DZ_MM",
                       help="local dropper defect, repeatable; dz in mm, negative = lower (more sag)")
        p.add_argument("--irregularity", default=None, metavar="FILE.csv|random:STD_MM:CORR_M",
                       help="the contact wire off its design height at every dropper: measured (CSV of x_m,dz_mm, "
                            "interpolated at the droppers) or a seeded random line (standard deviation, mm; "
                            "exponential correlation length, m); a --defect adds to it at its dropper")
        p.add_argument("--seed", type=int, default=None, help="seed of a random --irregularity (default 0)")


def add_element_option(p: argparse.ArgumentParser, default: float | None = None) -> None:
    """--element-m: the model on another mesh (`Model.with_element_length`); scripts' option."""
    p.add_argument("--element-m", type=float, default=default,
                   help="element length, m (default: the model's)" if default is None else "element length, m")


def model_of(args):
    """The model of --model and --spans, on the mesh of --element-m where given."""
    model = load_model(args.model, getattr(args, "spans", None))
    element_m = getattr(args, "element_m", None)
    return model if element_m is None else model.with_element_length(element_m)


def add_device_option(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--device", default=default, help="cpu | cuda | cuda:N (default: CUDA where present)"
                   if default is None else "cpu | cuda | cuda:N")


def add_precision_option(p: argparse.ArgumentParser, default: int | None = 64, help: str | None = None) -> None:
    p.add_argument("--precision", type=int, default=default, choices=(32, 64), help=help or "float width of the engine")


def add_workers_option(p: argparse.ArgumentParser, default: int | None = None, help: str | None = None) -> None:
    p.add_argument("--workers", type=int, default=default,
                   help=help or "processes for the TCUD shapes and static starts (default: every core this process may use)")


def add_speed_option(p: argparse.ArgumentParser, default: float | None = 320.0, required: bool = False) -> None:
    p.add_argument("--speed", type=float, default=default, required=required, help="train speed, km/h")


def add_train_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pantographs", type=int, default=None, metavar="N",
                   help="pantographs on the train, 1 .. 4, alike (default: the model's, 1 unless its file lists "
                        "[[trailing_pantographs]])")
    p.add_argument("--spacing", type=float, default=None, metavar="M",
                   help="distance between neighbouring pantographs, m (with --pantographs; default 200)")


def pantograph_label(q: int, distance_m: float) -> str:
    """How the text output names pantograph q (0-based) of a train."""
    return f"pantograph {q + 1} ({'leading' if q == 0 else f'{distance_m:g} m behind'})"


def add_output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print only JSON on stdout")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")


def model_and_defects(args):
    """The model and the line's defects: the --defect ones, added to an --irregularity's."""
    model = load_model(args.model, args.spans)
    if getattr(args, "pantographs", None) is not None:
        model = model.with_train(args.pantographs, 200.0 if args.spacing is None else args.spacing)
    elif getattr(args, "spacing", None) is not None:
        warn("--spacing is not used without --pantographs (the model's train runs)")
    defects = [Defect.parse(d) for d in getattr(args, "defect", [])]
    Defect.check_all(defects, model.catenary)
    for d in defects:
        if d.dz_m == 0.0:
            warn(f"--defect {d.span}:{d.dropper}:0 is no defect (dz 0 mm): that dropper keeps its design height")
    if getattr(args, "seed", None) is not None and not getattr(args, "irregularity", None) and hasattr(args, "defect"):
        warn("--seed is not used without a random --irregularity")
    if getattr(args, "irregularity", None) and hasattr(args, "defect"):
        from ..irregularity import combine, parse

        seed = 0 if args.seed is None else args.seed
        if not 0 <= seed < 2 ** 63:
            raise OptionError(f"--seed {seed} is out of range: allowed 0 .. 2^63 - 1")
        defects = list(combine(parse(args.irregularity, model.catenary, seed), defects))
        Defect.check_all(defects, model.catenary)
    return model, defects


def warn(text: str) -> None:
    """A harmless inconsistency of the options: one line on stderr, and the command goes on."""
    print(f"oclwarp: warning: {text}", file=sys.stderr)


def emit(args, payload: dict, text: str) -> None:
    """The command's result on stdout: the whole JSON document (serialised first, so a value
    it cannot hold is an error before anything is written) or the line of text."""
    out = getattr(args, "stdout", sys.stdout)
    if args.json:
        try:
            doc = json.dumps(payload, indent=2, allow_nan=False)
        except ValueError as exc:
            raise OptionError(f"the result holds a value JSON cannot carry ({exc}); see the text output") from None
        out.write(doc + "\n")
    else:
        print(text, file=out)


def writable(path: str | None, option: str, folder: bool = False) -> Path | None:
    """Check before any work that `path` (a file, or with folder=True a folder) can be written:
    its parent is a folder, it is not a folder where a file is meant (or a file where a folder
    is), and a file can be created beside it. Returns the path; None stays None."""
    if path is None:
        return None
    p = Path(path)
    parent = p if folder and p.is_dir() else p.parent
    if p.exists() and p.is_dir() != folder:
        raise OptionError(f"{option} {path}: is {'a file' if folder else 'a folder'}; give {'a folder' if folder else 'a file name'}")
    probe = parent
    while not probe.exists():  # a folder that the command would create: its first existing ancestor
        probe = probe.parent
    if not probe.is_dir():
        raise OptionError(f"{option} {path}: {probe} is not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".oclwarp-probe-"):
            pass
    except OSError as exc:
        raise OptionError(f"{option} {path}: cannot write there ({exc.strerror})") from None
    return p


def _init_warp_quietly() -> None:
    """wp.init() without its native "could not load the CUDA driver" line on a machine without
    a GPU: this program says so itself where CUDA is asked for (engine_device)."""
    import os

    import warp as wp

    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # not a real stream (a test's capture)
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            wp.init()
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def engine_device(name: str | None) -> str | None:
    """The --device option as a Warp device name (None: the engine's default), with Warp's
    module-load lines kept out of the logs: this program owns Warp's configuration."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    _init_warp_quietly()
    if name is None:
        return None
    if name == "cpu":
        return name
    ordinal = name[5:] if name.startswith("cuda:") else ("0" if name == "cuda" else None)
    if ordinal is None or not ordinal.isdigit():
        raise OptionError(f"--device {name!r} is out of range: allowed cpu, cuda, cuda:N")
    wp.init()
    count = wp.get_cuda_device_count()
    if int(ordinal) >= count:
        raise OptionError(f"--device {name}: " + (f"allowed cuda:0 .. cuda:{count - 1} here" if count
                                                 else "no CUDA device is present here; use --device cpu"))
    return f"cuda:{int(ordinal)}"
