"""The fixed-step co-simulation master over fmpy's FMI 2.0 and 3.0 co-simulation APIs (mixed freely).

At each communication point t_k the master reads every component's outputs (and logs them), then:

* ``jacobi`` (default): sets every input from the outputs at t_k, then steps all components from
  t_k to t_k+1. Each component sees the others' outputs of the same instant, so a controller whose
  outputs are computed inside doStep reaches the plant one step later: a 50 ms transport delay.
* ``gauss-seidel``: steps the components one after the other in the order the system file lists
  them, each taking the newest outputs of those already stepped. With the controller before the
  plant the command computed from the measurement at t_k acts during [t_k, t_k+1]: this is the
  paper's real-time loop (read sensors, compute, send, within one sample).
"""

from __future__ import annotations

import math
import signal
import threading
import time
import warnings
from collections.abc import Callable
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field

import numpy as np

from .clock import RealTimeClock
from .errors import CosimError, CosimWarning
from .fmu import FmuError, FmuInstance, file_key, kind
from .ssp import SspError, System
from .stream import UdpStream

ALGORITHMS = ("jacobi", "gauss-seidel")
# samples between a controller's command and its acting on the plant, under each algorithm with the
# controller listed before the plant (the StaController's parameter 'delay')
COMMAND_DELAY = {"jacobi": 1, "gauss-seidel": 0}
# what `auv-cosim run` and `paper` (cosim.api.run, cosim.paper.reproduce) couple by: the loop the paper ran
# (read, compute, send within one sample), so one run reproduces a table's cell. A system file of its own
# runs under the coupling it records, else Jacobi (what libcosim and ecos run).
DEFAULT_ALGORITHM = "gauss-seidel"


