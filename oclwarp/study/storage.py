"""A study on disk: `OUT.parquet` and its work folder `OUT.parquet.parts/`.

The folder holds the study's manifest (what decides its table, with one fingerprint), the
healthy reference trace and one Parquet part per finished batch, each written atomically; a
lock beside `OUT` lets one process at a time run the study. The final table is the parts in
sample order, written atomically, so a resumed study duplicates nothing.
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import os
import socket
import time
import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputFileError, StudyError
from ..io import atomic_savez, atomic_write_bytes, atomic_write_text
from ..model import Model, model_to_toml
from ..results import defect_key

log = logging.getLogger("oclwarp.study")


def study_manifest(model: Model, defect_sets, **options) -> dict:
    """What decides a study's table: the model's content (its TOML without the name), every
    option, the defect sets (the seed's draw) and the package version, with one fingerprint."""
    from .. import __version__

    body = {"model_sha256": hashlib.sha256(model_to_toml(dataclasses.replace(model, name="")).encode()).hexdigest(),
            "model_name": model.name, "samples": len(defect_sets),
            "defects_sha256": hashlib.sha256(repr([defect_key(d) for d in defect_sets]).encode()).hexdigest(),
            "oclwarp_version": __version__,
            **{k: v for k, v in options.items() if k != "study"}, **options.get("study", {})}
    decides = {k: v for k, v in body.items() if k != "model_name"}
    body["fingerprint"] = hashlib.sha256(json.dumps(decides, sort_keys=True, default=str).encode()).hexdigest()
    return body


class StudyFiles:
    """The paths of a study at `out` and what is written there."""

    def __init__(self, out):
        self.out = Path(out)
        self.parts = self.out.with_name(self.out.name + ".parts")
        self.manifest = self.parts / "manifest.json"
        self.reference = self.parts / "reference.npz"

    def part(self, k: int) -> Path:
        return self.parts / f"batch_{k:05d}.parquet"

    def check_manifest(self, manifest: dict) -> None:
        """A resume must be the same study: refuse one that differs, naming what differs."""
        if not self.manifest.exists():
            if self.out.exists():
                raise StudyError(f"out {self.out}: a file is there that no study of this kind left; remove it or "
                                 f"use another out", field="out")
            if self.parts.is_dir() and any(self.parts.glob("batch_*.parquet")):
                raise StudyError(f"out {self.out}: {self.parts} holds parts but no manifest, so which study they "
                                 f"belong to is unknown; remove {self.parts} or use another out", field="out")
            return
        try:
            old = json.loads(self.manifest.read_text())
        except (OSError, ValueError) as exc:
            raise StudyError(f"{self.manifest}: unreadable study manifest ({exc}); remove {self.parts} to start "
                             f"afresh") from None
        if old.get("fingerprint") == manifest["fingerprint"]:
            return
        keys = sorted(k for k in set(old) | set(manifest)
                      if k not in ("fingerprint", "model_name") and old.get(k) != manifest.get(k))
        what = ", ".join(f"{k}: {old.get(k)!r} there, {manifest.get(k)!r} now" for k in keys)
        state = "a finished" if self.out.exists() else "an unfinished"
        raise StudyError(f"out {self.out}: {state} study with other inputs is there ({what}); "
                         f"use another out, or remove {self.out} and {self.parts}", field="out")

    def begin(self, manifest: dict) -> None:
        self.parts.mkdir(parents=True, exist_ok=True)
        if not self.manifest.exists():
            atomic_write_text(self.manifest, json.dumps(manifest, indent=1))

    def done(self, batch_idx) -> set:
        """The batches whose part is there and sound; a part that is not (truncated, corrupt, of
        other samples) is set aside as *.bad, never deleted, and its batch runs again."""
        done = set()
        for k, idx in batch_idx.items():
            path = self.part(k)
            if not path.exists():
                continue
            why = _part_fault(path, idx)
            if why is None:
                done.add(k)
            else:
                log.warning("%s: %s; set aside as %s, its batch runs again", path, why, set_aside(path).name)
        return done

    def read_reference(self):
        """The healthy reference trace (x_m, contact_force_N), or None where none is stored; one
        that cannot be read is set aside as *.bad and None returned (it is run again)."""
        if not self.reference.exists():
            return None
        try:
            with np.load(self.reference, allow_pickle=False) as z:
                x, f = z["x_m"], z["contact_force_N"]
            if x.ndim != 1 or x.shape != f.shape or x.size < 2 or not (np.all(np.isfinite(x)) and np.all(np.isfinite(f))):
                raise ValueError("not a trace of finite x_m and contact_force_N")
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            log.warning("%s: unreadable healthy reference (%s); set aside as %s, run again", self.reference, exc,
                        set_aside(self.reference).name)
            return None
        return x, f

    def write_reference(self, reference) -> None:
        atomic_savez(self.reference, x_m=reference[0], contact_force_N=reference[1])

    def write_part(self, k: int, table) -> None:
        write_parquet(table, self.part(k))

    def write_table(self, n_batches: int) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        write_parquet(pa.concat_tables([pq.read_table(self.part(k)) for k in range(n_batches)]), self.out)


def _part_fault(path: Path, idx) -> str | None:
    """Why a batch's part is not its rows (None where it is)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        t = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        return f"not a readable Parquet part ({exc})"
    if "sample" not in t.column_names or "status" not in t.column_names:
        return "not a part of an oclwarp study (no sample or status column)"
    if t.column("sample").to_pylist() != list(idx):
        return f"holds other samples than its batch's ({len(idx)} from {idx[0]})"
    return None


def set_aside(path: Path) -> Path:
    """Rename path to path.bad (path.bad1, ... where taken) and return the new name."""
    bad, n = path.with_name(path.name + ".bad"), 0
    while bad.exists():
        n += 1
        bad = path.with_name(f"{path.name}.bad{n}")
    path.rename(bad)
    return bad


def write_parquet(table, path: Path) -> None:
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(table, buf)
    atomic_write_bytes(path, buf.getvalue())


class StudyLock:
    """One process at a time on a study's out: an OS file lock (filelock: fcntl/msvcrt,
    released by the OS when the holder dies, even by SIGKILL) beside it, and who holds it."""

    def __init__(self, out: Path):
        from filelock import FileLock

        out = Path(out)
        self.path = out.with_name(out.name + ".lock")
        self.owner = out.with_name(out.name + ".lock.owner")
        self.lock = FileLock(str(self.path))

    def __enter__(self):
        from filelock import Timeout

        try:
            self.lock.acquire(timeout=0)
        except Timeout:
            try:
                who = self.owner.read_text().strip()
            except OSError:
                who = "another process"
            raise StudyError(f"{self.path.with_suffix('')}: {who} is running this study; wait for it to end "
                             f"or use another out", field="out") from None
        atomic_write_text(self.owner, f"process {os.getpid()} on {socket.gethostname()} "
                                      f"(since {time.strftime('%Y-%m-%d %H:%M:%S')})")
        return self

    def __exit__(self, *exc):
        try:
            self.owner.unlink()
        except OSError:
            pass
        self.lock.release()
        return False


def read_table(path) -> dict:
    """A study's Parquet table as columns, or an InputFileError that names the file and the fault."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not Path(path).is_file():
        raise InputFileError(f"{path}: no such file")
    try:
        t = pq.read_table(path).to_pydict()
    except (pa.ArrowException, OSError) as exc:
        raise InputFileError(f"{path}: not a readable Parquet table ({exc})") from None
    missing = [k for k in ("status", "detector_hit", "local_peak_N") if k not in t]
    if missing:
        raise InputFileError(f"{path}: not an oclwarp montecarlo table (no column {', '.join(missing)})")
    return t
