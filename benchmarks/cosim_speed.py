"""Speed of the default paper scenario (70 s, RPD, 1,400 communication steps), compiled models against interpreted.

    python benchmarks/cosim_speed.py [--repeat 7] [--fmi 2|3]

Everything below is measured twice in one run, with the FMUs' compiled kernels and with
``AUV_COSIM_PURE_PYTHON=1`` (the interpreted models), and printed side by side with their ratio; then
the step's account for each. It prints, as medians over the repeats with the spread (min..max) as the
machine's noise:
the real-time factor through FMI with our master (after loading); the same models called directly in
one Python loop with no FMI (the FMU classes themselves, constructed in this process); the same SSP
system in libcosim (FMI 2.0 only: libcosim has no FMI 3.0); the time per communication step split
into FMI calls, plant, controller, the sources and master bookkeeping; where each microsecond of a
step goes, per component and FMI call, from one run that times every layer (the master's driver,
the ctypes call into the loader shim, the shim's own work behind it (its copy from the table it shares
with the model for a get or set, its call into the model's Python for a doStep: what pythonfmu's binary
did before), our shell's entry point, the model step's
copies of its inputs and outputs, the model); the time to load and instantiate the FMUs; ours against
libcosim with loading included, each run in a fresh process (FMI 2.0; ours with its cache of extracted FMUs
warm and empty); and the cost of one plant RHS
evaluation, one plant step and one controller sample outside any FMU.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from ctypes import byref
from functools import partial
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.fmi3 import fmi3Boolean, fmi3Float64

from controller.laws import Controller
from cosim.api import ensure_fmus
from cosim.fmu import CACHE_ENV, FmuInstance
from cosim.libcosim import run_with_libcosim
from cosim.master import run_system
from cosim.scenario import build_system, load_scenario, write_system
from cosim.ssp import read_ssd
from fmus.auv_plant_fmu import AuvPlant
from fmus.build import install_kernels
from fmus.disturbance_fmu import Disturbance
from fmus.fmi2 import Fmi2Adapter, Fmi2Slave
from fmus.sta_controller_fmu import StaController
from fmus.trajectory_fmu import Trajectory
from plant.auv import Auv
from plant.native import PURE_PYTHON
from plant.parameters import load_vehicle

MODES = {"compiled": "", "interpreted": "1"}  # the value of AUV_COSIM_PURE_PYTHON

# the FMU classes as their slave scripts compose them, here from the source tree
CLASSES = {name: type(model.__name__, (Fmi2Adapter, model, Fmi2Slave), {})
           for name, model in {"controller": StaController, "plant": AuvPlant, "trajectory": Trajectory,
                               "disturbance": Disturbance}.items()}


def direct_loop(system, timings: dict, time_models: bool = False):
    """The four models, in this process, exchanged as the Jacobi master does: no FMI at all.
    ``time_models`` adds each model's step time to ``timings`` (CPU time: the machine's other processes take none
    of it; and the timers' cost to the loop)."""
    slaves = {}
    for comp in system.components:
        slave = CLASSES[comp.name](instance_name=f"direct_{comp.name}")
        slave.v.update(comp.parameters)
        slave.setup_experiment(system.start_time, system.stop_time, None)
        slave.initialize()
        slaves[comp.name] = slave
    outputs_of = {n: [v.name for v in s.VARIABLES if v.causality == "output"] for n, s in slaves.items()}
    plan = {n: ([], []) for n in slaves}
    for con in system.connections:
        plan[con.end_element][0].append(con.end_connector)
        plan[con.end_element][1].append((con.start_element, outputs_of[con.start_element].index(con.start_connector)))
    h, steps = system.step_size, int(round((system.stop_time - system.start_time) / system.step_size))
    for n in slaves:
        timings[f"step.{n}"] = 0.0
    start, cpu = time.perf_counter(), time.process_time()
    outputs = {n: s.get(outputs_of[n]) for n, s in slaves.items()}
    for k in range(steps):
        for n, s in slaves.items():
            names, sources = plan[n]
            if names:
                s.put(names, [outputs[src][i] for src, i in sources])
        t = system.start_time + k * h
        if time_models:
            for n, s in slaves.items():
                t0 = time.process_time()
                s.step(t, h)
                timings[f"step.{n}"] += time.process_time() - t0
        else:
            for s in slaves.values():
                s.step(t, h)
        outputs = {n: s.get(outputs_of[n]) for n, s in slaves.items()}
    timings["loop"] = time.perf_counter() - start
    timings["cpu"] = time.process_time() - cpu
    return outputs["plant"][outputs_of["plant"].index("eta.z")]


