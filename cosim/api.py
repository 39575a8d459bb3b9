"""The Python API the command line mirrors: build, run a scenario, reproduce the paper.

Each run writes its SSP system file first and the master runs *that file*, so what is on disk is
exactly what ran. Results land as ``OUT/<scenario>/<law>.csv`` (+ ``.ssd``) and ``OUT/summary.json``,
which is updated after every run, so a failure loses nothing that finished before it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from controller.trajectory import DOFS
from fmus.build import DEFAULT_OUT, RECIPES, build

from .master import COMMAND_DELAY, CosimError, run_system
from .metrics import summarize
from .observer import analyse
from .results import OutputError, update_summary, write_csv
from .scenario import Scenario, build_system, load_scenario, write_system
from .ssp import read_ssd


def _newest_source() -> float:
    """Modification time of the newest file the FMUs are built from."""
    root = Path(__file__).resolve().parent.parent
    files = [f for pkg in ("plant", "controller", "fmus") for f in (root / pkg).rglob("*")
             if f.suffix in (".py", ".json", ".c") and "build" not in f.parts]
    return max(f.stat().st_mtime for f in files)


def ensure_fmus(fmu_dir: str | Path | None = None) -> Path:
    """The FMU folder, (re)building the default FMUs first if any is missing or older than its sources.
    A folder given explicitly is used as it is, once its FMUs exist."""
    explicit = fmu_dir is not None
    fmu_dir = Path(fmu_dir or DEFAULT_OUT)
    paths = [fmu_dir / f"{r.name}.fmu" for r in RECIPES]
    missing = any(not p.exists() for p in paths)
    stale = not missing and not explicit and min(p.stat().st_mtime for p in paths) < _newest_source()
    if missing or stale:
        print(f"{'re' if stale else ''}building the FMUs into {fmu_dir} ...", file=sys.stderr)
        build(fmu_dir)
    return fmu_dir


class Progress:
    """One line per run on stderr, rewritten in place on a terminal, every 25 % otherwise."""

    def __init__(self, label: str, enabled: bool = True):
        self.label, self.enabled = label, enabled
        self.tty = sys.stderr.isatty()
        self.start = time.perf_counter()
        self.next_mark = 0.25

    def __call__(self, t: float, stop: float) -> None:
        if not self.enabled:
            return
        fraction = t / stop if stop else 1.0
        if self.tty:
            print(f"\r{self.label}: {t:6.2f} / {stop:.2f} s", end="", file=sys.stderr, flush=True)
        elif fraction >= self.next_mark - 1e-9:
            print(f"{self.label}: {t:.2f} / {stop:.2f} s", file=sys.stderr, flush=True)
            self.next_mark += 0.25

    def done(self, ok: bool) -> None:
        if self.enabled:
            wall = time.perf_counter() - self.start
            print(f"{chr(13) if self.tty else ''}{self.label}: {'done' if ok else 'FAILED'} in {wall:.1f} s",
                  file=sys.stderr, flush=True)


def controlled_dofs(scenario: Scenario) -> list[str]:
    ctrl = scenario.parameters.get("controller", {})
    return [d for d in DOFS if ctrl.get(f"controlled.{d}", d in ("z", "psi"))]


def run(scenario: str | Path | Scenario = "s1_nominal", laws=None, out: str | Path = "results",
        algorithm: str = "jacobi", fmu_dir: str | Path | None = None, stop_time: float | None = None,
        progress: bool = True, overrides: dict | None = None) -> dict:
    """Run one scenario for each law; returns {law: summary entry}. Raises on a bad setup; a run
    that fails midway is written up to the failure and marked ``complete: false``."""
    if algorithm not in COMMAND_DELAY:
        raise CosimError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(COMMAND_DELAY)}")
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if stop_time is not None:
        scenario.stop_time = float(stop_time)
    fmu_dir = ensure_fmus(fmu_dir)
    out = Path(out)
    entries = {}
    # the controller is told the command delay this coupling imposes, unless the scenario says otherwise
    told = "delay" in scenario.parameters.get("controller", {})
    coupled = {"controller": {} if told else {"delay": COMMAND_DELAY[algorithm]}}
    for component, values in (overrides or {}).items():
        coupled.setdefault(component, {}).update(values)
    for law in laws or scenario.laws:
        system = build_system(scenario, law, fmu_dir, overrides=coupled)
        ssd = write_system(system, out / scenario.name / f"{law}.ssd")
        bar = Progress(f"[{scenario.name} {law}]", progress)
        result = run_system(read_ssd(ssd), algorithm=algorithm, progress=bar)
        bar.done(result.complete)
        result.data = analyse(result.data, system)
        entry = summarize(result.data, controlled_dofs(scenario)) if len(result.data) > 1 else {}
        entry.update(complete=result.complete, algorithm=algorithm, stop_time=float(result.data["time"][-1]))
        if not result.complete:
            entry["error"] = result.error
        try:
            write_csv(result.data, out / scenario.name / f"{law}.csv")
        except OutputError as err:  # no CSV that looks whole; say so where the summary is, if it can be
            entry.update(complete=False, error=str(err))
            try:
                update_summary(out, scenario.name, law, entry)
            except OutputError:
                pass
            raise
        update_summary(out, scenario.name, law, entry)
        entries[law] = entry
    return entries
