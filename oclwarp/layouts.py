"""Which kernel layout runs a batch: the candidates here, the default, and the fastest measured.

The engine's solver takes a resolved `engine.Layout` as it is; this module holds the policy:
- `candidate_layouts`: what is worth measuring for this batch on this device (the CPU: the
  fused kernel with one thread a block; CUDA: the three-launch step, the fused kernel in each
  cluster size whose clusters the SMs take in at most `MAX_FUSED_TURNS` turns, the resident kernel
  where an instance fits shared memory, the window kernel where each instance of one pantograph
  may have 16 SMs or more);
- `default_layout`: the layout without a measurement;
- `resolve_layout`: the layout of the options a user gave (any of kernel, block_dim, parts);
- `choose_layout`: every candidate timed on the batch itself, the fastest kept for the process
  per device, mesh size, `batch_class` and precision, and for the machine (`MeasuredLayouts`):
  every later process here runs the layout the first measured. The layouts' float32 results
  differ in their rounding, and timings that rank two close candidates one way in one process
  and the other way in the next would else give the same study two tables.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import time
from pathlib import Path

import numpy as np
import warp as wp

from . import code_digest, engine
from .engine import KERNELS, BatchModel, BatchState, ExplicitSolver, Layout, cpu_threads, max_parts, resident_fits
from .errors import OptionError
from .io import atomic_write_text
from .kernels import fused
from .mesh import Mesh

log = logging.getLogger("oclwarp.layouts")

STRIDED_BLOCK_DIM = 256  # threads per instance when an instance gets one block (many instances)
CLUSTER_PARTS = (16, 8, 4, 2)  # blocks per instance the fused kernel's clusters may have
RESIDENT_BLOCK_DIMS = (256, 512, 1024)  # threads per instance of the resident kernel to measure on CUDA
# the fused kernel's clusters a batch may take in turns: an instance in 16 SMs runs about 7 times
# as fast as in one (an H100 at the default mesh: 13.6 against 1.9 times real time), so a batch
# too large for every cluster at once may still finish sooner in a few turns than in one SM each
MAX_FUSED_TURNS = 6
WINDOW_MAX_BLOCKS = 128  # blocks an instance of the window kernel takes at most


def fused_layouts(mesh: Mesh, B: int, device, turns: int = MAX_FUSED_TURNS) -> list[Layout]:
    """The fused kernel in thread-block clusters (sm_90 and later) with a thread for every
    element and node, each cluster size whose B clusters the SMs take in at most `turns` turns
    (1: every instance at once); most parts first."""
    device = wp.get_device(device)
    if max_parts(device) == 1:
        return []
    n = fused.owned_threads(mesh.n_cables, mesh.n_droppers, mesh.n_nodes)
    out = []
    for parts in CLUSTER_PARTS:
        block = fused.WARP * math.ceil(n / (fused.WARP * parts))  # whole warps
        if math.ceil(B * parts / device.sm_count) <= turns and block <= 1024:
            out.append(Layout("fused", block, parts))
    return out


def window_layouts(mesh: Mesh, B: int, precision: int, device, pantographs: int = 1) -> list[Layout]:
    """The window kernel (one pantograph) where at least 16 blocks an instance are resident at
    once (`engine.WindowKernel`): the most SMs a power of two that the batch's instances each
    may have, at most WINDOW_MAX_BLOCKS (an H100 at the default mesh: 64, 96 and 128 blocks
    20.3, 20.5 and 20.5-20.7 times real time, docs/performance.md)."""
    device = wp.get_device(device)
    if not device.is_cuda or pantographs != 1 or device.sm_count // B < 16:
        return []
    parts = min(WINDOW_MAX_BLOCKS, 1 << ((device.sm_count // B).bit_length() - 1))
    block = window_block(mesh, parts)
    if block > 1024 or engine.window_shared_bytes(block, precision) > device.max_shared_memory_per_block:
        return []  # a stretch too long for a block (a fine mesh): no window candidate
    return [Layout("window", block, parts)]


def window_block(mesh: Mesh, parts: int) -> int:
    """The window kernel's block for `parts` blocks an instance (`engine.window_shares`)."""
    return engine.window_shares(mesh, parts, engine.WINDOW_STEPS)["block_dim"]