def model_costs(repeat: int) -> dict:
    """Microseconds of CPU time (this process's: the other processes on the machine take none of it), best of
    ``repeat``: one plant RHS evaluation (interpreted in both modes), the plant's RK4 advance over 50 ms (5
    sub-steps) and with no sub-step (what calling it costs), one 50 ms plant step, one controller sample
    (RPD), on a moving state, outside any FMU."""
    vehicle = load_vehicle("leonard")
    auv = Auv(vehicle, eta0=(0.0, 0.0, 0.5, 0.05, 0.03, 0.2), nu0=(0.1, 0.02, 0.03, 0.01, 0.02, 0.03))
    force = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    controller = Controller(law="RPD")
    eta, nu = auv.x[:6], auv.x[6:]
    reference = ([0.0, 0.0, 0.6, 0.0, 0.0, 0.3], [0.0, 0.0, 0.01, 0.0, 0.0, 0.01], [0.0] * 6)
    cases = {
        "plant RHS evaluation (interpreted)": (lambda: auv.derivatives(auv.x, force), 20000),
        "plant RK4 advance, 5 sub-steps": (lambda: auv.advance(auv.x, force, 5, 0.01), 5000),
        "plant RK4 advance, no sub-step (the call)": (lambda: auv.advance(auv.x, force, 0, 0.01), 5000),
        "plant step of 50 ms": (lambda: auv.step(0.05, force), 1000),
        "controller sample": (lambda: controller.update(eta, nu, *reference), 5000),
    }
    return {name: min(timeit.repeat(fn, number=n, repeat=repeat, timer=time.process_time)) / n * 1e6
            for name, (fn, n) in cases.items()}


# -- where each microsecond of a step goes: timers in the master and inside each FMU's Python ----------
# the Python each call enters: the shim steps the model through _shim_step, the runtimes call get/set by name
ENTRY_POINTS = {"doStep": "_shim_step", "getReal": ("get_real", "get_float64"), "setReal": ("set_real", "set_float64")}


def _timer(function, key: str, spent: dict):
    """``function`` adding its seconds and calls to ``spent[key]``."""
    spent[key] = [0.0, 0]

    def timed(*args):
        t = time.perf_counter()
        try:
            return function(*args)
        finally:
            entry = spent[key]
            entry[0] += time.perf_counter() - t
            entry[1] += 1

    return timed


def _timer_cost(n: int = 100_000) -> float:
    """Seconds one timer adds to what encloses it (a timed no-op against a bare one), best of 5."""
    def noop(*args):
        return None

    timed = _timer(noop, "x", {})
    bare = min(timeit.repeat(lambda: noop(1, 2), number=n, repeat=5))
    return max(0.0, (min(timeit.repeat(lambda: timed(1, 2), number=n, repeat=5)) - bare) / n)


def _bundle_classes(system) -> dict:
    """Component name -> (adapter class, model class) of the FMU's bundle imported in this process (the slave
    script's class is redefined at every instantiation; its bases, the bundle's, are not)."""
    classes = {}
    for comp in system.components:
        md = read_model_description(str(system.fmu_path(comp)))
        guid = (md.guid or md.instantiationToken).strip("{}").replace("-", "")
        script = sys.modules[f"{md.coSimulation.modelIdentifier.lower()}_{guid[:12]}_fmu"]
        slave = next(c for c in vars(script).values() if isinstance(c, type) and hasattr(c, "to_xml"))
        classes[comp.name] = slave.__mro__[1], slave.__mro__[2]
    return classes