@dataclass
class Result:
    """What :func:`run_system` ran: a dataclass, not an array.

    ``data`` is the log, a numpy structured array with one row per communication point (the start
    included) and named columns: ``time``, then every output of every component as
    ``<component>.<variable>`` (``data["plant.eta.z"]``); ``columns`` lists the output columns in that
    order. ``complete`` is False only on the Result a :class:`CosimError` carries (``err.result``) when the
    run failed midway; ``error`` then says why and where, and ``data`` ends at the last step that
    succeeded. ``warnings`` holds the distinct warnings the FMUs logged, each prefixed with its
    component (they are also issued as :class:`~cosim.errors.CosimWarning`). ``system_name``,
    ``algorithm`` and ``step_size`` say what ran.
    """

    data: np.ndarray
    complete: bool = True
    error: str | None = None
    system_name: str = ""
    algorithm: str = "jacobi"
    step_size: float = 0.05
    columns: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, taken at the end of a step: ``result`` holds the log up to that step (``complete`` false)."""

    def __init__(self, result: Result):
        super().__init__(result.error)
        self.result = result


# ecos's scheme for a component it runs in a process of its own or on another host (cosim/ecos.py)
PROXY_SCHEME = "proxyfmu://"


def _check_connections(system: System, instances: dict[str, FmuInstance]) -> None:
    for con in system.connections:
        start = instances[con.start_element].variables.get(con.start_connector)
        end = instances[con.end_element].variables.get(con.end_connector)
        where = f"connection {con.start_element}.{con.start_connector} -> {con.end_element}.{con.end_connector}"
        if start is None:
            raise SspError(f"{where}: {con.start_element} has no variable {con.start_connector!r}")
        if end is None:
            raise SspError(f"{where}: {con.end_element} has no variable {con.end_connector!r}")
        if start.causality != "output":
            raise SspError(f"{where}: the start {con.start_connector!r} is an {start.causality}, not an output")
        if end.causality != "input":
            raise SspError(f"{where}: the end {con.end_connector!r} is an {end.causality}, not an input")
        if kind(start) != "Real" or kind(end) != "Real":
            raise SspError(f"{where}: only Real connections are supported ({start.type} -> {end.type})")


def run_system(
    system: System,
    algorithm: str | None = None,
    stop_time: float | None = None,
    progress: Callable[[float, float], None] | None = None,
    timings: dict | None = None,
    time_calls: bool = False,
    reuse: dict | None = None,
    clock: RealTimeClock | None = None,
    stream: UdpStream | None = None,
) -> Result:
    """Run ``system`` from its start to ``stop_time`` (default: its default experiment) and return its
    :class:`Result`. Every failure raises :class:`CosimError` (see :mod:`cosim.errors`): before the
    loop with ``result = None``, in the loop with the Result up to the failure. What the FMUs logged as
    warnings is issued as :class:`~cosim.errors.CosimWarning`, once per distinct text and run.

    ``timings``, if given, receives seconds spent loading (``load``) and in the loop (``loop``); with
    ``time_calls`` also in each FMI call kind per component (``doStep.plant``, ``getReal.plant`` ...),
    for benchmarks; timing every call slows the loop by a few percent. ``clock`` paces the loop in real
    time and records its timing (:class:`cosim.clock.RealTimeClock`, made with the system's step size), the
    loop running under the scheduling the clock asks for. ``stream`` sends the initial point and each step as
    it is logged (:class:`cosim.stream.UdpStream`, its signals chosen from the log's columns before the loop).
    Ctrl-C stops the run at the end of a step and raises :class:`Interrupted` with the log so far.

    ``algorithm`` defaults to the coupling the system file records (Jacobi if it records none). Run
    under the other one, the controller's ``delay`` binding is one sample off: that is warned of.

    ``reuse``, a dict the caller keeps from run to run, holds the instances a run that completed leaves
    behind, by component and FMU file; the next run resets each (fmi2Reset / fmi3Reset, which every
    FMU must support) and parameterises it again instead of instantiating it anew. A run that fails
    frees its instances."""
    chosen, algorithm = algorithm, algorithm or system.algorithm or "jacobi"
    if algorithm not in ALGORITHMS:
        raise CosimError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    for comp in system.components:
        if comp.source.startswith(PROXY_SCHEME):
            raise CosimError(f"component {comp.name!r} is an ecos proxy ({comp.source}): this master runs "
                             "every FMU in its own process; run this system file with ecos (docs/realtime.md, "
                             "'Components on other machines')")
    if clock is not None and clock.step_size != system.step_size:
        raise CosimError(f"the clock paces steps of {clock.step_size!r} s; the system's step is "
                         f"{system.step_size!r} s")
    if chosen and system.algorithm and chosen != system.algorithm:
        warnings.warn(f"system {system.name!r} was written for {system.algorithm} (its controller's delay "
                      f"assumes it) but runs under {chosen}: the observer is one sample off", CosimWarning,
                      stacklevel=2)
    h = system.step_size
    t0 = system.start_time
    t_end = system.stop_time if stop_time is None else stop_time
    if not (h > 0 and math.isfinite(h)):
        raise CosimError(f"step size {h!r} must be > 0")
    if not t_end > t0:
        raise CosimError(f"stop time {t_end!r} must be after the start time {t0!r}")
    steps = int(round((t_end - t0) / h))

    instances: dict[str, FmuInstance] = {}
    kept = False
    with _deferred_interrupt() as interrupted:  # loading and closing run the FMUs' Python too
        try:
            start = time.perf_counter()
            for comp in system.components:
                path = system.fmu_path(comp)
                held = reuse.pop((comp.name, file_key(path)), None) if reuse is not None else None
                if held is not None:
                    instances[comp.name] = held
                    held.reset(comp.parameters, t0, t_end)
                else:
                    instances[comp.name] = FmuInstance(path, comp.name, comp.parameters, t0, t_end)
            _check_connections(system, instances)
            changes = _scheduled(system, instances, h, t0, steps)
            if timings is not None:
                timings["load"] = time.perf_counter() - start
            start = time.perf_counter()
            with clock.running() if clock is not None else nullcontext():
                result = _loop(system, instances, algorithm, h, t0, steps, progress, timings if time_calls else None,
                               interrupted, changes, clock, stream)
            if timings is not None:
                timings["loop"] = time.perf_counter() - start
            if interrupted[0]:
                raise Interrupted(result)
            if reuse is not None and result.complete:
                reuse.update(((name, file_key(inst.path)), inst) for name, inst in instances.items())
                kept = True
        finally:
            logged = [text for inst in instances.values() for text in inst.logged_warnings()]
            if not kept:
                for inst in instances.values():
                    inst.close()
            for text in logged:
                warnings.warn(text, CosimWarning, stacklevel=2)
    result.warnings = logged
    if not result.complete:
        failure = CosimError(result.error)
        failure.result = result
        raise failure
    return result


def _scheduled(system: System, instances: dict[str, FmuInstance], h: float, t0: float, steps: int) -> dict:
    """The system's changes by the step before which they are set: the first communication point at or
    after their time. Each must set tunable parameters, at a time within the run."""
    changes: dict[int, list] = {}
    for change in system.changes:
        inst = instances[change.component]
        where = f"system {system.name!r}: change at t = {change.at!r} s"
        for name in change.parameters:
            var = inst.variable(name)
            if var.causality != "parameter" or var.variability != "tunable":
                raise SspError(f"{where}: {change.component}.{name} is not a tunable parameter of {inst.path.name} "
                               f"(causality {var.causality}, variability {var.variability}): it can only be set "
                               "before the run")
        k = math.ceil((change.at - t0) / h - 1e-9)
        if not 0 <= k < steps:
            raise SspError(f"{where}: the run steps from {t0!r} s to {t0 + steps * h!r} s")
        changes.setdefault(k, []).append((inst, change.parameters))
    return changes


def _timed(call, key: str, timings: dict):
    timings[key] = 0.0

    def timed(*args):
        t = time.perf_counter()
        try:
            return call(*args)
        finally:
            timings[key] += time.perf_counter() - t

    return timed


@contextmanager
def _deferred_interrupt():
    """Ctrl-C during a run is taken between steps, not inside an FMU: there, our FMUs' Python would catch
    it as a failure of the call (nothing may cross FMI) and the interrupt would be lost. Measured: of 40
    interrupts sent while the FMUs loaded, 2 became a failed run ("enterInitializationMode failed", a
    half-imported bundle) before loading was deferred too."""
    flag = [False]
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        flag[0] = True

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)
    if flag[0]:
        raise KeyboardInterrupt


def _loop(system, instances, algorithm, h, t0, steps, progress, timings, interrupted, changes,
          clock: RealTimeClock | None = None, stream: UdpStream | None = None) -> Result:
    order = [c.name for c in system.components]
    out_names = {n: instances[n].names("output") for n in order}
    columns = [f"{n}.{v}" for n in order for v in out_names[n]]
    position = {name: i for i, name in enumerate(columns)}  # index of each output in a step's flat row
    bounds = np.cumsum([0] + [len(out_names[n]) for n in order]).tolist()
    # the log: a row per communication point, its time then every output; the FMUs write their outputs into it
    width = 1 + len(columns)
    log = np.empty((steps + 1, width))
    log[:, 0] = t0 + h * np.arange(steps + 1)
    times = log[:, 0].tolist()
    base, stride = log.ctypes.data, width * log.itemsize
    at = {n: (1 + bounds[i]) * log.itemsize for i, n in enumerate(order)}  # a component's place in a row
    # what each component reads from a row, and how (linear transformations): gathered into its input buffer
    sources = {n: [] for n in order}
    for con in system.connections:
        sources[con.end_element].append((con.end_connector, 1 + position[f"{con.start_element}.{con.start_connector}"],
                                         con.factor, con.offset))
    send_inputs, inputs = {}, {}
    for n, src in sources.items():
        if src:
            send_inputs[n], values = instances[n].writer_from([s[0] for s in src])
            linear = not all(f == 1.0 and o == 0.0 for _, _, f, o in src)
            inputs[n] = (values, np.array([i for _, i, _, _ in src]),
                         (np.array([f for *_, f, _ in src]), np.array([o for *_, o in src])) if linear else None)
    read = {n: instances[n].reader_at(out_names[n]) for n in order}
    step = {n: instances[n].stepper(h) for n in order}
    send = None
    if stream is not None:
        stream.bind(columns)
        send = _timed(stream.send, "stream", clock.spent) if clock is not None else stream.send
    if timings is not None:
        read = {n: _timed(f, f"getReal.{n}", timings) for n, f in read.items()}
        send_inputs = {n: _timed(f, f"setReal.{n}", timings) for n, f in send_inputs.items()}
        step = {n: _timed(f, f"doStep.{n}", timings) for n, f in step.items()}
    if clock is not None:  # each component's calls, summed per step
        read = {n: _timed(f, n, clock.spent) for n, f in read.items()}
        send_inputs = {n: _timed(f, n, clock.spent) for n, f in send_inputs.items()}
        step = {n: _timed(f, n, clock.spent) for n, f in step.items()}
    receivers = [n for n in order if n in inputs]
    readers = [(read[n], at[n]) for n in order]

    def set_inputs(n: str, row: np.ndarray) -> None:
        """Component n's inputs from a row of the log: the outputs they connect to, times factor plus offset."""
        values, index, linear = inputs[n]
        row.take(index, out=values)
        if linear is not None:
            np.multiply(values, linear[0], out=values)
            np.add(values, linear[1], out=values)
        send_inputs[n]()

    done, error = 0, None  # rows of the log complete
    try:
        for r, offset in readers:
            r(base + offset)
        done = 1
        if send is not None:
            send(times[0], log[0, 1:].tolist())
        for k in range(steps):
            if clock is not None:
                clock.tick(k)
            t = times[k]
            for inst, values in changes.get(k, ()):  # between steps: they act from this step on
                inst.time = t
                inst.set_parameters(values)
            row, next_at = log[k + 1], base + (k + 1) * stride
            if algorithm == "jacobi":
                previous = log[k]
                for n in receivers:
                    set_inputs(n, previous)
                for n in order:
                    step[n](t)
                for r, offset in readers:
                    r(next_at + offset)
            else:  # the newest outputs of the components stepped so far
                row[1:] = log[k, 1:]
                for n in order:
                    if n in inputs:
                        set_inputs(n, row)
                    step[n](t)
                    read[n](next_at + at[n])
            done = k + 2
            if send is not None:
                send(times[k + 1], row[1:].tolist())
            if progress is not None:
                progress(times[k + 1], times[-1])
            if interrupted[0]:
                error = f"interrupted (Ctrl-C) at t = {times[k + 1]:.2f} s"
                break
    except FmuError as err:
        error = str(err)
    if clock is not None:
        clock.stop()
    # every column is f8: the structured log is a view of the rows complete (none: a failure at the first read)
    data = log[:done].view([("time", "f8")] + [(c, "f8") for c in columns]).reshape(done)
    return Result(data, error is None, error, system.name, algorithm, h, columns)
