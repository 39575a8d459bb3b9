"""The Python API the command line mirrors: build, run a scenario, reproduce the paper.

Each run writes its SSP system file first and the master runs *that file*, so what is on disk is
exactly what ran. Results land as ``OUT/<scenario>/<law>.csv`` (+ ``.ssd``) and ``OUT/summary.json``,
which is updated after every run, so a failure loses nothing that finished before it.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from contextlib import nullcontext
from pathlib import Path

from controller.laws import LAWS
from controller.trajectory import DOFS
from fmus.build import DEFAULT_OUT, VERSIONS, build, fmu_folder

from .clock import RealTimeClock
from .master import COMMAND_DELAY, DEFAULT_ALGORITHM, CosimError, Interrupted, run_system
from .metrics import summarize
from .observer import analyse, controller_values
from .results import OutputError, read_csv, update_summary, write_csv
from .scenario import COMPONENTS, Scenario, ScenarioError, build_system, load_scenario, write_system
from .scheduling import DEFAULT_PRIORITY, SchedulingRequest
from .ssp import read_ssd
from .stream import UdpStream


def fmi_versions(spec: int | str | dict = 2) -> dict[str, int]:
    """The FMI version of each component from ``2``, ``3`` or, for a mixed system, a mapping or text such
    as ``"controller=3"`` or ``"controller=3,plant=2"`` (components not named: 2)."""
    if isinstance(spec, str) and "=" not in spec:
        spec = spec.strip()
        spec = int(spec) if spec.isdigit() else spec
    if isinstance(spec, int) and not isinstance(spec, bool):
        spec = dict.fromkeys(COMPONENTS, spec)
    elif isinstance(spec, str):
        pairs = [item.partition("=") for item in spec.split(",") if item.strip()]
        if any(not sep or not v.strip().isdigit() for _, sep, v in pairs):
            raise ScenarioError(f"--fmi {spec!r}: give 2, 3 or component=version pairs like controller=3,plant=2")
        spec = {c.strip(): int(v) for c, _, v in pairs}
    if not isinstance(spec, dict):
        raise ScenarioError(f"FMI version {spec!r}: give 2, 3 or a version per component")
    unknown = set(spec) - set(COMPONENTS)
    if unknown:
        raise ScenarioError(f"FMI version for unknown component(s) {', '.join(sorted(unknown))}; the components are "
                            f"{', '.join(COMPONENTS)}")
    versions = {c: spec.get(c, 2) for c in COMPONENTS}
    bad = {c: v for c, v in versions.items() if v not in VERSIONS}
    if bad:
        raise ScenarioError(f"FMI version {bad}: each must be one of {', '.join(map(str, VERSIONS))}")
    return versions


def _newest_source() -> float:
    """Modification time of the newest file the FMUs are built from."""
    root = Path(__file__).resolve().parent.parent
    files = [f for pkg in ("plant", "controller", "fmus") for f in (root / pkg).rglob("*")
             if f.suffix in (".py", ".json", ".c", ".h") and "build" not in f.parts]
    return max(f.stat().st_mtime for f in files)


def ensure_fmus(fmu_dir: str | Path | None = None, fmi: int | str | dict = 2) -> Path:
    """The folder of the FMUs of the FMI versions ``fmi`` asks for (see :func:`fmi_versions`), (re)building
    the default FMUs first if any is missing or older than its sources. A build folder given explicitly must
    exist; it is used as it is, its FMUs built into it if missing. For a mixed system the folder is
    ``<build>/mixed/<versions>``, holding links to the FMUs of each version."""
    versions = fmi_versions(fmi)
    explicit = fmu_dir is not None
    root = Path(fmu_dir or DEFAULT_OUT)
    if explicit and not root.is_dir():  # a mistyped folder is not a place to build a fresh set in
        raise CosimError(f"--fmus {fmu_dir}: no such folder; build the FMUs there with 'auv-cosim build --out "
                         f"{fmu_dir}', or leave --fmus out to use (and build) {DEFAULT_OUT}")
    paths = {c: fmu_folder(root, v) / f"{COMPONENTS[c]}.fmu" for c, v in versions.items()}
    missing = any(not p.exists() for p in paths.values())
    stale = not missing and not explicit and min(p.stat().st_mtime for p in paths.values()) < _newest_source()
    if missing or stale:
        print(f"{'re' if stale else ''}building the FMUs into {root} ...", file=sys.stderr)
        build(root)
    if len(set(versions.values())) == 1:
        return fmu_folder(root, next(iter(versions.values())))
    folder = root / "mixed" / "_".join(f"{c}{v}" for c, v in versions.items())
    folder.mkdir(parents=True, exist_ok=True)
    for path in paths.values():
        link = folder / path.name
        if link.exists() and link.samefile(path):
            continue
        staged = link.with_name(f".{path.name}.{os.getpid()}")
        staged.unlink(missing_ok=True)
        try:
            os.link(path, staged)
        except OSError:  # a file system without hard links
            shutil.copyfile(path, staged)
        staged.replace(link)  # atomic: a campaign worker may be reading the old one
    return folder


class Progress:
    """One line per run on stderr, rewritten in place on a terminal, every 25 % otherwise; in real time with
    the clock's wall time, worst lateness and overruns."""

    def __init__(self, label: str, enabled: bool = True, clock: RealTimeClock | None = None):
        self.label, self.enabled, self.clock = label, enabled, clock
        self.tty = sys.stderr.isatty()
        self.start = time.perf_counter()
        self.next_mark = 0.25

    def __call__(self, t: float, stop: float) -> None:
        if not self.enabled:
            return
        fraction = t / stop if stop else 1.0
        line = f"{self.label}: {t:6.2f} / {stop:.2f} s" + (f", {self.clock.status()}" if self.clock else "")
        if self.tty:
            print(f"\r{line}", end="", file=sys.stderr, flush=True)
        elif fraction >= self.next_mark - 1e-9:
            print(line, file=sys.stderr, flush=True)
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
        algorithm: str = DEFAULT_ALGORITHM, fmu_dir: str | Path | None = None, stop_time: float | None = None,
        progress: bool = True, overrides: dict | None = None, fmi: int | str | dict = 2, realtime: bool = False,
        rtf: float = 1.0, overrun: str = "catch-up", rt_scheduling: bool = True, rt_priority: int = DEFAULT_PRIORITY,
        cpu: int | None = None, stream: str | None = None, signals: list[str] | None = None) -> dict:
    """Run one scenario for each law; returns {law: summary entry}. The default coupling is the paper's
    loop (:data:`cosim.master.DEFAULT_ALGORITHM`, as :func:`cosim.paper.reproduce`), so a run reproduces a
    table's cell. ``fmi`` chooses the FMI version of
    the FMUs, per component if wanted (:func:`fmi_versions`). ``realtime`` paces each run at ``rtf``
    times real time with the ``overrun`` policy (:mod:`cosim.clock`); its timing goes to the entry's
    ``realtime`` and to ``OUT/<scenario>/realtime/<law>.csv`` and ``.png``. A paced loop asks for
    SCHED_FIFO at ``rt_priority``, locked memory and, if given, the CPU ``cpu``, unless ``rt_scheduling`` is
    false (:mod:`cosim.scheduling`; what it got is in ``realtime.scheduling``). ``stream``
    (``udp://HOST:PORT``) sends ``signals`` of each step as it is logged, paced or not (:mod:`cosim.stream`;
    what was sent is in the entry's ``stream``).

    Every failure raises :class:`~cosim.errors.CosimError` (or a subclass naming where: ScenarioError,
    SspError, FmuError, OutputError). A bad setup raises before its law runs, with ``result = None``. A
    run that fails midway is written up to the failure (CSV, SSD, its summary entry marked
    ``complete: false``), the other laws still run, and then CosimError is raised naming each failed law,
    with ``result`` holding every law's entry. A run stopped by Ctrl-C is written the same way, then
    KeyboardInterrupt is raised. The FMUs' warnings are issued as :class:`~cosim.errors.CosimWarning`."""
    if algorithm not in COMMAND_DELAY:
        raise CosimError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(COMMAND_DELAY)}")
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if stop_time is not None:
        scenario.stop_time = float(stop_time)
    pacing = _pacing(scenario.step_size, realtime, rtf, overrun, rt_scheduling, rt_priority, cpu, stream)
    fmu_dir = ensure_fmus(fmu_dir, fmi)
    out = Path(out)
    entries = {}
    for law in laws or scenario.laws:
        system = build_system(scenario, law, fmu_dir, overrides=overrides, algorithm=algorithm)
        ssd = write_system(system, out / scenario.name / f"{law}.ssd")
        entries[law] = _run_and_write(ssd, out, scenario.name, law, algorithm, progress, controlled_dofs(scenario),
                                      pacing=pacing, stream=stream, signals=signals)
    return _raise_failed(scenario.name, entries)