def _best(fn, n: int = 2000) -> float:
    return min(timeit.repeat(fn, number=n, repeat=5)) / n


def _driver(inst: FmuInstance, inputs: list[str], h: float) -> dict:
    """Seconds per call that the driver's reader, writer and stepper add to the raw call they make (the status
    check, the copy of the values), on ``inst``."""
    api, component = inst._api, inst._slave.component
    outputs = inst.names("output")
    read, row = inst.reader_at(outputs), np.empty(len(outputs))  # as the master reads: into its log's row
    raw_get, get_args = inst._raw_values(api.getter, inst.value_references(outputs))
    driver = {"getReal": _best(lambda: read(row.ctypes.data)) - _best(lambda: raw_get(*get_args))}
    if inputs:
        send, _ = inst.writer_from(inputs)
        raw_set, set_args = inst._raw_values(api.setters["Real"], inst.value_references(inputs))
        driver["setReal"] = _best(send) - _best(lambda: raw_set(*set_args))
    step = inst.stepper(h)
    raw_step = inst._raw("doStep")
    flags = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean()]
    extra = () if inst.fmi == "2" else (*map(byref, flags), byref(fmi3Float64()))
    raw = _best(lambda: raw_step(component, 0.0, h, 1, *extra))
    driver["doStep"] = _best(lambda: step(0.0)) - raw, raw
    return driver


def _shim(inst: FmuInstance) -> float:
    """Seconds of a ctypes call into the loader shim that goes no further, made as the driver makes its calls:
    fmiXSetDebugLogging with logging on and no categories, as the master instantiates."""
    call, component = inst._raw("setDebugLogging"), inst._slave.component
    return _best(lambda: call(component, 1, 0, None), 20_000)


def _probe(system) -> dict:
    """Best of 5, on instances of the system's FMUs made for this: ``ctypes + shim`` (:func:`_shim`) and, per
    component and call kind, ``driver`` (:func:`_driver`)."""
    inputs = {comp.name: [] for comp in system.components}
    for con in system.connections:
        inputs[con.end_element].append(con.end_connector)
    costs: dict = {"driver": {}}
    for comp in system.components:
        with FmuInstance(system.fmu_path(comp), f"probe_{comp.name}", comp.parameters, system.start_time,
                         system.stop_time) as inst:
            if "ctypes + shim" not in costs:
                costs["ctypes + shim"] = _shim(inst)
            costs["driver"][comp.name] = _driver(inst, inputs[comp.name], system.step_size)
    # the stepper's Python is the same for every FMU: taken from the cheapest step, where it stands out of the noise
    step, _ = min((d["doStep"] for d in costs["driver"].values()), key=lambda cost: cost[1])
    for driver in costs["driver"].values():
        driver["doStep"] = step
    return costs


