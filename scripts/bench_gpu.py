"""GPU throughput of the batch engine by kernel and batch size, with its roofline figures.

    python scripts/bench_gpu.py --device cuda:0 --out DIR [--base OLD_CHECKOUT] [--parts throughput newton]

One script for every GPU measurement of the engine (GPU time is scarce: run it once):
- throughput: `en50318` at 320 km/h, float32, for each element length (--element-m) and batch
  size, every candidate layout (`layouts.candidate_layouts`: the three-launch step, the fused
  kernel in each cluster size whose clusters the SMs take in a few turns, the resident kernel
  where an instance fits shared memory) and the one `layouts.choose_layout` picks (measured fastest here, or as
  this machine's record of an earlier measurement says: `layouts.MeasuredLayouts`); with --base, the
  same batches on an older checkout's default kernel, in a subprocess, side by side;
  the B = 1 rows give one run's real-time factor for every layout;
- newton: one and two Newton corrections a step in float32 against float64 (statistics).

Roofline: bytes per node-step each kernel moves through global memory (counted from the
arrays it reads and writes, `traffic_per_step`) and the flops per node-step (counted from the
kernels' source, `FLOPS`), against the device's measured copy bandwidth and its nominal
float32 rate (--peak-tflops, the data sheet's; not measured). Every row is appended to
DIR/bench_gpu.json as it is measured, so a run cut short keeps what it did.
"""
import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.layouts import candidate_layouts  # noqa: E402
from oclwarp.mesh import build_mesh  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import EngineOptions, Scenario, simulate  # noqa: E402

# flops of one step, counted from kernels/ocl.py and kernels/pantograph.py (+ - * / sqrt log
# each one): the flexibility 75, a Newton correction 132 (a 3x3 solve 41, the cap's dots 10,
# the flexibility), the transverse damping 77, the end forces 9; a node's update 40. A cable's
# step evaluates the flexibility once a correction, whether the kernel carries it (after each
# correction) or not (at the warm start, and not after the last correction: `ocl.cable_step`)
FLOPS = {"newton": 132, "damping": 77, "ends": 9, "dropper": 40, "node": 40}


def flops_per_step(mesh, newton_iters):
    cable = newton_iters * FLOPS["newton"] + FLOPS["damping"] + FLOPS["ends"]
    return mesh.n_cables * cable + mesh.n_droppers * FLOPS["dropper"] + mesh.n_nodes * FLOPS["node"]


def traffic_per_step(mesh, kernel, word):
    """Global-memory bytes of one instance's step (shared topology, which the L2 holds, left out).

    steps / fused (strided): every per-instance array once: u, v at both element ends, l0, chord,
    the warm start in and out, two end forces written and read, u, v in and out, 1/m;
    fused owned: the neighbours' u, v, the end forces, the own node's u, v out;
    resident: the reference arrays (chord, l0, 1/m) and each cable's warm start in and out: the
    displacements, velocities and end forces stay in shared memory."""
    n, mc, md = mesh.n_nodes, mesh.n_cables, mesh.n_droppers
    v3 = 3 * word
    if kernel == "resident":
        return mc * (v3 + word + 2 * v3) + md * (v3 + word) + n * v3
    elements = mc * (4 * v3 + word + v3 + 2 * v3 + 2 * v3) + md * (4 * v3 + word + v3 + 2 * v3)
    ends = 2 * (mc + md) * v3
    nodes = n * (4 * v3 + v3)
    if kernel == "owned":
        return mc * 4 * v3 + md * 4 * v3 + 2 * ends + n * 2 * v3
    return elements + ends + nodes


