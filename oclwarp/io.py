"""Files: atomic writes (nothing half-written is left on disk) and checked reads."""
from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from .errors import InputFileError


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_path(path: Path):
    """A temporary sibling of `path` (same folder, so os.replace is atomic), with the usual mode."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    os.fchmod(fd, _umask_mode())  # mkstemp makes 0600; a result file should read like any other
    return fd, tmp


def _atomic(path: Path, write) -> None:
    """write(file) into a temporary sibling, then moved over path; on any failure the sibling
    goes, and an OSError (a full disk, no permission) names path, not the sibling."""
    try:
        fd, tmp = atomic_path(path)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise


def atomic_write_text(path: Path, text: str) -> None:
    _atomic(path, lambda fh: fh.write(text.encode()))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    _atomic(path, lambda fh: fh.write(data))


def atomic_savez(path: Path, **arrays) -> None:
    _atomic(path, lambda fh: np.savez_compressed(fh, **arrays))


def read_npz(path: str) -> dict:
    """Every array of an .npz, or an InputFileError that names the file and what is wrong with it."""
    p = Path(path)
    if not p.is_file():
        raise InputFileError(f"{path}: no such file")
    try:
        z = np.load(p, allow_pickle=False)
        if isinstance(z, np.lib.npyio.NpzFile):
            with z:
                return {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise InputFileError(f"{path}: not a readable .npz of numeric arrays ({type(exc).__name__}: {exc})") from None
    raise InputFileError(f"{path}: a single array (.npy), not an .npz of named arrays")
