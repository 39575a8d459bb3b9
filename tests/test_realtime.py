"""The master paced to the wall clock (cosim/clock.py): the schedule, the measured timing, the overrun
policies, Ctrl-C, and results that do not change."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pythonfmu import FmuBuilder

from cosim.api import run
from cosim.cli import main
from cosim.clock import RealTimeClock
from cosim.master import run_system
from cosim.results import read_csv
from cosim.scenario import build_system, load_scenario
from cosim.ssp import Component

H = 0.05


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def test_a_5_s_run_in_real_time_takes_5_s_and_logs_what_the_free_running_run_logs(fmu_dir, tmp_path):
    """The run ends at its last deadline plus one wake-up: the schedule is absolute, so nothing adds up over
    the steps. The tolerance is three samples (150 ms), or the worst lateness this run itself recorded where
    that is larger: one wake-up, never a sum. Three samples alone would flake here: with five test suites
    on the two cores a single step started 260 ms late (benchmarks/realtime.py, docs/realtime.md)."""
    args = ["run", "--scenario", "s2_parametric", "--law", "RPD", "--stop", "5", "--fmus", str(fmu_dir), "--quiet"]
    assert main(args + ["--out", str(tmp_path / "free")]) == 0
    start = time.monotonic()
    assert main(args + ["--out", str(tmp_path / "paced"), "--realtime"]) == 0
    elapsed = time.monotonic() - start
    timing = json.loads((tmp_path / "paced" / "summary.json").read_text())["s2_parametric"]["RPD"]["realtime"]
    print(f"5 s in real time: {timing['wall_s']:.4f} s paced ({elapsed:.2f} s with loading and writing); "
          f"lateness p99 {timing['lateness_s']['p99'] * 1e3:.2f} ms, max {timing['lateness_s']['max'] * 1e3:.2f} ms")
    assert 5.0 <= timing["wall_s"] <= elapsed  # measured outside: the paced loop is within the command
    assert timing["wall_s"] <= 5.0 + max(3 * H, timing["lateness_s"]["max"])
    assert timing["steps"] == 100 and timing["rtf"] == 1.0 and timing["overrun_policy"] == "catch-up"
    assert set(timing) >= {"lateness_s", "compute_s", "overruns", "longest_late_run", "drift_s"}
    assert set(timing["compute_s"]["components"]) == {"controller", "plant", "trajectory", "disturbance"}
    free = (tmp_path / "free" / "s2_parametric" / "RPD.csv").read_text()
    assert (tmp_path / "paced" / "s2_parametric" / "RPD.csv").read_text() == free  # 17 digits: bit for bit
    log = read_csv(tmp_path / "paced" / "s2_parametric" / "realtime" / "RPD.csv")
    assert len(log) == 100 and (tmp_path / "paced" / "s2_parametric" / "realtime" / "RPD.png").exists()
    np.testing.assert_allclose(log["time"], H * np.arange(100), rtol=0, atol=1e-12)


SLOW = '''
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Slow(Fmi2Slave):
    """Sleeps 80 ms in every 20th step, starting with the 10th."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.calls, self.slept = 0, 0.0
        self.register_variable(Real("slept", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        self.calls += 1
        if self.calls % 20 == 10:
            time.sleep(0.08)
            self.slept += 0.08
        return True
'''


@pytest.fixture(scope="module")
def slow_system(fmu_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("slow")
    (folder / "slow_fmu.py").write_text(SLOW)
    fmu = Path(FmuBuilder.build_FMU(folder / "slow_fmu.py", dest=folder))
    scenario = load_scenario("s1_nominal")
    scenario.stop_time = 3.0
    system = build_system(scenario, "RPD", fmu_dir)
    system.components.append(Component("slow", str(fmu)))
    return system


SLOW_STEPS = [9, 29, 49]


def undisturbed_run(system, policy: str, attempts: int = 3):
    """A paced run in which only the slow component was slow: no step but those after a slow one started,
    and none but the slow ones worked, half a period late, nor did the run's end come half a period late.
    On a machine shared with other test suites a single stall of 50 ms or more (measured: up to 260 ms at a
    load of 6.6 on two cores) makes an overrun of its own, which is not what is tested; such a run is shown
    and run again."""
    on_time = [k for k in range(60) if k - 1 not in SLOW_STEPS]
    quick = [k for k in range(60) if k not in SLOW_STEPS]
    for attempt in range(attempts):
        clock = RealTimeClock(H, overrun=policy)
        data = run_system(system, clock=clock).data
        log, timing = clock.log(), clock.summary()
        late = max(max(log["lateness_s"][on_time]), timing["drift_s"] - timing["skipped"] * H)
        work = max(log["compute_s"][quick])
        if late < H / 2 and work < H / 2:
            return data, timing, log
        print(f"attempt {attempt + 1} disturbed by the machine: {late * 1e3:.1f} ms late, {work * 1e3:.1f} ms of work")
    raise AssertionError(f"{attempts} paced runs were disturbed by the machine's other work")


@pytest.mark.parametrize("policy", ["catch-up", "skip"])
def test_a_component_that_overruns_every_20th_step_is_counted_exactly_and_the_policy_holds(slow_system, policy):
    """Steps 9, 29 and 49 of 60 take 80 ms against a 50 ms period. Catching up, the step after each starts
    30 ms late and the one after that on time; skipping, one deadline is given up each time and the run
    ends three periods late. Every step is computed either way, so the results are the free run's."""
    paced, timing, log = undisturbed_run(slow_system, policy)
    slow = SLOW_STEPS
    print(f"{policy}: {timing['overruns']} overruns, {timing['skipped']} skipped, drift {timing['drift_s'] * 1e3:.1f} "
          f"ms, lateness after each slow step {(log['lateness_s'][[k + 1 for k in slow]] * 1e3).round(1).tolist()} ms")
    assert np.flatnonzero(log["overrun"]).tolist() == slow and timing["overruns"] == 3
    assert min(log["compute.slow_s"][slow]) >= 0.08 and max(np.delete(log["compute.slow_s"], slow)) < 0.08
    if policy == "catch-up":
        assert np.flatnonzero(log["late"]).tolist() == [k + 1 for k in slow] and timing["longest_late_run"] == 1
        assert min(log["lateness_s"][[k + 1 for k in slow]]) >= 0.03 - 1e-4  # 80 ms of work, 50 ms period
        assert timing["skipped"] == 0 and abs(timing["drift_s"]) < H  # back on its schedule
    else:
        assert not log["late"].any() and timing["longest_late_run"] == 0
        assert timing["skipped"] == 3 and 3 * H <= timing["drift_s"] < 4 * H  # a period per skipped deadline
    free = run_system(slow_system).data
    for column in free.dtype.names:
        np.testing.assert_array_equal(paced[column], free[column], err_msg=column)


def test_ctrl_c_stops_a_paced_run_at_the_next_step_with_everything_written(fmu_dir, tmp_path):
    timer = threading.Timer(1.5, os.kill, (os.getpid(), signal.SIGINT))
    start = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        run("s2_parametric", laws=["RPD"], out=tmp_path, fmu_dir=fmu_dir, stop_time=10.0, progress=False,
            realtime=True)
    elapsed = time.monotonic() - start
    entry = json.loads((tmp_path / "summary.json").read_text())["s2_parametric"]["RPD"]
    steps = entry["realtime"]["steps"]
    print(f"interrupted after {elapsed:.2f} s: {entry['error']}, {steps} steps logged")
    assert entry["complete"] is False and entry["error"].startswith("interrupted (Ctrl-C) at t = ")
    assert 1 <= steps < 150  # stopped at a step, well before its 200th (the timer fires at most 1.5 s in)
    assert len(read_csv(tmp_path / "s2_parametric" / "RPD.csv")) == steps + 1  # the initial row and each step
    assert len(read_csv(tmp_path / "s2_parametric" / "realtime" / "RPD.csv")) == steps
    assert (tmp_path / "s2_parametric" / "realtime" / "RPD.png").exists()


@pytest.mark.parametrize("args, message", [
    (["--realtime", "--rtf", "0"], "'0': real-time factor 0.0"),
    (["--realtime", "--rtf", "nan"], "'nan': real-time factor nan"),
    (["--rtf", "2"], "--rtf and --overrun pace a run in real time: give --realtime too"),
    (["--realtime", "--overrun", "drop"], "invalid choice: 'drop'"),
])
def test_bad_real_time_options_are_refused_by_name(fmu_dir, tmp_path, capsys, args, message):
    try:
        code = main(["run", "--stop", "1", "--fmus", str(fmu_dir), "--out", str(tmp_path)] + args)
    except SystemExit as exit_:  # argparse's own refusals
        code = exit_.code
    assert code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()
    with pytest.raises(ValueError, match="overrun policy 'drop'"):
        RealTimeClock(H, overrun="drop")