def copy_bandwidth(device, nbytes=1 << 30):
    a = wp.zeros(nbytes // 4, dtype=wp.float32, device=device)
    b = wp.zeros_like(a)
    wp.copy(b, a)
    wp.synchronize_device(device)
    t = time.perf_counter()
    for _ in range(10):
        wp.copy(b, a)
    wp.synchronize_device(device)
    return 2 * nbytes * 10 / (time.perf_counter() - t)  # read + write


def cuda_attributes(kernel, device, block_dim):
    """Registers and local (spill) bytes a thread, static and dynamic shared memory, and the blocks
    an SM holds (the driver's occupancy calculator) of a loaded Warp kernel: why a layout is as
    fast as it is. Read through libcuda (Warp has no API for it); an error string where it fails."""
    import ctypes
    try:
        cu = ctypes.CDLL("libcuda.so.1")
        dev = wp.get_device(device)
        exe = kernel.module.execs[(dev.context, block_dim)]
        hooks = exe.get_kernel_hooks(kernel)
        func = ctypes.c_void_p(hooks.forward)
        dyn = int(getattr(hooks, "forward_smem_bytes", 0) or 0)

        def attr(k):
            v = ctypes.c_int()
            cu.cuFuncGetAttribute(ctypes.byref(v), k, func)
            return v.value
        blocks = ctypes.c_int()
        cu.cuOccupancyMaxActiveBlocksPerMultiprocessor(ctypes.byref(blocks), func, block_dim, ctypes.c_size_t(dyn))
        # CU_FUNC_ATTRIBUTE_LOCAL_SIZE_BYTES 3, NUM_REGS 4, SHARED_SIZE_BYTES 1
        return dict(registers=attr(4), local_bytes=attr(3), static_shared=attr(1), dynamic_shared=dyn,
                    blocks_per_sm=blocks.value)
    except Exception as exc:  # a diagnostic: never lose the measurement for it
        return dict(error=repr(exc)[:300])


def layout_attributes(mesh, layout, device):
    """`cuda_attributes` of the sample kernel of a run's layout (its `kernel` dict), or None."""
    from oclwarp.kernels import fused, resident
    if layout.get("kernel") == "resident":
        k = resident.make(wp.float32, layout["block_dim"], layout["blocks_per_sm"], mesh.n_nodes, mesh.n_cables,
                          mesh.n_droppers)["advance_sample"]
    elif layout.get("kernel") == "fused":
        k = fused.make(wp.float32, layout["block_dim"], layout["parts"], layout["owned"], False)["advance_sample"]
    else:
        return None
    return cuda_attributes(k, device, layout["block_dim"])


def model_at(element_m):
    m = load_model("en50318")
    return m.with_element_length(element_m)


class Report:
    def __init__(self, out: Path, head: dict):
        self.path = out / "bench_gpu.json"
        self.rep = json.loads(self.path.read_text()) if self.path.exists() else dict(head, rows=[])
        self.save()

    def add(self, row):
        self.rep["rows"].append(row)
        print(json.dumps(row), flush=True)
        self.save()

    def save(self):
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.rep, indent=1))
        os.replace(tmp, self.path)


def row_of(r, mesh, B, element_m, peak, copy_bw, part, **extra):
    kern = r.kernel["kernel"] if "kernel" in r.kernel else ("fused" if r.kernel.get("fused") else "steps")
    kind = "owned" if r.kernel.get("owned") else kern
    word = r.precision // 8
    newton = 2 if r.precision == 32 else 1
    node_steps = mesh.n_nodes * r.steps * B
    flops = flops_per_step(mesh, newton) * r.steps * B
    traffic = traffic_per_step(mesh, kind, word) * r.steps * B
    return dict(part=part, element_m=element_m, nodes=mesh.n_nodes, B=B, precision=r.precision, kernel=r.kernel,
                steps=r.steps, engine_s=r.engine_wall_s, wall_s=r.wall_s,
                runs_per_hour=3600 * B / r.engine_wall_s, realtime_factor=r.runs[0].t_s[-1] / r.engine_wall_s,
                bytes_per_node_step=traffic_per_step(mesh, kind, word) / mesh.n_nodes,
                flops_per_node_step=flops_per_step(mesh, newton) / mesh.n_nodes,
                achieved_GB_s=traffic / r.engine_wall_s / 1e9, bandwidth_fraction=traffic / r.engine_wall_s / copy_bw,
                achieved_TFLOP_s=flops / r.engine_wall_s / 1e12, flop_fraction=flops / r.engine_wall_s / (peak * 1e12),
                node_steps_per_s=node_steps / r.engine_wall_s,
                mean_N=r.runs[0].stats["mean_N"] if r.runs[0].stats else None,
                std_N=r.runs[0].stats["std_N"] if r.runs[0].stats else None, **extra)