def profiled_run(system) -> dict:
    """One run with the master timing every FMI call and each FMU timing, inside, its entry points (our shell),
    its model's step within them and the step's copies of inputs in and outputs out (``TableSlave.get`` and
    ``put``). Microseconds per step: ``calls[component][kind]`` split into the layers of :data:`LAYERS`, and the
    master's bookkeeping; each layer's figure has the timers it encloses taken out."""
    run_system(system)  # the bundles are imported by the first run
    inside, patched = {}, []

    def patch(cls, method: str, key: str) -> None:
        patched.append((cls, method, vars(cls)[method]))
        setattr(cls, method, _timer(vars(cls)[method], key, inside))

    for name, (adapter, model) in _bundle_classes(system).items():
        table = next(c for c in model.__mro__ if c.__name__ == "TableSlave")
        for kind, methods in ENTRY_POINTS.items():
            for method in (methods,) if isinstance(methods, str) else methods:
                for cls in (adapter, table):
                    if method in vars(cls):
                        patch(cls, method, f"{kind}.{name}")
        patch(model, "step", f"model.{name}")
        patch(table, "get", f"copy in.{name}")
        patch(table, "put", f"copy out.{name}")
    try:
        outside = {}
        run_system(system, timings=outside, time_calls=True)
    finally:
        for cls, method, function in reversed(patched):
            setattr(cls, method, function)
    steps = int(round((system.stop_time - system.start_time) / system.step_size))
    timer, probe = _timer_cost(), _probe(system)
    us = 1e6 / steps

    def seconds(key: str, *nested: str) -> float:
        """What ``inside[key]`` timed, less the timers of ``nested`` keys it encloses, in us per step."""
        total, _ = inside.get(key, (0.0, 0))
        return (total - timer * sum(inside.get(k, (0.0, 0))[1] for k in nested)) * us

    profile: dict = {"calls": {}, "timer": timer * 1e6}
    n_timed = 0  # the master's timers, in its loop
    for name in (c.name for c in system.components):
        rows = {}
        copies = (f"copy in.{name}", f"copy out.{name}")
        for kind in ENTRY_POINTS:
            if f"{kind}.{name}" not in outside:
                continue  # a component with no inputs is never set
            n_timed += steps + (kind == "getReal")
            if kind == "doStep":
                copy = seconds(copies[0]) + seconds(copies[1])
                model = seconds(f"model.{name}", *copies) - copy
                entry = seconds(f"{kind}.{name}", f"model.{name}", *copies)
            else:
                copy = model = 0.0
                entry = seconds(f"{kind}.{name}")
            inner = timer * sum(inside[k][1] for k in (f"{kind}.{name}", f"model.{name}", *copies)
                                if k in inside and (kind == "doStep" or k == f"{kind}.{name}")) * us
            measured = outside[f"{kind}.{name}"] * us - inner
            driver, shim = probe["driver"][name][kind] * 1e6, probe["ctypes + shim"] * 1e6
            rows[kind] = {"call": measured, "driver": driver, "ctypes + shim": shim,
                          "binary": measured - driver - shim - entry,
                          "our shell": entry - model - copy, "copy in/out": copy, "model": model}
        profile["calls"][name] = rows
    calls = sum(v for k, v in outside.items() if "." in k)
    profile["bookkeeping"] = (outside["loop"] - calls - n_timed * timer) * us
    return profile


def median(values):
    return statistics.median(values)


def spread(values, scale=1.0, fmt="{:.3f}"):
    return f"{fmt.format(min(values) * scale)}..{fmt.format(max(values) * scale)}"


LAYERS = ("driver", "ctypes + shim", "binary", "our shell", "copy in/out", "model")


def print_profile(profile: dict) -> None:
    print(f"  where a step goes, microseconds per step, from one run timing every layer (each timer's "
          f"{profile['timer']:.2f} us taken out):")
    print(f"    {'component':<12}{'call':<9}{'total':>8}" + "".join(f"{layer:>17}" for layer in LAYERS))
    totals = dict.fromkeys(("call",) + LAYERS, 0.0)
    for name, rows in profile["calls"].items():
        for kind, row in rows.items():
            print(f"    {name:<12}{kind:<9}{row['call']:>8.1f}" + "".join(f"{row[layer]:>17.1f}" for layer in LAYERS))
            for key in totals:
                totals[key] += row[key]
    print(f"    {'all':<12}{'':<9}{totals['call']:>8.1f}" + "".join(f"{totals[layer]:>17.1f}" for layer in LAYERS))
    print(f"    master bookkeeping (exchange, logging, timers' calls): {profile['bookkeeping']:.1f}")


