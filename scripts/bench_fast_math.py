"""The CUDA kernels compiled with fast float32 math against IEEE float32, or this tree's kernels
against another checkout's, side by side.

    python scripts/bench_fast_math.py --device cuda:0 --rows 0.5:resident:512:1:8448 0.22:fused:352:16:1 \
        --rounds 2 --out DIR
    python scripts/bench_fast_math.py --device cuda:0 --rows ... --base OLD_CHECKOUT --no-reference

With --base each round runs every row in a fresh process of this tree, then in one of the other
checkout (its `oclwarp` and `kernels`, the same API), both with the kernels' own options (fast
math on CUDA), instead of IEEE against fast math.

`fast_math` (Warp's module option; nvcc's --use_fast_math: float32 division, square root and
logarithm by the hardware's approximations, denormals flushed) leaves float64 and the CPU alone.
Each round runs every row in a fresh process with IEEE float32, then in one with fast math
(alternated, so that both share the machine's state of the moment), the option set on
`oclwarp.kernels.interface.OPTIONS` before any kernel is built; each row is compiled by a short run
outside its timing. Each row of --rows is ELEMENT_M:KERNEL:BLOCK_DIM:PARTS:B (`en50318` at 320
km/h). Besides the timings each process gives its first instance's statistics, and one float64
run a mesh (the row's layout, IEEE) gives the reference they are compared with. Every row is
appended to DIR/bench_fast_math.json as it is measured.
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE))

from oclwarp.io import atomic_write_text  # noqa: E402

RUN = r"""
import json, sys
sys.path.insert(0, {root!r})
import oclwarp.kernels.interface
if {fast!r} is not None:
    oclwarp.kernels.interface.OPTIONS["fast_math"] = {fast!r}
from oclwarp.model import load_model
from oclwarp.prepare import Preparation
from oclwarp.simulate import EngineOptions, Scenario, simulate
for spec in {rows!r}:
    element_m, kernel, block_dim, parts, B = spec.split(":")
    m = load_model("en50318").with_element_length(float(element_m))
    prep = Preparation(m)
    opt = EngineOptions(kernel=kernel, block_dim=int(block_dim), parts=int(parts))
    for precision in {precisions!r}:
        simulate(m, [Scenario(80.0)] * int(B), device={device!r}, duration_s=0.005, precision=precision,
                 preparation=prep, engine=opt)
        r = simulate(m, [Scenario(320 / 3.6)] * int(B), device={device!r}, precision=precision, preparation=prep,
                     engine=opt)
        run = r.runs[0]
        print("ROW", json.dumps(dict(row=spec, tree={tree!r}, fast_math={fast!r}, precision=precision, kernel=r.kernel,
                                     engine_s=r.engine_wall_s, runs_per_hour=3600 * int(B) / r.engine_wall_s,
                                     realtime_factor=run.t_s[-1] / r.engine_wall_s,
                                     diverged=sum(x.diverged_at_s is not None for x in r.runs),
                                     stats=run.stats)), flush=True)
"""


def run(device, rows, fast, precisions, root=HERE, tree="head"):
    """fast: True, False, or None for the tree's own option."""
    code = RUN.format(root=str(root), fast=fast, rows=rows, device=device, precisions=precisions, tree=tree)
    proc = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    got = [json.loads(line[4:]) for line in proc.stdout.splitlines() if line.startswith("ROW ")]
    if proc.returncode:
        got.append(dict(tree=tree, fast_math=fast, error=proc.stderr[-2000:]))
    return got


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--rows", nargs="+", required=True, metavar="ELEMENT_M:KERNEL:BLOCK_DIM:PARTS:B")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--no-reference", action="store_true", help="skip the float64 reference runs")
    ap.add_argument("--base", default=None, help="an older checkout whose kernels alternate with this tree's")
    ap.add_argument("--out", default=".")
    a = ap.parse_args()
    for spec in a.rows:
        parts = spec.split(":")
        if len(parts) != 5 or parts[1] not in ("steps", "fused", "resident"):
            ap.error(f"--rows {spec}: allowed ELEMENT_M:KERNEL:BLOCK_DIM:PARTS:B, KERNEL steps, fused or resident")
    if a.base and not (Path(a.base) / "oclwarp").is_dir():
        ap.error(f"--base {a.base}: allowed a checkout with an oclwarp folder")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "bench_fast_math.json"
    rows = []

    def add(got):
        for g in got:
            print(json.dumps(g), flush=True)
        rows.extend(got)
        atomic_write_text(path, json.dumps(dict(device=a.device, rows=rows), indent=1))  # whole or not at all

    if not a.no_reference:  # float64, one instance a mesh, IEEE: the statistics' reference
        meshes = {}
        for spec in a.rows:
            meshes.setdefault(spec.split(":")[0], spec.split(":")[0] + ":steps:256:1:1")
        add(run(a.device, list(meshes.values()), False, [64]))
    for _ in range(a.rounds):
        if a.base:
            add(run(a.device, a.rows, None, [32]))
            add(run(a.device, a.rows, None, [32], Path(a.base).resolve(), "base"))
        else:
            for fast in (False, True):
                add(run(a.device, a.rows, fast, [32]))


if __name__ == "__main__":
    main()