BASE_SNIPPET = r"""
import dataclasses, inspect, json, sys, time
import oclwarp
from oclwarp.model import load_model
from oclwarp.simulate import Scenario, simulate
m = load_model("en50318")
m = dataclasses.replace(m, catenary=dataclasses.replace(m.catenary, max_element_length_m=float(sys.argv[1])))
# the line's shapes and static starts prepared once: a Preparation where the checkout has one,
# else the dicts that older checkouts' simulate filled
if "preparation" in inspect.signature(simulate).parameters:
    from oclwarp.prepare import Preparation
    kept = dict(preparation=Preparation(m))
else:
    kept = dict(shapes={}, starts={})
simulate(m, [Scenario(80.0)], device="cuda:0", duration_s=0.01, precision=32, **kept)
for B in map(int, sys.argv[2].split(",")):
    r = simulate(m, [Scenario(320 / 3.6)] * B, device="cuda:0", precision=32, **kept)
    print(json.dumps(dict(B=B, kernel=r.kernel, steps=r.steps, engine_s=r.engine_wall_s,
                          runs_per_hour=3600 * B / r.engine_wall_s, realtime_factor=r.runs[0].t_s[-1] / r.engine_wall_s,
                          mean_N=r.runs[0].stats["mean_N"], std_N=r.runs[0].stats["std_N"], src=oclwarp.__file__)), flush=True)
"""


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cuda:0")
    ap.add_argument("--element-m", type=float, nargs="+", default=[0.5, 0.22])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 256, 1024, 4096])
    ap.add_argument("--batches-fine", type=int, nargs="+", default=[1, 256, 1024],
                    help="batch sizes for element lengths under 0.3 m (a run costs about five times more)")
    ap.add_argument("--parts", nargs="+", default=["throughput", "newton"])
    ap.add_argument("--base", default=None, help="an older checkout to run side by side (its default kernel)")
    ap.add_argument("--only", nargs="*", default=None, metavar="KERNEL[:BLOCK_DIM]",
                    help="measure these layouts only (steps, fused, resident, or one block size of one, "
                         "e.g. resident:512), and not the engine's measured choice")
    ap.add_argument("--peak-tflops", type=float, default=67.0, help="nominal float32 rate (H100 SXM data sheet)")
    ap.add_argument("--out", default=".")
    a = ap.parse_args()
    for o in a.only or ():
        kern, _, dim = o.partition(":")
        if kern not in ("steps", "fused", "resident") or (dim and not dim.isdigit()):
            ap.error(f"--only {o}: allowed steps, fused or resident, each optionally :BLOCK_DIM (e.g. resident:512)")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    dev = wp.get_device(a.device)
    copy_bw = copy_bandwidth(a.device)
    rep = Report(out, dict(device=a.device, name=dev.name, sm_count=dev.sm_count, copy_GB_s=copy_bw / 1e9,
                           peak_tflops_nominal=a.peak_tflops,
                           shared_memory_per_block=dev.max_shared_memory_per_block))
    for element_m in a.element_m:
        m = model_at(element_m)
        mesh = build_mesh(m.catenary)
        prep = Preparation(m)
        batches = a.batches if element_m >= 0.3 else a.batches_fine
        if "throughput" in a.parts:
            if a.base:
                # cwd: `python -c` puts its working directory first on sys.path, ahead of PYTHONPATH;
                # run from this checkout's root it would import today's oclwarp, not the base's
                proc = subprocess.run([sys.executable, "-c", BASE_SNIPPET, str(element_m), ",".join(map(str, batches))],
                                      cwd=a.base, env=dict(os.environ, PYTHONPATH=os.pathsep.join(
                                          [a.base, os.environ.get("PYTHONPATH", "")])), capture_output=True, text=True)
                for line in proc.stdout.splitlines():
                    if line.startswith("{"):
                        rep.add(dict(json.loads(line), part="base", element_m=element_m, nodes=mesh.n_nodes))
                if proc.returncode:
                    rep.add(dict(part="base", element_m=element_m, error=proc.stderr[-2000:]))
            for B in batches:
                for c in candidate_layouts(mesh, B, 32, a.device):
                    if a.only and c.kernel not in a.only and f"{c.kernel}:{c.block_dim}" not in a.only:
                        continue
                    opt = EngineOptions(kernel=c.kernel, block_dim=c.block_dim or None, parts=c.parts or None)
                    try:
                        t = time.perf_counter()
                        simulate(m, [Scenario(80.0)] * B, device=a.device, duration_s=0.005, precision=32,
                                 preparation=prep, engine=opt)  # compile outside the timing
                        compile_s = time.perf_counter() - t
                        r = simulate(m, [Scenario(320 / 3.6)] * B, device=a.device, precision=32, preparation=prep,
                                     engine=opt)
                    except Exception as exc:  # a layout this device refuses: say so, measure the others
                        rep.add(dict(part="throughput", element_m=element_m, B=B, layout=c.__dict__, error=repr(exc)[:500]))
                        continue
                    rep.add(row_of(r, mesh, B, element_m, a.peak_tflops, copy_bw, "throughput", compile_s=compile_s,
                                   cuda=layout_attributes(mesh, r.kernel, a.device)))
                if not a.only:  # the engine's own choice (it measures every candidate first)
                    r = simulate(m, [Scenario(320 / 3.6)] * B, device=a.device, precision=32, preparation=prep)
                    rep.add(row_of(r, mesh, B, element_m, a.peak_tflops, copy_bw, "measured_default"))
        if "newton" in a.parts:
            ref = simulate(m, [Scenario(320 / 3.6)], device=a.device, precision=64, preparation=prep)
            rep.add(row_of(ref, mesh, 1, element_m, a.peak_tflops, copy_bw, "newton", newton_iters=1))
            for iters in (1, 2):
                r = simulate(m, [Scenario(320 / 3.6)], device=a.device, precision=32, preparation=prep,
                             engine=EngineOptions(newton_iters=iters))
                st = r.runs[0].stats
                dev_pct = ({k: 100 * (st[k] - ref.runs[0].stats[k]) / ref.runs[0].stats[k]
                            for k in ("mean_N", "std_N", "max_N", "min_N")} if st else None)
                rep.add(row_of(r, mesh, 1, element_m, a.peak_tflops, copy_bw, "newton", newton_iters=iters,
                               diverged=r.runs[0].diverged_at_s, stats_vs_float64_pct=dev_pct))


if __name__ == "__main__":
    main()
