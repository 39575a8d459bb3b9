"""Real time side by side: the same 70 s of scenario 2 (RPD) at real-time factor 1 in our master (cosim/clock.py),
with and without the real-time scheduling it asks for (cosim/scheduling.py), libcosim
(``real_time_simulation_enabled``, target 1.0) and ecos (``EcosSimulationRunner.set_real_time_factor(1.0)``).

    python benchmarks/realtime.py [--stop 70] [--load N]

``--load N`` runs N CPU-bound processes beside each engine's run (the loaded mode: on a 2-core machine, two
keep both cores busy). Each spins for a bounded time of its own and is ended by its PID when the engine's run
is over. Under SCHED_FIFO our loop preempts them (and every other ordinary process on the machine), so its
figures hold whatever else runs; the other runs share the cores with the load and with whatever else runs.

Every engine runs the same SSD with one more component, a pythonfmu probe that stamps the monotonic clock
when it is stepped (first in the list, so before the others' work). Each runs in a fresh process of its own,
one after the other. From the stamps, against the schedule ``first stamp + k h``:

* drift: the last stamp's offset from the schedule (how far simulated time and the wall clock parted);
* lateness: each step's offset from the schedule, p99 and max of its size (an engine that runs ahead is
  off its schedule as much as one that runs behind), and the most a step ran ahead;
* the same around the engine's median offset (libcosim runs its first two steps back to back and then
  stays a step ahead: a constant offset, apart from which it may keep time well);
* overruns: steps that started a whole period or more late;
* CPU: the engine process's CPU time over its run (loading included: a few tenths of a second), in % of one
  core.

Our master's own record (summary.json's ``realtime``) is printed beside it, with the scheduling it ran under
and whether its results are bit for bit those of the same system run free (no clock), and first the pacing
alone, no FMUs: sleeping to each deadline against sleeping to 0.5 ms before it and spinning. The figures are
this machine's at this moment, with the 1-minute load printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

H = 0.05
ENGINES = ("ours", "ours-no-rt", "libcosim", "ecos")
HOG = "import sys, time\nend = time.monotonic() + float(sys.argv[1])\nwhile time.monotonic() < end:\n    pass\n"
PROBE = '''
import atexit, json, os, time

from pythonfmu import Fmi2Causality, Fmi2Slave, Real

STAMPS = []


@atexit.register
def _write():
    if os.environ.get("AUV_PROBE_LOG"):  # not where the FMU is built
        with open(os.environ["AUV_PROBE_LOG"], "w") as f:
            json.dump(STAMPS, f)


class ClockProbe(Fmi2Slave):
    """Stamps time.monotonic_ns() at each step, written to $AUV_PROBE_LOG at exit."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.steps = 0.0
        self.register_variable(Real("steps", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        STAMPS.append(time.monotonic_ns())
        self.steps += 1
        return True
'''


def engine_run(engine: str, ssd: Path, stop: float) -> dict:
    """In this process: run ``ssd`` in ``engine`` at real time; CPU seconds, wall seconds, and ours' record."""
    steps = int(round(stop / H))
    before = resource.getrusage(resource.RUSAGE_SELF)
    start = time.monotonic()
    record = None
    if engine.startswith("ours"):
        from cosim.clock import RealTimeClock
        from cosim.master import run_system
        from cosim.scheduling import SchedulingRequest
        from cosim.ssp import read_ssd

        clock = RealTimeClock(H, scheduling=SchedulingRequest() if engine == "ours" else None)
        waits = watch_ticks(clock)
        data = run_system(read_ssd(ssd), stop_time=stop, clock=clock).data
        np.save(os.environ["AUV_BENCH_DATA"], data)
        record = {**clock.summary(), "late_steps": late_steps(clock, waits)}
    elif engine == "libcosim":
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

        log_output_level(CosimLogLevel.ERROR)
        execution = CosimExecution.from_ssp_file(str(ssd), int(round(H * 1e9)))
        execution.real_time_simulation_enabled(True)
        execution.real_time_factor_target(1.0)
        assert execution.simulate_until(int(round(stop * 1e9)))
    else:
        from ecospy import EcosLib, EcosSimulation
        from ecospy.EcosSimulationRunner import EcosSimulationRunner

        EcosLib.set_log_level("warn")
        sim = EcosSimulation(ssp_path=str(ssd.parent), step_size=H)
        sim.init(parameter_set="default")
        runner = EcosSimulationRunner(sim)
        runner.set_real_time_factor(1.0)
        runner.start()
        while sim.get_time() < stop - H / 2:
            time.sleep(0.005)
        runner.stop()
        sim.terminate()
    wall = time.monotonic() - start
    after = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"cpu_s": cpu, "wall_s": wall, "steps": steps, "record": record}


def steal_ms() -> float:
    """CPU time the hypervisor gave to others while this machine's CPUs wanted it (/proc/stat), ms, all CPUs."""
    with open("/proc/stat") as f:
        return int(f.readline().split()[8]) * 1000 / os.sysconf("SC_CLK_TCK")


def watch_ticks(clock) -> list:
    """Around each of the clock's ticks: how long the loop's thread waited on this machine's run queue
    (/proc/.../schedstat: runnable, not running), and the steal meanwhile. Which of the two a late step
    had says whether this kernel kept the loop from its CPU or the hypervisor took the CPU away."""
    path, tick, waits = f"/proc/self/task/{threading.get_native_id()}/schedstat", clock.tick, []

    def queued_ns() -> int:
        with open(path) as f:
            return int(f.read().split()[1])

    def watched(k: int) -> None:
        before, steal = queued_ns(), steal_ms()
        tick(k)
        waits.append(((queued_ns() - before) / 1e6, steal_ms() - steal))

    clock.tick = watched
    return waits


def late_steps(clock, waits: list, over: float = 1e-4) -> list:
    """The steps that started more than ``over`` seconds late: ms late, ms on the run queue, ms of steal."""
    late = clock.log()["lateness_s"]
    return [(round(late[k] * 1e3, 3), round(waits[k][0], 3), waits[k][1]) for k in np.flatnonzero(late > over)]


def from_stamps(stamps: list[int], steps: int) -> dict:
    t = (np.array(stamps[:steps], dtype=np.int64) - stamps[0]) / 1e9
    offset = t - H * np.arange(len(t))
    size, jitter = np.abs(offset), np.abs(offset - np.median(offset))
    return {"drift_s": float(offset[-1]), "p99_s": float(np.percentile(size, 99)), "max_s": float(size.max()),
            "ahead_s": float(max(0.0, -offset.min())), "overruns": int(np.sum(offset >= H)),
            "jitter_p99_s": float(np.percentile(jitter, 99)), "jitter_max_s": float(jitter.max()),
            "median_s": float(np.median(offset))}


@contextmanager
def cpu_load(processes: int, seconds: float):
    """``processes`` CPU-bound processes, each ending itself after ``seconds`` and ended by its PID on leaving."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG, str(seconds)]) for _ in range(processes)]
    try:
        yield
    finally:
        for hog in hogs:
            if hog.poll() is None:
                os.kill(hog.pid, signal.SIGTERM)
            hog.wait()


def load_line() -> str:
    return f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1, 5, 15 min)"


def pacing_alone(ticks: int = 200) -> None:
    from cosim.clock import SPIN_S, RealTimeClock
    from cosim.scheduling import SchedulingRequest

    for spin, scheduling in ((0.0, None), (SPIN_S, None), (SPIN_S, SchedulingRequest())):
        clock = RealTimeClock(H, spin=spin, scheduling=scheduling)
        with clock.running() as got:
            cpu0 = time.process_time()  # after locking the memory, which takes CPU time of its own
            for k in range(ticks):
                clock.tick(k)
            clock.stop()
            cpu = time.process_time() - cpu0
        late = clock.summary()["lateness_s"]
        print(f"  pacing alone, {'sleep only' if not spin else f'sleep + {spin * 1e3:g} ms spin'} under "
              f"{got['policy']}: lateness p50 {late['p50'] * 1e3:.3f} ms, p99 {late['p99'] * 1e3:.3f} ms, max "
              f"{late['max'] * 1e3:.3f} ms; CPU {cpu / (ticks * H) * 100:.2f} % of a core")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=70.0)
    parser.add_argument("--load", type=int, default=0, help="CPU-bound processes beside each run (default 0)")
    parser.add_argument("--engine", choices=ENGINES, help=argparse.SUPPRESS)
    parser.add_argument("--ssd", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.engine:  # a child: one engine
        print(json.dumps(engine_run(args.engine, args.ssd, args.stop)))
        return

    from pythonfmu import FmuBuilder

    from cosim.api import ensure_fmus
    from cosim.ecos import Sandbox
    from cosim.master import run_system
    from cosim.scenario import build_system, load_scenario, write_system
    from cosim.ssp import Component, read_ssd

    print(load_line())
    with cpu_load(args.load, 60.0):
        if args.load:
            print(f"with {args.load} CPU-bound processes beside:")
        pacing_alone()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "clock_probe.py").write_text(PROBE)
        probe = Path(FmuBuilder.build_FMU(tmp / "clock_probe.py", dest=tmp))
        scenario = load_scenario("s2_parametric")
        scenario.stop_time = args.stop
        system = build_system(scenario, "RPD", ensure_fmus())
        system.components.insert(0, Component("probe", str(probe)))
        ssd = write_system(system, tmp / "system" / "SystemStructure.ssd")
        free = run_system(read_ssd(ssd), stop_time=args.stop).data
        with Sandbox() as sandbox:  # ecos's leaks stay in here; the others do not mind
            for engine in ENGINES:
                log = tmp / f"{engine}.json"
                sandbox.env["AUV_PROBE_LOG"] = str(log)
                sandbox.env["AUV_BENCH_DATA"] = str(tmp / f"{engine}.npy")
                print(f"{engine}: {load_line()} before the run, {args.load} CPU-bound processes beside it")
                steal = steal_ms()
                with cpu_load(args.load, args.stop * 2 + 120):  # ended as soon as the run is, by PID
                    child = sandbox.start([sys.executable, str(Path(__file__).resolve()), "--engine", engine,
                                           "--ssd", str(ssd), "--stop", str(args.stop)], stdout=subprocess.PIPE,
                                          text=True)
                    out, _ = child.communicate()
                steal = steal_ms() - steal
                if child.returncode != 0:
                    print(f"{engine}: failed (exit {child.returncode})")
                    continue
                run = json.loads(out.strip().splitlines()[-1])
                m = from_stamps(json.loads(log.read_text()), run["steps"])
                print(f"{engine:9s} drift {m['drift_s'] * 1e3:+8.3f} ms; off schedule p99 {m['p99_s'] * 1e3:7.3f} ms, "
                      f"max {m['max_s'] * 1e3:7.3f} ms, ahead by up to {m['ahead_s'] * 1e3:7.3f} ms; "
                      f"{m['overruns']} steps a period late; CPU {run['cpu_s'] / run['wall_s'] * 100:5.1f} % of a core "
                      f"({run['wall_s']:.2f} s)")
                print(f"{'':9s} around its median offset ({m['median_s'] * 1e3:+.3f} ms): p99 "
                      f"{m['jitter_p99_s'] * 1e3:.3f} ms, max {m['jitter_max_s'] * 1e3:.3f} ms")
                if run["record"]:
                    r = run["record"]
                    print(f"{'':9s} its own record: lateness p50 {r['lateness_s']['p50'] * 1e3:.3f} ms, p99 "
                          f"{r['lateness_s']['p99'] * 1e3:.3f} ms, max {r['lateness_s']['max'] * 1e3:.3f} ms; compute "
                          f"p99 {r['compute_s']['p99'] * 1e3:.3f} ms, max {r['compute_s']['max'] * 1e3:.3f} ms; "
                          f"{r['overruns']} overruns; drift {r['drift_s'] * 1e3:.3f} ms")
                    s = r["scheduling"]
                    paced = np.load(tmp / f"{engine}.npy")
                    same = all(np.array_equal(paced[c], free[c]) for c in free.dtype.names)
                    print(f"{'':9s} ran under {s['policy']} priority {s['priority']}, memory "
                          f"{'locked' if s['memory_locked'] else 'not locked'}"
                          + (f", refused {[p['what'] for p in s['refused']]}" if s["refused"] else "")
                          + f"; results {'bit for bit' if same else 'NOT'} those of the free run")
                    late = r["late_steps"]
                    queued, stolen = sum(q < 0.1 for _, q, _ in late), sum(st > 0 for _, _, st in late)
                    print(f"{'':9s} {len(late)} steps over 0.1 ms late, {queued} of them with less than 0.1 ms on this "
                          f"machine's run queue and {stolen} with "
                          f"steal during their wait; the worst (ms late, ms queued, ms steal): "
                          f"{sorted(late, reverse=True)[:5]}")
                print(f"{'':9s} steal during the run: {steal:.0f} ms of the {os.cpu_count()} CPUs' time")
    print(load_line())


if __name__ == "__main__":
    main()