def fresh_runs(ssd: Path, repeat: int) -> dict[str, list[dict]]:
    """``load`` and ``loop`` seconds of our master and of libcosim on ``ssd``, each run in a fresh process (this
    script with ``--one``, with this process's AUV_COSIM_PURE_PYTHON), alternately: what a run pays that nothing
    before it in its process has loaded. Ours twice: with the machine's cache of extracted FMUs (cosim/fmu.py)
    as any run after the first finds it, and with an empty one, as the first run of these FMUs on a machine
    (libcosim extracts every time)."""
    runs: dict[str, list[dict]] = {"ours": [], "ours, cache empty": [], "libcosim": []}
    for _ in range(repeat):
        for engine in runs:
            with tempfile.TemporaryDirectory() as empty:
                env = {**os.environ, CACHE_ENV: empty} if engine == "ours, cache empty" else dict(os.environ)
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                done = subprocess.run([sys.executable, __file__, "--one", engine.split(",")[0], str(ssd)],
                                      capture_output=True, text=True, check=True, env=env)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
            runs[engine].append({**json.loads(done.stdout.splitlines()[-1]),  # the process's CPU, start to exit
                                 "cpu": after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime})
    return runs


def one_run(engine: str, ssd: str) -> None:
    """Print, as JSON, the timings of one run of ``ssd`` by ``engine`` (``ours`` or ``libcosim``)."""
    timings: dict = {}
    if engine == "ours":
        marks, cpu = [], time.process_time()
        run_system(read_ssd(ssd), timings=timings, progress=partial(_mark, marks))
        timings["load cpu"] = marks[0] - cpu  # loading and instantiating, and the first step
    else:
        run_with_libcosim(ssd, read_ssd(ssd).stop_time, timings=timings)
    print(json.dumps(timings))


NAMES = ("controller", "plant", "trajectory", "disturbance")


def _mark(marks: list, now: float, end: float) -> None:
    """The master's progress callback, after each step: the CPU time then."""
    marks.append(time.process_time())

KINDS = ("doStep", "getReal", "setReal")  # the master's names, for either FMI version


