"""Which kernel layout runs a batch: the candidates here, the default, and the fastest measured.

The engine's solver takes a resolved `engine.Layout` as it is; this module holds the policy:
- `candidate_layouts`: what is worth measuring for this batch on this device (the CPU: the
  fused kernel with one thread a block; CUDA: the three-launch step, the fused kernel in each
  cluster size the batch leaves room for, the resident kernel where an instance fits shared
  memory);
- `default_layout`: the layout without a measurement;
- `resolve_layout`: the layout of the options a user gave (any of kernel, block_dim, parts);
- `choose_layout`: every candidate timed on the batch itself, the fastest kept for the process
  per device, mesh size, `batch_class` and precision.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np
import warp as wp

from .engine import KERNELS, BatchModel, BatchState, ExplicitSolver, Layout, cpu_threads, max_parts, resident_fits
from .errors import OptionError
from .mesh import Mesh

log = logging.getLogger("oclwarp.layouts")

STRIDED_BLOCK_DIM = 256  # threads per instance when an instance gets one block (many instances)
CLUSTER_PARTS = (16, 8, 4, 2)  # blocks per instance the fused kernel's clusters may have
RESIDENT_BLOCK_DIMS = (256, 512, 1024)  # threads per instance of the resident kernel to measure on CUDA


def fused_layouts(mesh: Mesh, B: int, device) -> list[Layout]:
    """The fused kernel in thread-block clusters (sm_90 and later) with a thread for every
    element and node, while the batch leaves SMs idle; most parts first."""
    device = wp.get_device(device)
    if max_parts(device) == 1:
        return []
    n = max(mesh.n_cables + mesh.n_droppers, mesh.n_nodes)
    out = []
    for parts in CLUSTER_PARTS:
        block = 32 * math.ceil(n / (32 * parts))  # whole warps
        if B * parts <= device.sm_count and block <= 1024:
            out.append(Layout("fused", block, parts))
    return out


def candidate_layouts(mesh: Mesh, B: int, precision: int, device) -> list[Layout]:
    """The kernels and layouts worth measuring for this batch here (see the module)."""
    device = wp.get_device(device)
    if not device.is_cuda:
        return [Layout("fused", 1, 1)]
    return ([Layout("steps")] + fused_layouts(mesh, B, device)
            + [Layout("resident", b, 1) for b in RESIDENT_BLOCK_DIMS if resident_fits(mesh, precision, device, b)])


def default_layout(mesh: Mesh, B: int, precision: int, device) -> Layout:
    """The layout without a measurement: the fused kernel in clusters of 8 while the batch
    leaves SMs idle (a single run), else the resident kernel where an instance fits shared
    memory, else the three-launch step; the fused kernel on the CPU."""
    cands = candidate_layouts(mesh, B, precision, device)
    for kernel, parts in (("fused", 8), ("fused", None), ("resident", None), ("steps", None)):
        for c in cands:
            if c.kernel == kernel and parts in (None, c.parts):
                return c
    return cands[0]


def resolve_layout(mesh: Mesh, B: int, precision: int, device, kernel=None, block_dim=None, parts=None,
                   threads=None) -> Layout:
    """The layout of the options given: none, the default; block_dim or parts alone, the fused
    kernel; a kernel alone, its usual block (the fused kernel's first cluster size on CUDA, one
    thread on the CPU; the resident kernel's smallest block). On the CPU the fused kernel of one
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
    first = (fused_layouts(mesh, B, device) or [Layout("fused", STRIDED_BLOCK_DIM, 1)])[0] if device.is_cuda \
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
    for _ in range(samples):
        run()
    wp.synchronize_device(device)
    return time.perf_counter() - t


def choose_layout(bm: BatchModel, state: BatchState, dt: float, n_sub: int, newton_iters=None,
                  trial_samples: int = 3, candidates=None) -> Layout:
    """The fastest of the candidates (default `candidate_layouts`) timed on this batch
    (`time_layout`); kept per device, mesh size, `batch_class` and precision for the process and
    used again where it is among this batch's candidates. One candidate: no measurement."""
    mesh = bm.mesh
    device = wp.get_device(bm.device)
    cands = candidate_layouts(mesh, bm.B, bm.precision, device) if candidates is None else list(candidates)
    key = (device.name, device.ordinal, mesh.n_nodes, mesh.n_cables + mesh.n_droppers, batch_class(bm.B), bm.precision)
    if len(cands) == 1:
        return cands[0]
    if key in _MEASURED and _MEASURED[key] in cands:
        return _MEASURED[key]
    times = []
    for c in cands:
        times.append(time_layout(bm, state, dt, n_sub, c, newton_iters, trial_samples))
        log.info("layout %s: %.3f ms a sample", c, 1e3 * times[-1] / trial_samples)
    best = cands[int(np.argmin(times))]
    _MEASURED[key] = Layout(best.kernel, best.block_dim, best.parts,
                            measured_ms_per_sample={str(i): 1e3 * t / trial_samples for i, t in enumerate(times)})
    return _MEASURED[key]