def candidate_layouts(mesh: Mesh, B: int, precision: int, device, turns: int = MAX_FUSED_TURNS,
                      pantographs: int = 1) -> list[Layout]:
    """The kernels and layouts worth measuring for this batch here (see the module); turns: as
    `fused_layouts`'s; pantographs: an instance's (the window kernel runs one)."""
    device = wp.get_device(device)
    if not device.is_cuda:
        return [Layout("fused", 1, 1)]
    return ([Layout("steps")] + fused_layouts(mesh, B, device, turns)
            + [Layout("resident", b, 1) for b in RESIDENT_BLOCK_DIMS if resident_fits(mesh, precision, device, b)]
            + window_layouts(mesh, B, precision, device, pantographs))


def default_layout(mesh: Mesh, B: int, precision: int, device) -> Layout:
    """The layout without a measurement: the fused kernel in clusters of 8 while the SMs take
    every cluster at once (a single run), else the resident kernel where an instance fits shared
    memory, else the three-launch step; the fused kernel on the CPU."""
    cands = candidate_layouts(mesh, B, precision, device, turns=1)
    for kernel, parts in (("fused", 8), ("fused", None), ("resident", None), ("steps", None)):
        for c in cands:
            if c.kernel == kernel and parts in (None, c.parts):
                return c
    return cands[0]


def resolve_layout(mesh: Mesh, B: int, precision: int, device, kernel=None, block_dim=None, parts=None,
                   threads=None) -> Layout:
    """The layout of the options given: none, the default; block_dim or parts alone, the fused
    kernel; a kernel alone, its usual block (the fused kernel's first cluster size on CUDA, one
    thread on the CPU; the resident kernel's smallest block; the window kernel's block for its parts,
    by default its candidate's (`window_layouts`), else the device's cluster size). On the CPU the fused kernel of one
    thread a block runs on `threads` host threads (None: every core, `engine.cpu_threads`)."""
    device = wp.get_device(device)
    if threads is not None and not 1 <= threads <= 1024:
        raise OptionError(f"threads {threads} is out of range: allowed 1 .. 1024", field="threads")
    layout = _resolve(mesh, B, precision, device, kernel, block_dim, parts)
    if not device.is_cuda and layout.kernel == "fused" and (layout.block_dim, layout.parts) == (1, 1):
        layout = dataclasses.replace(layout, threads=cpu_threads(threads))
    return layout


def _resolve(mesh: Mesh, B: int, precision: int, device, kernel, block_dim, parts) -> Layout:
    if kernel is not None and kernel not in KERNELS:
        raise OptionError(f"kernel {kernel!r} is out of range: allowed {', '.join(KERNELS)}", field="kernel")
    if kernel is None and block_dim is None and parts is None:
        return default_layout(mesh, B, precision, device)
    kernel = kernel or "fused"
    if kernel == "steps":
        return Layout("steps")
    if kernel == "resident":
        return Layout("resident", block_dim or (RESIDENT_BLOCK_DIMS[0] if device.is_cuda else 1), 1)
    if kernel == "window":  # its block: the fewest warps that hold the largest stretch (`window_shares`)
        fit = window_layouts(mesh, B, precision, device)
        parts = parts or (fit[0].parts if fit else max_parts(device))
        return Layout("window", block_dim or window_block(mesh, parts), parts)
    first = (fused_layouts(mesh, B, device, turns=1) or [Layout("fused", STRIDED_BLOCK_DIM, 1)])[0] if device.is_cuda \
        else Layout("fused", 1, 1)
    return Layout("fused", block_dim or first.block_dim, parts or (first.parts if block_dim is None else 1))


_MEASURED = {}  # (device, mesh size, batch class, precision) -> the layout `choose_layout` found fastest


def batch_class(B: int) -> int:
    """The batch sizes that share a measured layout: B rounded up to a power of two (a study's
    batches differ by their infeasible samples, 208 and 213 of 250, and would each measure again)."""
    return 1 << (int(B) - 1).bit_length()


def time_layout(bm: BatchModel, state: BatchState, dt: float, n_sub: int, layout: Layout, newton_iters=None,
                samples: int = 3) -> float:
    """Seconds of `samples` output samples of this batch in this layout, from a copy of its
    start (compiled first; the first sample is not timed)."""
    device = wp.get_device(bm.device)
    solver = ExplicitSolver(bm, layout, newton_iters)
    trial = bm.initial_state(state.u.numpy(), state.y.numpy())
    run = solver.sample_runner(trial, dt, n_sub, bm.sample_buffers(samples + 1))
    run()
    wp.synchronize_device(device)
    t = time.perf_counter()
    run(samples)
    wp.synchronize_device(device)
    return time.perf_counter() - t


