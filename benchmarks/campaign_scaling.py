"""Campaign throughput with 1 and 2 local Dask workers, and the scaling ratio.

    python benchmarks/campaign_scaling.py [--runs 24] [--stop 70]

Each run is one full co-simulation (default 70 s of the nominal scenario, RPD or PD). The wall time
includes starting the local cluster and the workers' first FMU extraction, as a user sees it.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from cosim.api import ensure_fmus
from cosim.studies.campaign import load_campaign, run_campaign

CAMPAIGN = """
name = "scaling"
scenario = "s1_nominal"
laws = ["PD", "RPD"]
samples = {samples}
seed = 1
stop_time = {stop}
metrics = ["rmse.z"]

[parameters."plant.floater.B"]
distribution = "uniform"
low = 0.0
high = 18.0
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--stop", type=float, default=70.0)
    args = parser.parse_args()
    fmu_dir = ensure_fmus()
    throughput = {}
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "scaling.toml"
        spec.write_text(CAMPAIGN.format(samples=args.runs // 2, stop=args.stop))
        campaign = load_campaign(spec)
        for workers in (1, 2):
            start = time.perf_counter()
            run_campaign(campaign, Path(tmp) / f"w{workers}", fmu_dir=fmu_dir, workers=workers, progress=False)
            wall = time.perf_counter() - start
            throughput[workers] = args.runs / wall
            print(f"{workers} worker(s): {args.runs} co-simulations of {args.stop:g} s in {wall:.1f} s "
                  f"= {throughput[workers]:.3f} co-simulations/s")
    print(f"scaling ratio (2 workers / 1 worker): {throughput[2] / throughput[1]:.2f} "
          f"on {os.cpu_count()} cores (goal >= 1.8)")


if __name__ == "__main__":
    main()