def measure(ssd: Path, fmi: int, repeat: int, mode: str) -> dict:
    """Every figure of one mode (MODES), in seconds per run or microseconds per step."""
    os.environ[PURE_PYTHON] = MODES[mode]  # read by every model as it is initialised
    system = read_ssd(ssd)
    steps = int(round(system.stop_time / system.step_size))
    # untimed runs give the loop times; runs that time every call and model give the split
    ours, direct, ours_split, direct_split, theirs = [], [], [], [], []
    for _ in range(repeat):
        for timed, runs in ((False, ours), (True, ours_split)):
            t, marks = {}, []
            result = run_system(system, timings=t, time_calls=timed, progress=partial(_mark, marks))
            t["cpu"] = (marks[-1] - marks[0]) * steps / (steps - 1)  # the loop's CPU time, from step 1 to the last
            runs.append(t)
        for timed, runs in ((False, direct), (True, direct_split)):
            d = {}
            z = direct_loop(system, d, time_models=timed)
            runs.append(d)
            assert z == result.data["plant.eta.z"][-1], "the direct loop must compute what the FMUs compute"
    for _ in range(max(3, repeat // 2) if fmi == 2 else 0):
        t, cpu = {}, time.process_time()
        run_with_libcosim(ssd, system.stop_time, timings=t)
        t["cpu"] = time.process_time() - cpu  # loading included
        theirs.append(t)
    us = 1e6 / steps

    def fmi_calls(t, n):
        return sum(t.get(f"{k}.{n}", 0.0) for k in KINDS)

    model = {n: median([d[f"step.{n}"] for d in direct_split]) * us for n in NAMES}
    out = {
        "steps": steps, "z": float(result.data["plant.eta.z"][-1]),
        "ours": [t["loop"] for t in ours], "direct": [d["loop"] for d in direct],
        "libcosim": [t["loop"] for t in theirs], "ours cpu": [t["cpu"] for t in ours],
        "direct cpu": [d["cpu"] for d in direct], "libcosim cpu": [t["cpu"] for t in theirs],
        "load": [t["load"] for t in ours], "libcosim load": [t["load"] for t in theirs],
        "model": model, "models": sum(model.values()),
        "calls": {n: median([fmi_calls(t, n) for t in ours_split]) * us for n in NAMES},
        "fmi total": median([sum(fmi_calls(t, n) for n in NAMES) for t in ours_split]) * us,
        "bookkeeping": median([t["loop"] - sum(fmi_calls(t, n) for n in NAMES) for t in ours_split]) * us,
        "timed loop": median([t["loop"] for t in ours_split]) * us,
        "profile": profiled_run(system),
        "fresh": fresh_runs(ssd, max(3, repeat // 2)) if fmi == 2 else {},
        "alone": model_costs(repeat),
    }
    out["step"] = min(out["ours cpu"]) * us  # CPU time of the untimed loop, best of the repeats
    out["fmi and master"] = out["step"] - out["models"]  # everything a step costs but the models' own work
    return out


def row(label: str, values: list, fmt: str = "{:.3f}", ratio: bool = True) -> None:
    """One line of the side-by-side table: compiled, interpreted, interpreted / compiled."""
    a, b = values
    cells = "".join(f"{fmt.format(v):>14}" for v in values)
    print(f"  {label:<62}{cells}" + (f"{b / a:>12.2f}" if ratio and a else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version of the FMUs")
    parser.add_argument("--one", nargs=2, metavar=("ENGINE", "SSD"), help=argparse.SUPPRESS)  # for fresh_runs
    args = parser.parse_args()
    if args.one:
        one_run(*args.one)
        return
    # the direct loop runs the models from the source tree, so their kernels go beside them for the run, and
    # away after it: nothing checks an installed kernel against later edits of the models it was made from
    kernels = install_kernels()
    try:
        scenario = load_scenario("s1_nominal")
        with tempfile.TemporaryDirectory() as tmp:
            ssd = write_system(build_system(scenario, "RPD", ensure_fmus(fmi=args.fmi)),
                               Path(tmp) / "SystemStructure.ssd")
            m = {mode: measure(ssd, args.fmi, args.repeat, mode) for mode in MODES}
    finally:
        for path in kernels:
            path.unlink(missing_ok=True)
    os.environ.pop(PURE_PYTHON)
    c, i = m["compiled"], m["interpreted"]
    assert c["z"] == i["z"], "compiled and interpreted models must give the same numbers"
    steps = c["steps"]
    fresh = len(c["fresh"].get("ours", []))
    print(f"FMI {args.fmi}.0, {steps} steps of 70 s; medians of {args.repeat} (fresh processes: {fresh}), seconds "
          "unless said")
    print(f"  {'':<62}{'compiled':>14}{'interpreted':>14}{'ratio':>12}")
    row("real-time factor through FMI, our master", [70.0 / median(x["ours"]) for x in (c, i)], "{:.1f}")
    row("our master through FMI, after loading", [median(x["ours"]) for x in (c, i)])
    row("the same models in one Python loop, no FMI (direct)", [median(x["direct"]) for x in (c, i)])
    row("FMI / direct", [median(x["ours"]) / median(x["direct"]) for x in (c, i)], "{:.2f}", False)
    if c["libcosim"]:
        row("libcosim, after loading (observer logging every real output)", [median(x["libcosim"]) for x in (c, i)])
        row("ours / libcosim after loading (medians)", [median(x["ours"]) / median(x["libcosim"]) for x in (c, i)],
            "{:.2f}", False)
        row("ours / libcosim after loading (best of each)", [min(x["ours"]) / min(x["libcosim"]) for x in (c, i)],
            "{:.2f}", False)
        row("direct / libcosim: a master that cost nothing beyond the models",
            [median(x["direct"]) / median(x["libcosim"]) for x in (c, i)], "{:.2f}", False)
    if c["fresh"]:
        for x in (c, i):
            x["total"] = {e: [t["load"] + t["loop"] for t in runs] for e, runs in x["fresh"].items()}
        row("fresh process, ours: load + loop (best)", [min(x["total"]["ours"]) for x in (c, i)])
        row("fresh process, libcosim: load + loop (best)", [min(x["total"]["libcosim"]) for x in (c, i)])
        for ours in ("ours", "ours, cache empty"):
            row(f"{ours} / libcosim with loading (best of each, alternated)",
                [min(x["total"][ours]) / min(x["total"]["libcosim"]) for x in (c, i)], "{:.2f}", False)
            row(f"{ours} / libcosim with loading (medians)",
                [median(x["total"][ours]) / median(x["total"]["libcosim"]) for x in (c, i)], "{:.2f}", False)
        for ours in ("ours", "ours, cache empty"):
            row(f"fresh load of the four FMUs, {ours} (median)",
                [median([t["load"] for t in x["fresh"][ours]]) for x in (c, i)])
        row("fresh load of the four FMUs, libcosim (median)",
            [median([t["load"] for t in x["fresh"]["libcosim"]]) for x in (c, i)])
        row("fresh load of the four FMUs and the first step, ours, CPU (best)",
            [min(t["load cpu"] for t in x["fresh"]["ours"]) for x in (c, i)])
    row("load and instantiate the four FMUs, in a warm process", [median(x["load"]) for x in (c, i)])
    print("  CPU seconds (this process's or the run's own: the machine's other load takes none of it), best of each:")
    row("our master through FMI, the loop", [min(x["ours cpu"]) for x in (c, i)])
    row("direct loop, no FMI", [min(x["direct cpu"]) for x in (c, i)])
    row("FMI / direct", [min(x["ours cpu"]) / min(x["direct cpu"]) for x in (c, i)], "{:.2f}", False)
    if c["libcosim"]:
        row("libcosim, loading included (warm process)", [min(x["libcosim cpu"]) for x in (c, i)])
    if c["fresh"]:
        row("fresh process, ours: start to exit", [min(t["cpu"] for t in x["fresh"]["ours"]) for x in (c, i)])
        row("fresh process, libcosim: start to exit", [min(t["cpu"] for t in x["fresh"]["libcosim"]) for x in (c, i)])
        row("ours / libcosim, fresh processes (CPU, best of each)",
            [min(t["cpu"] for t in x["fresh"]["ours"]) / min(t["cpu"] for t in x["fresh"]["libcosim"])
             for x in (c, i)], "{:.2f}", False)
    print("  per communication step, microseconds of CPU time:")
    row("the whole step through FMI, untimed (best of the repeats)", [x["step"] for x in (c, i)], "{:.1f}")
    row("the models' own work (direct loop, each model timed, median)", [x["models"] for x in (c, i)], "{:.1f}")
    for n in NAMES:
        row(f"  {n}", [x["model"][n] for x in (c, i)], "{:.1f}")
    row("FMI path and master: the step less the models", [x["fmi and master"] for x in (c, i)], "{:.1f}")
    if min(x["fmi and master"] for x in (c, i)) < 0.0:
        print("    (below zero: the models timed one by one in the loop cost more than the untimed step, the timers "
              "and the caches the loop's own exchange empties; FMI / direct, above, is then the measure of that cost)")
    row("  FMI calls less the models' work (timed run, wall time)", [x["fmi total"] - x["models"] for x in (c, i)],
        "{:.1f}")
    row("  master bookkeeping: exchange, logging (timed run, wall time)", [x["bookkeeping"] for x in (c, i)], "{:.1f}")
    row("models' share of the step", [x["models"] / x["step"] for x in (c, i)], "{:.2f}", False)
    print(f"  the models' work per step, interpreted / compiled: {i['models'] / c['models']:.1f}x lower compiled; "
          f"the FMI path and master, compiled against interpreted: {c['fmi and master']:.1f} against "
          f"{i['fmi and master']:.1f} us")
    print("  the models alone, no FMU, microseconds of CPU time (best of the repeats):")
    for name in c["alone"]:
        row(f"  {name}", [x["alone"][name] for x in (c, i)], "{:.1f}")
    for mode, x in m.items():
        print(f"{mode} models:")
        print_profile(x["profile"])


if __name__ == "__main__":
    main()
