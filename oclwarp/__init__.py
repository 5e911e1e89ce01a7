"""oclwarp: batched pantograph-overhead contact line dynamics with local dropper defects.

The layout keeps the Warp kernels and the pictures beside this package, in `kernels/` and
`viz/`; they are installed as `oclwarp.kernels` and `oclwarp.viz` (pyproject's package-dir).
From a bare checkout (no install, e.g. PYTHONPATH pointing at it) the same names resolve
through this package's search path, which then includes the checkout's root.
"""
import functools as _functools
import hashlib as _hashlib
import time as _time
from pathlib import Path as _Path

# the wall clock when this process began importing oclwarp: a new Ray engine's start-up is split
# at it (`study.cluster.Engine.start_up`: its process and Ray's worker before, oclwarp's imports after)
import_started_at = _time.time()

__version__ = "0.1.0"  # as pyproject.toml's; a study's manifest records it

_root = _Path(__file__).resolve().parent.parent
if (_root / "kernels" / "__init__.py").is_file() and str(_root) not in __path__:
    __path__.append(str(_root))


@_functools.lru_cache(maxsize=None)
def code_digest() -> str:
    """A digest of this installation's oclwarp source (the package and its kernels): what Ray's
    kept actors are named by (another version's are not taken up) and what a machine's measured
    layouts are recorded under (`layouts.choose_layout`: another version measures again)."""
    from . import kernels

    h = _hashlib.sha1(__version__.encode())
    for root in sorted({_Path(__file__).resolve().parent, _Path(kernels.__file__).resolve().parent}):
        for f in sorted(root.rglob("*.py")):
            h.update(f.read_bytes())
    return h.hexdigest()[:12]