def run_file(path: str | Path, out: str | Path = "results", algorithm: str | None = None,
             stop_time: float | None = None, progress: bool = True, realtime: bool = False, rtf: float = 1.0,
             overrun: str = "catch-up", rt_scheduling: bool = True, rt_priority: int = DEFAULT_PRIORITY,
             cpu: int | None = None, stream: str | None = None, signals: list[str] | None = None) -> dict:
    """Run a system file (``.ssd``, or ``.ssp`` with its FMUs inside) as it is, under the coupling it
    records unless ``algorithm`` says otherwise (:func:`cosim.master.run_system`); returns {law: summary
    entry}, the law being the ``law`` its controller component runs (``system`` if it has none). Results
    land as ``OUT/<system name>/<law>.csv`` and in ``OUT/summary.json``; failures and real time as
    :func:`run`'s, and so are scheduling and the stream."""
    system = read_ssd(path)
    algorithm = algorithm or system.algorithm or "jacobi"
    pacing = _pacing(system.step_size, realtime, rtf, overrun, rt_scheduling, rt_priority, cpu, stream)
    values = controller_values(system) if any(c.name == "controller" for c in system.components) else {}
    law = LAWS[values["law"]] if values.get("law") in range(len(LAWS)) else "system"
    dofs = [d for d in DOFS if values.get(f"controlled.{d}", d in ("z", "psi"))]
    entry = _run_and_write(Path(path), Path(out), system.name, law, algorithm, progress, dofs, stop_time, pacing,
                           stream, signals)
    return _raise_failed(system.name, {law: entry})


