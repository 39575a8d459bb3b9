"""How long the tank inference takes, stage by stage.

    python benchmarks/inference_time.py [--samples N] [--workers 2] [--out DIR]

Runs what ``auv-cosim paper --tank`` runs (the inference file's sizes; ``--samples`` the prior draws) into
``--out`` (default: a temporary folder, so nothing is resumed), the local Dask cluster's start included, and
prints the wall time, the runs, and each stage's time.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from cosim.api import ensure_fmus
from cosim.studies.inference import load_inference, run_inference
from cosim.studies.store import Store


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=None)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    inference = load_inference(samples=args.samples)
    fmu_dir = ensure_fmus()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out or tmp)
        start = time.perf_counter()
        run_inference(inference, out, fmu_dir=fmu_dir, workers=args.workers, progress=False)
        wall = time.perf_counter() - start
        runs = 0
        for f in out.glob("*/*/results.sqlite"):
            with Store(f.parent) as store:
                runs += store.count()
        report = json.loads((out / "tank.json").read_text())
    print(f"tank inference: {inference.prior_draws} prior draws, {runs} campaign runs (tuning's not counted) on "
          f"{args.workers} workers in {wall:.1f} s; ESS {report['ess']:.1f}")
    for stage, seconds in report["stage_s"].items():
        print(f"  {stage}: {seconds:.1f} s")


if __name__ == "__main__":
    main()
