"""How long the tank distribution takes, and where a run's time goes, with the compiled models and without.

    python benchmarks/tank_time.py [--samples 64] [--workers 2] [--only compiled|interpreted]

Runs ``auv-cosim paper --tank`` at the given size into a temporary folder, as a user would (the local
Dask cluster's start included), once with the FMUs' compiled kernels and once with
``AUV_COSIM_PURE_PYTHON=1`` (the interpreted models), and prints for each the wall time, the runs per
second, and per run the time a worker spent loading the four FMUs (its first run) or resetting them
(every later one: the instances are reused), stepping them, and the rest (analysis and metrics); then
the ratios of the two wall and CPU times and of each median of that per-run split, and whether both gave
the same tank.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time
from pathlib import Path

from cosim.api import ensure_fmus
from cosim.studies.store import Store
from cosim.studies.tank import load_tank, run_tank
from plant.native import PURE_PYTHON

MODES = {"compiled": "", "interpreted": "1"}  # the value of AUV_COSIM_PURE_PYTHON in the workers
SPLIT = {"load or reset": "load_s", "stepping": "loop_s"}  # a run's parts its row records


def one(tank, fmu_dir: Path, samples: int, workers: int, mode: str) -> tuple[float, float, dict, dict]:
    """Run the distribution with the models ``mode`` runs (MODES); print its account, return (wall, CPU seconds,
    tank.json, the per-run split's medians in seconds)."""
    os.environ[PURE_PYTHON] = MODES[mode]  # the Dask workers are started below, and inherit it
    with tempfile.TemporaryDirectory() as tmp:
        start, before = time.perf_counter(), _cpu()
        run_tank(tank, Path(tmp), fmu_dir=fmu_dir, workers=workers, progress=False)
        wall, cpu = time.perf_counter() - start, _cpu() - before
        rows = []
        for name in tank.scenarios:
            with Store(Path(tmp) / name) as store:
                rows += store.rows()
        runs = len(rows)
        report = json.loads((Path(tmp) / "tank.json").read_text())
    ok = [r for r in rows if r["status"] == "ok"]
    median = sorted(ok, key=lambda r: r["wall_s"])[len(ok) // 2]
    print(f"tank distribution, {mode} models: {samples} draws, {runs} runs ({len(ok)} ok) on {workers} workers in "
          f"{wall:.1f} s ({runs / wall:.2f} runs/s), {cpu:.1f} CPU seconds with its workers; claims judged: "
          f"{len(report['claims'])}")
    split = {}
    for label, key in SPLIT.items():
        values = sorted(float(r[key]) for r in ok)
        split[label] = values[len(values) // 2]
        print(f"  {label} per run: median {split[label] * 1e3:.1f} ms, max {values[-1] * 1e3:.1f} ms")
    rest = sorted(float(r["wall_s"]) - float(r["load_s"]) - float(r["loop_s"]) for r in ok)
    split["analysis and metrics"] = rest[len(rest) // 2]
    split["whole run"] = float(median["wall_s"])
    print(f"  analysis and metrics per run: median {split['analysis and metrics'] * 1e3:.1f} ms")
    print(f"  a median run: {median['wall_s']:.3f} s in its worker")
    return wall, cpu, report, split


def _cpu() -> float:
    """CPU seconds of this process and of its children that have ended (the cluster's workers, once closed)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--only", choices=MODES, help="run one of the two")
    args = p.parse_args()
    tank = load_tank(samples=args.samples)
    fmu_dir = ensure_fmus()
    results = {mode: one(tank, fmu_dir, args.samples, args.workers, mode) for mode in MODES
               if args.only in (None, mode)}
    if len(results) == 2:
        (fast, fast_cpu, fast_report, fast_split), (slow, slow_cpu, slow_report, slow_split) = (
            results["compiled"], results["interpreted"])
        print(f"interpreted / compiled: wall time {slow / fast:.2f} ({slow:.1f} s / {fast:.1f} s), CPU time "
              f"{slow_cpu / fast_cpu:.2f} ({slow_cpu:.1f} s / {fast_cpu:.1f} s); the same tank.json from both: "
              f"{fast_report == slow_report}")
        print("  per run, medians: " + ", ".join(f"{label} {slow_split[label] / fast_split[label]:.2f} "
                                                 f"({slow_split[label] * 1e3:.0f} / {fast_split[label] * 1e3:.0f} ms)"
                                                 for label in fast_split))


if __name__ == "__main__":
    main()