def _pacing(step_size: float, realtime: bool, rtf: float, overrun: str, rt_scheduling: bool, rt_priority: int,
            cpu: int | None, stream: str | None) -> dict | None:
    """The clock's arguments for a paced run (None if not paced), checked, with the stream's address, before
    anything runs."""
    if stream is not None:
        UdpStream(stream).close()  # a bad address, or a host that does not resolve
    if not realtime:
        return None
    scheduling = SchedulingRequest(rt_priority, cpu) if rt_scheduling else None
    pacing = dict(step_size=step_size, rtf=rtf, overrun=overrun, scheduling=scheduling)
    RealTimeClock(**pacing)  # a bad factor or policy
    return pacing


def _run_and_write(ssd: Path, out: Path, name: str, law: str, algorithm: str, progress: bool, dofs,
                   stop_time: float | None = None, pacing: dict | None = None, stream: str | None = None,
                   signals: list[str] | None = None) -> dict:
    """Run the system file ``ssd`` (so what is on disk is what ran), paced by a clock made of ``pacing``
    if given and streamed to ``stream`` if given, write its log as ``OUT/<name>/<law>.csv`` and its summary
    entry; returns the entry, ``complete: false`` after a failure midway. After Ctrl-C everything is
    written, then the interrupt is raised again."""
    system = read_ssd(ssd)
    clock = RealTimeClock(**pacing) if pacing else None
    bar = Progress(f"[{name} {law}]", progress, clock)
    interrupted = None
    with UdpStream(stream, signals) if stream else nullcontext() as live:
        try:
            result = run_system(system, algorithm=algorithm, stop_time=stop_time, progress=bar, clock=clock,
                                stream=live)
        except Interrupted as stop:
            interrupted, result = stop, stop.result
        except CosimError as err:
            if err.result is None:
                raise
            result = err.result
    bar.done(result.complete)
    result.data = analyse(result.data, system)
    ours = {"plant.eta.z", "trajectory.eta_d.z"} <= set(result.data.dtype.names)  # the interface's names
    entry = summarize(result.data, dofs) if len(result.data) > 1 and ours else {}
    entry.update(complete=result.complete, algorithm=algorithm, stop_time=float(result.data["time"][-1]))
    if not result.complete:
        entry["error"] = result.error
    if live is not None:
        entry["stream"] = live.summary()
    if clock is not None:
        from .plots import realtime_figure  # matplotlib only for the runs that draw

        entry["realtime"] = clock.summary()
        timing = write_csv(clock.log(system.start_time), out / name / "realtime" / f"{law}.csv")
        realtime_figure(read_csv(timing), clock.period_ns / 1e9, timing.with_suffix(".png"),
                        f"{name} {law} at {clock.rtf:g} x real time")
    try:
        write_csv(result.data, out / name / f"{law}.csv")
    except OutputError as err:  # no CSV that looks whole; say so where the summary is, if it can be
        entry.update(complete=False, error=str(err))
        try:
            update_summary(out, name, law, entry)
        except OutputError:
            pass
        raise
    update_summary(out, name, law, entry)
    if interrupted is not None:
        raise interrupted
    return entry


def _raise_failed(name: str, entries: dict) -> dict:
    """``entries``, unless a law failed midway: then the CosimError naming each, carrying them all."""
    failed = [f"{name} {law}: {e['error']}" for law, e in entries.items() if not e["complete"]]
    if failed:
        failure = CosimError("; ".join(failed))
        failure.result = entries
        raise failure
    return entries
