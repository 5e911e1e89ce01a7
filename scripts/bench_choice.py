"""The engine's measured layout for a single run and small batches, and its speed: what a user's
default run gets on this device.

    python scripts/bench_choice.py --device cuda:0 [--batches 1 8] [--rounds 2] [--precision 32]

en50318 at 320 km/h, the default mesh. The first run of each batch size measures the candidates
(`layouts.choose_layout`); the rounds after it are timed with the layout it chose.
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from oclwarp.cli.common import add_device_option  # noqa: E402
from oclwarp.model import load_model  # noqa: E402
from oclwarp.prepare import Preparation  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    add_device_option(ap, "cuda:0")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--precision", type=int, default=32)
    a = ap.parse_args()
    m = load_model("en50318")
    prep = Preparation(m)
    for B in a.batches:
        for rnd in range(a.rounds + 1):
            r = simulate(m, [Scenario(320 / 3.6)] * B, device=a.device, precision=a.precision, preparation=prep)
            run = r.runs[0]
            print(json.dumps(dict(B=B, round=rnd, layout=r.kernel["layout"], engine_s=r.engine_wall_s,
                                  realtime_factor=run.t_s[-1] / r.engine_wall_s,
                                  runs_per_hour=3600 * B / r.engine_wall_s, mean_N=run.stats["mean_N"],
                                  std_N=run.stats["std_N"])), flush=True)


if __name__ == "__main__":
    main()
