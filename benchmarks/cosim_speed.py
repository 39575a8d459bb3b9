"""Speed of the default paper scenario (70 s, RPD, 1,400 communication steps).

    python benchmarks/cosim_speed.py [--repeat 7] [--fmi 2|3]

Prints, as medians over the repeats with the spread (min..max) as the machine's noise:
the real-time factor through FMI with our master (after loading); the same models called directly in
one Python loop with no FMI (the FMU classes themselves, constructed in this process); the same SSP
system in libcosim (FMI 2.0 only: libcosim has no FMI 3.0); the time per communication step split
into FMI calls, plant, controller, the sources and master bookkeeping; the time to load and
instantiate the FMUs; and the cost of one plant RHS evaluation, one plant step and one controller
sample outside any FMU.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import timeit
from pathlib import Path

from controller.laws import Controller
from cosim.api import ensure_fmus
from cosim.libcosim import run_with_libcosim
from cosim.master import run_system
from cosim.scenario import build_system, load_scenario, write_system
from cosim.ssp import read_ssd
from fmus.auv_plant_fmu import AuvPlant
from fmus.disturbance_fmu import Disturbance
from fmus.fmi2 import Fmi2Adapter, Fmi2Slave
from fmus.sta_controller_fmu import StaController
from fmus.trajectory_fmu import Trajectory
from plant.auv import Auv
from plant.parameters import load_vehicle

# the FMU classes as their slave scripts compose them, here from the source tree
CLASSES = {name: type(model.__name__, (Fmi2Adapter, model, Fmi2Slave), {})
           for name, model in {"controller": StaController, "plant": AuvPlant, "trajectory": Trajectory,
                               "disturbance": Disturbance}.items()}


def direct_loop(system, timings: dict, time_models: bool = False):
    """The four models, in this process, exchanged as the Jacobi master does: no FMI at all.
    ``time_models`` adds each model's step time to ``timings`` (and the timers' cost to the loop)."""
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
    start = time.perf_counter()
    outputs = {n: s.get(outputs_of[n]) for n, s in slaves.items()}
    for k in range(steps):
        for n, s in slaves.items():
            names, sources = plan[n]
            if names:
                s.put(names, [outputs[src][i] for src, i in sources])
        t = system.start_time + k * h
        if time_models:
            for n, s in slaves.items():
                t0 = time.perf_counter()
                s.step(t, h)
                timings[f"step.{n}"] += time.perf_counter() - t0
        else:
            for s in slaves.values():
                s.step(t, h)
        outputs = {n: s.get(outputs_of[n]) for n, s in slaves.items()}
    timings["loop"] = time.perf_counter() - start
    return outputs["plant"][outputs_of["plant"].index("eta.z")]


def model_costs(repeat: int) -> dict:
    """Microseconds, best of ``repeat``: one plant RHS evaluation, one 50 ms plant step (10 ms RK4),
    one controller sample (RPD), on a moving state, outside any FMU."""
    vehicle = load_vehicle("leonard")
    auv = Auv(vehicle, eta0=(0.0, 0.0, 0.5, 0.05, 0.03, 0.2), nu0=(0.1, 0.02, 0.03, 0.01, 0.02, 0.03))
    force = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    controller = Controller(law="RPD")
    eta, nu = auv.x[:6], auv.x[6:]
    reference = ([0.0, 0.0, 0.6, 0.0, 0.0, 0.3], [0.0, 0.0, 0.01, 0.0, 0.0, 0.01], [0.0] * 6)
    cases = {
        "plant RHS evaluation": (lambda: auv.derivatives(auv.x, force), 20000),
        "plant step of 50 ms": (lambda: auv.step(0.05, force), 1000),
        "controller sample": (lambda: controller.update(eta, nu, *reference), 5000),
    }
    return {name: min(timeit.repeat(fn, number=n, repeat=repeat)) / n * 1e6 for name, (fn, n) in cases.items()}


def median(values):
    return statistics.median(values)


def spread(values, scale=1.0, fmt="{:.3f}"):
    return f"{fmt.format(min(values) * scale)}..{fmt.format(max(values) * scale)}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version of the FMUs")
    args = parser.parse_args()
    scenario = load_scenario("s1_nominal")
    with tempfile.TemporaryDirectory() as tmp:
        ssd = write_system(build_system(scenario, "RPD", ensure_fmus(fmi=args.fmi)), Path(tmp) / "SystemStructure.ssd")
        system = read_ssd(ssd)
        steps = int(round(system.stop_time / system.step_size))
        # untimed runs give the loop times; runs that time every call and model give the split
        ours, direct, ours_split, direct_split, theirs = [], [], [], [], []
        for _ in range(args.repeat):
            for timed, runs in ((False, ours), (True, ours_split)):
                t = {}
                result = run_system(system, timings=t, time_calls=timed)
                runs.append(t)
            for timed, runs in ((False, direct), (True, direct_split)):
                d = {}
                z = direct_loop(system, d, time_models=timed)
                runs.append(d)
                assert z == result.data["plant.eta.z"][-1], "the direct loop must compute what the FMUs compute"
        for _ in range(max(2, args.repeat // 2) if args.fmi == 2 else 0):
            t = {}
            run_with_libcosim(ssd, system.stop_time, timings=t)
            theirs.append(t)

    loop = [t["loop"] for t in ours]
    rtf = system.stop_time / median(loop)
    print(f"real-time factor: {rtf:.1f} (FMI {args.fmi}.0)")
    print(f"  through FMI, our master (Jacobi): 70 s simulated in {median(loop):.3f} s of wall time after loading "
          f"(median of {len(loop)}, spread {spread(loop)} s)")
    dl = [d["loop"] for d in direct]
    print(f"  the same models in one Python loop, no FMI: {median(dl):.3f} s (spread {spread(dl)} s); "
          f"FMI / direct = {median(loop) / median(dl):.2f}")
    ll = [t["loop"] for t in theirs]
    if ll:
        print(f"  the same SSP system in libcosim: {median(ll):.3f} s (spread {spread(ll)} s); "
              f"ours / libcosim = {median(loop) / median(ll):.2f}")
    us = 1e6 / steps
    names = ["controller", "plant", "trajectory", "disturbance"]
    model = {n: median([d[f"step.{n}"] for d in direct_split]) for n in names}
    kinds = ("doStep", "getReal", "setReal")  # the master's names, for either FMI version

    def fmi(t, n):
        return sum(t.get(f"{k}.{n}", 0.0) for k in kinds)

    calls = {n: median([fmi(t, n) for t in ours_split]) for n in names}
    fmi_total = median([sum(fmi(t, n) for n in names) for t in ours_split])
    bookkeeping = median([t["loop"] - sum(fmi(t, n) for n in names) for t in ours_split])
    print(f"  per communication step ({steps} steps), microseconds, from runs that time every call "
          f"(their loop: {median([t['loop'] for t in ours_split]) * us:.1f}):")
    print(f"    FMI calls, excluding the models' own work: {(fmi_total - sum(model.values())) * us:.1f}")
    for n in names:
        print(f"    {n}: model {model[n] * us:.1f} (its FMI calls in total: {calls[n] * us:.1f})")
    print(f"    master bookkeeping (exchange, logging): {bookkeeping * us:.1f}")
    print(f"    total through FMI, untimed: {median(loop) * us:.1f}")
    print(f"  load and instantiate the four FMUs: ours {median([t['load'] for t in ours]):.3f} s"
          + (f", libcosim {median([t['load'] for t in theirs]):.3f} s" if theirs else ""))
    print(f"  the models alone, no FMU, microseconds (best of {args.repeat}):")
    for name, us_per_call in model_costs(args.repeat).items():
        print(f"    {name}: {us_per_call:.1f}")


if __name__ == "__main__":
    main()
