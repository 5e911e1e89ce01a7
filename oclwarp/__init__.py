"""oclwarp: batched pantograph-overhead contact line dynamics with local dropper defects.

The layout keeps the Warp kernels and the pictures beside this package, in `kernels/` and
`viz/`; they are installed as `oclwarp.kernels` and `oclwarp.viz` (pyproject's package-dir).
From a bare checkout (no install, e.g. PYTHONPATH pointing at it) the same names resolve
through this package's search path, which then includes the checkout's root.
"""
from pathlib import Path as _Path

__version__ = "0.1.0"  # as pyproject.toml's; a study's manifest records it

_root = _Path(__file__).resolve().parent.parent
if (_root / "kernels" / "__init__.py").is_file() and str(_root) not in __path__:
    __path__.append(str(_root))
