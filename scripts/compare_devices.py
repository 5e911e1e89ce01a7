"""Compare two bench_engine.py outputs (e.g. CPU here and CUDA on the GPU machine), side by side.

    python scripts/compare_devices.py bench_cpu.json bench_cuda.json
"""
import json
import sys
from pathlib import Path

import numpy as np


def main(a_path, b_path):
    a, b = json.loads(Path(a_path).read_text()), json.loads(Path(b_path).read_text())
    za, zb = np.load(Path(a_path).with_suffix(".npz")), np.load(Path(b_path).with_suffix(".npz"))
    print(f"{'run':22s} {a['device']:>10s} {b['device']:>10s}  ratio  worst stat rel. diff  max |dF| N")
    for ra, rb in zip(a["single"], b["single"]):
        key = f"{ra['model']}_{int(ra['speed_kmh'])}_{ra['precision']}"
        worst = max(abs(rb["stats"][k] - v) / abs(v) for k, v in ra["stats"].items() if v != 0)
        print(f"{key:22s} {ra['wall_s']:9.2f}s {rb['wall_s']:9.2f}s {ra['wall_s'] / rb['wall_s']:6.1f}  "
              f"{worst:18.1e}  {np.abs(za[key] - zb[key]).max():10.1e}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