def choose_layout(bm: BatchModel, state: BatchState, dt: float, n_sub: int, newton_iters=None,
                  trial_samples: int = 3, candidates=None, record: MeasuredLayouts | None = None) -> Layout:
    """The fastest of the candidates (default `candidate_layouts`) timed on this batch
    (`time_layout`); kept per device, mesh size, `batch_class` and precision for the process and
    used again where it is among this batch's candidates. The machine's record (`record`, default
    `MeasuredLayouts.here()`) is read first and written after a measurement: the layout that an
    earlier process here measured for this batch (this code, a device of this kind) is taken as
    it is. One candidate: no measurement."""
    mesh = bm.mesh
    device = wp.get_device(bm.device)
    cands = (candidate_layouts(mesh, bm.B, bm.precision, device, pantographs=bm.P) if candidates is None
             else list(candidates))
    key = (device.name, device.ordinal, mesh.n_nodes, mesh.n_cables + mesh.n_droppers, batch_class(bm.B), bm.precision)
    if len(cands) == 1:
        return cands[0]
    if key in _MEASURED and _MEASURED[key] in cands:
        return _MEASURED[key]
    record = MeasuredLayouts.here() if record is None else record
    # the device by its kind, not its ordinal (a Ray engine sees its card as cuda:0)
    machine_key = " ".join(map(str, (device.name, f"sm_{device.arch}x{device.sm_count}" if device.is_cuda else "",
                                     *key[2:], [c.label for c in cands],
                                     code_digest())))
    with record.held():  # another process measuring this batch here: its choice is waited for
        best = record.get(machine_key)
        if best is not None and best in cands:
            log.info("layout %s: as measured here before (%s)", best, record.path)
        else:
            times = []
            for c in cands:
                times.append(time_layout(bm, state, dt, n_sub, c, newton_iters, trial_samples))
                log.info("layout %s: %.3f ms a sample", c, 1e3 * times[-1] / trial_samples)
            win = cands[int(np.argmin(times))]
            best = Layout(win.kernel, win.block_dim, win.parts,
                          measured_ms_per_sample={str(i): 1e3 * t / trial_samples for i, t in enumerate(times)})
            record.put(machine_key, best)
    _MEASURED[key] = best
    return best


class MeasuredLayouts:
    """The layouts `choose_layout` measured on this machine: a JSON file in Warp's kernel cache
    folder (`wp.config.kernel_cache_dir`: a cleared cache, or another Warp, measures again), an
    entry per device kind, mesh, batch class, precision, candidates and `code_digest`; held
    under an OS lock (filelock) while a process reads, measures and writes it. Where the folder
    cannot be written, each process keeps its own choice (a warning, once)."""

    FILE = "oclwarp-layouts.json"
    _warned = False

    def __init__(self, path: Path | None):
        self.path = path

    @classmethod
    def here(cls) -> MeasuredLayouts:
        folder = wp.config.kernel_cache_dir
        return cls(Path(folder) / cls.FILE if folder else None)

    def held(self):
        """The file's lock, held in a with block (none where there is no file to keep)."""
        from filelock import FileLock

        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                return FileLock(f"{self.path}.lock", timeout=600).acquire()  # a proxy that releases it
            except Exception as exc:  # noqa: BLE001 (a read-only or full folder; a lock held for 10 minutes)
                self._unusable(exc)
        return contextlib.nullcontext()

    def _table(self) -> dict:
        if self.path is None or not self.path.is_file():
            return {}
        try:
            table = json.loads(self.path.read_text())
            return table if isinstance(table, dict) else {}
        except (OSError, ValueError) as exc:  # measured again, and the file rewritten
            log.warning("the measured layouts in %s are unreadable (%s): measuring again", self.path, exc)
            return {}

    def get(self, key: str) -> Layout | None:
        e = self._table().get(key)
        try:
            return Layout(str(e["kernel"]), int(e["block_dim"]), int(e["parts"]),
                          measured_ms_per_sample=e.get("ms_per_sample"))
        except (KeyError, TypeError, ValueError):  # none, or an entry of another form
            return None

    def put(self, key: str, layout: Layout) -> None:
        if self.path is None:
            return
        table = self._table()
        table[key] = dict(kernel=layout.kernel, block_dim=layout.block_dim, parts=layout.parts,
                          ms_per_sample=layout.measured_ms_per_sample)
        try:
            atomic_write_text(self.path, json.dumps(table, indent=1, sort_keys=True))
        except OSError as exc:
            self._unusable(exc)

    def _unusable(self, exc) -> None:
        if not MeasuredLayouts._warned:
            MeasuredLayouts._warned = True
            log.warning("the measured layouts cannot be kept in %s (%s): each process measures its own",
                        self.path, exc)
