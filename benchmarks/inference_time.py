"""How long the tank inference takes, stage by stage.

    python benchmarks/inference_time.py [--file F] [--samples N] [--workers 2] [--out DIR]

Runs what ``auv-cosim paper --tank`` runs (the inference file's sizes, or ``--file``'s, a copy with smaller
ones beside its tank file; ``--samples`` the prior draws) into ``--out`` (default: a temporary folder, so
nothing is resumed), the local Dask cluster's start included, and prints the wall time, the runs, each stage's
time, and the campaign runs' own time in the workers (what the stages would take with every worker always busy
and nothing else to do).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from cosim.api import ensure_fmus
from cosim.studies.inference import INFERENCE_FILE, load_inference, run_inference
from cosim.studies.store import Store


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--file", default=str(INFERENCE_FILE))
    p.add_argument("--samples", type=int, default=None)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    inference = load_inference(args.file, samples=args.samples)
    fmu_dir = ensure_fmus()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out or tmp)
        start = time.perf_counter()
        run_inference(inference, out, fmu_dir=fmu_dir, workers=args.workers, progress=False)
        wall = time.perf_counter() - start
        ran = {}
        for f in out.glob("*/*/results.sqlite"):
            with Store(f.parent) as store:
                # the prior view's baseline rows are stage 1's, copied: one run
                ran.update((json.dumps(r, sort_keys=True), float(r["wall_s"] or 0.0)) for r in store.rows())
        busy = sum(ran.values())
        report = json.loads((out / "tank.json").read_text())
    print(f"tank inference: {inference.prior_draws} prior draws, {len(ran)} runs (the tuning's included) on "
          f"{args.workers} workers in {wall:.1f} s; ESS {report['ess']:.1f}")
    for stage, seconds in report["stage_s"].items():
        print(f"  {stage}: {seconds:.1f} s")
    print(f"  the campaign runs' own time: {busy:.1f} s in the workers, {busy / args.workers:.1f} s on "
          f"{args.workers} always busy")


if __name__ == "__main__":
    main()
