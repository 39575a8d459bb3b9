"""The real-time clock's accounts (cosim/clock.py) from a clock whose times the test sets: every step's work,
every wake-up, so each lateness, overrun, skip and percentile below is arithmetic on the schedule in this
file. ``tests/test_realtime.py`` runs the same clock on the wall clock, with the FMUs."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest

from cosim import clock as clock_module
from cosim.clock import RealTimeClock, check_rtf

MS = 1_000_000  # ns
START = 1_000 * 1_000 * MS  # the monotonic clock's reading at the first tick: any, but not 0


def exact(expected):
    """Equal to round-off: the schedule's figures are whole nanoseconds, so a wrong scale of even 1e-9 shows."""
    return pytest.approx(expected, rel=1e-12, abs=1e-15)


class FakeTime:
    """``time.monotonic_ns`` and ``time.sleep`` on a clock that moves only when told: by a sleep (exactly as
    long as asked), by the test's ``work``, and by ``per_read`` ns at each read (a spin has to end)."""

    def __init__(self, per_read: int = 0):
        self.now, self.per_read, self.sleeps = START, per_read, []

    def monotonic_ns(self) -> int:
        now = self.now
        self.now += self.per_read
        return now

    def sleep(self, seconds: float) -> None:
        assert seconds > 0, f"asked to sleep {seconds!r} s"
        self.sleeps.append(seconds)
        self.now += round(seconds * 1e9)

    def work(self, ms: float) -> None:
        self.now += round(ms * MS)


@pytest.fixture
def fake(monkeypatch) -> FakeTime:
    fake = FakeTime()
    monkeypatch.setattr(clock_module, "time", fake)
    return fake


def paced(clock: RealTimeClock, fake: FakeTime, work_ms: list[float], plant_share: float = 0.75) -> None:
    """Tick before each step, work, and stop after the last, as the master does; the master books each
    step's time by component into ``clock.spent``: here the plant a share of the work, the controller the rest.
    Before the first tick the initial read's time is booked, which is not step 0's work."""
    clock.spent.update(plant=0.5, controller=0.5)
    for k, ms in enumerate(work_ms):
        clock.tick(k)
        fake.work(ms)
        clock.spent["plant"] += plant_share * ms / 1e3
        clock.spent["controller"] += (1 - plant_share) * ms / 1e3
    clock.stop()


def test_catching_up_counts_each_overrun_and_the_late_starts_after_it(fake):
    """50 ms period; the steps work 10, 80, 10, 10, 120, 10, 10 ms. Step 1 (started at 50 ms) ends at 130,
    past its 100 ms deadline: an overrun, and step 2 starts 30 ms late, at once. Step 4 (from 200) ends at
    320, past 250: step 5 starts 70 ms late and, though it works 10 ms only, ends at 330, past 300: a
    second overrun in a row, step 6 30 ms late; step 6 ends at 340 and the clock waits to 350. Three
    overruns; late starts 2, 5, 6 (longest run 2); lateness 0 0 30 0 0 70 30 ms: p50 0, p99 at index 5.94
    30 + 0.94 * 40 = 67.6 ms, max 70; compute p99 80 + 0.94 * 40 = 117.6 ms. Back on schedule: no drift."""
    clock = RealTimeClock(0.05, overrun="catch-up", spin=0.0)
    paced(clock, fake, [10, 80, 10, 10, 120, 10, 10])
    log, summary = clock.log(start_time=1.0), clock.summary()
    assert log["overrun"].tolist() == [0, 1, 0, 0, 1, 1, 0]
    assert log["late"].tolist() == [0, 0, 1, 0, 0, 1, 1]
    assert log["lateness_s"] * 1e3 == exact([0, 0, 30, 0, 0, 70, 30])
    assert log["compute_s"] * 1e3 == exact([10, 80, 10, 10, 120, 10, 10])
    assert log["time"] == exact(1.0 + 0.05 * np.arange(7))
    assert log["compute.plant_s"] * 1e3 == exact([7.5, 60, 7.5, 7.5, 90, 7.5, 7.5])  # not the 0.5 s read
    assert [s * 1e3 for s in fake.sleeps] == exact([40, 10, 40, 10])  # to 50, 150, 200, 350 ms
    assert summary["steps"] == 7 and summary["overruns"] == 3 and summary["longest_late_run"] == 2
    assert summary["skipped"] == 0 and summary["rtf"] == 1.0 and summary["overrun_policy"] == "catch-up"
    assert summary["lateness_s"] == exact({"p50": 0.0, "p99": 0.0676, "max": 0.070})
    assert summary["compute_s"]["p50"] == exact(0.010) and summary["compute_s"]["p99"] == exact(0.1176)
    assert summary["compute_s"]["max"] == exact(0.120)
    assert summary["compute_s"]["components"]["controller"] == exact({"p50": 0.0025, "p99": 0.0294,
                                                                              "max": 0.030})
    assert summary["drift_s"] == 0.0 and summary["wall_s"] == exact(0.350)
    assert clock.worst_lateness == exact(0.070)
    assert clock.wall() == 0.350
    assert clock.status() == "wall    0.35 s, worst lateness  70.00 ms, 3 overruns"


def test_skipping_gives_up_the_missed_deadlines_and_counts_the_drift_they_make(fake):
    """0.1 s steps at twice real time: a 50 ms period. Step 1 (from 50) ends at 130, 30 ms past 100: one
    deadline given up, step 2 starts at 150, on the new schedule. Step 4 (from 250) ends at 370, 70 ms past
    its 300: two given up (70 // 50 + 1), step 5 starts at 400. No start is late; two overruns, three
    deadlines skipped, and the run ends at 500 ms against its 350: 150 ms of drift, a period per skip. The
    log's times are simulated time, 0.1 s apart, not the wall's 50 ms."""
    clock = RealTimeClock(0.1, rtf=2.0, overrun="skip", spin=0.0)
    paced(clock, fake, [10, 80, 10, 10, 120, 10, 10])
    log, summary = clock.log(), clock.summary()
    assert log["overrun"].tolist() == [0, 1, 0, 0, 1, 0, 0] and not log["late"].any()
    assert log["lateness_s"].tolist() == [0.0] * 7
    assert log["time"] == exact(0.1 * np.arange(7))
    assert [s * 1e3 for s in fake.sleeps] == exact([40, 20, 40, 40, 30, 40, 40])
    assert summary["overruns"] == 2 and summary["skipped"] == 3 and summary["longest_late_run"] == 0
    assert summary["drift_s"] == exact(0.150) and summary["wall_s"] == exact(0.500)
    assert summary["rtf"] == 2.0 and summary["overrun_policy"] == "skip"


def test_work_that_ends_on_the_next_deadline_is_no_overrun_and_a_whole_period_late_skips_two(fake):
    """Step 0 works exactly 50 ms: it ends at its deadline, which is on time (no overrun, step 1 not late).
    Step 1 works 100 ms, ending at 150 against 100: 50 ms past, exactly one period, so that deadline and the
    next are given up (50 // 50 + 1 = 2) and step 2 starts at 200."""
    clock = RealTimeClock(0.05, overrun="skip", spin=0.0)
    paced(clock, fake, [50, 100, 10])
    log, summary = clock.log(), clock.summary()
    assert log["overrun"].tolist() == [0, 1, 0] and not log["late"].any()
    assert summary["skipped"] == 2 and summary["drift_s"] == exact(0.100)
    catch_up = RealTimeClock(0.05, spin=0.0)
    paced(catch_up, fake, [50, 10])
    assert catch_up.log()["overrun"].tolist() == [0, 0] and catch_up.summary()["overruns"] == 0


def test_the_clock_sleeps_to_its_spin_margin_then_spins_to_the_deadline(monkeypatch):
    """A 0.5 ms spin, and 0.3 ms per read of the clock here. From 10 ms after the start it sleeps to within
    the spin margin of the 50 ms deadline (39.5 ms, less the reads before it) and reads the clock until the
    deadline has passed, by less than a read: that step is not a late one (the loop reached the tick before
    its deadline). A deadline 0.3 ms away is spun for, never slept for."""
    fake = FakeTime()
    monkeypatch.setattr(clock_module, "time", fake)
    clock = RealTimeClock(0.05, spin=0.0005)
    clock.tick(0)
    fake.work(10)
    fake.per_read = 300_000
    clock.tick(1)
    assert 0.0395 - 3 * 0.0003 <= sum(fake.sleeps) <= 0.0395
    assert clock.deadlines[1] == START + 50 * MS and 0 <= clock.starts[1] - clock.deadlines[1] <= 0.3 * MS
    assert clock.late == [False, False]
    slept = len(fake.sleeps)
    fake.now = clock.deadlines[1] + round(49.7 * MS)  # 0.3 ms before the next deadline
    clock.tick(2)
    assert len(fake.sleeps) == slept and clock.deadlines[2] == START + 100 * MS
    assert 0 <= clock.starts[2] - clock.deadlines[2] <= 0.3 * MS
    assert clock.late == [False] * 3 and 0 < clock.worst_lateness <= 0.0003


def test_no_step_closed_gives_zeros_and_a_clock_that_never_ticked_has_no_wall(fake):
    """The first tick starts a microsecond after it read the clock (a read takes that long here): with no
    step closed, there is no drift or wall time to report all the same."""
    fake.per_read = 1_000
    clock = RealTimeClock(0.05)
    assert clock.wall() == 0.0
    clock.tick(0)
    summary = clock.summary()
    assert summary["steps"] == 0 and summary["drift_s"] == 0.0 and summary["wall_s"] == 0.0
    assert summary["lateness_s"] == {"p50": 0.0, "p99": 0.0, "max": 0.0} and summary["overruns"] == 0


def test_the_summary_gives_the_spin_bound_and_the_scheduling_the_loop_ran_under(monkeypatch):
    """The spin margin asked for (0.5 ms), or 2 % of a period that would make it longer (1 ms: 0.02 ms), in
    seconds; the scheduling is None outside running() and, inside, the record of the request the clock was
    made with."""
    asked, record = object(), {"refused": [], "policy": "by hand"}
    seen = []

    @contextmanager
    def realtime_scheduling(request):
        seen.append(request)
        yield record

    monkeypatch.setattr(clock_module, "realtime_scheduling", realtime_scheduling)
    clock = RealTimeClock(0.05, spin=0.0005, scheduling=asked)
    assert clock.summary()["spin_s"] == 0.0005 and clock.summary()["scheduling"] is None
    assert RealTimeClock(0.001, spin=0.0005).summary()["spin_s"] == 0.00002
    with clock.running() as got:
        assert got is record
    assert seen == [asked] and clock.summary()["scheduling"] is record


@pytest.mark.parametrize("make, message", [
    (lambda: check_rtf(0), "real-time factor 0: it must be a positive number"),
    (lambda: check_rtf(True), "real-time factor True"),
    (lambda: check_rtf(float("inf")), "real-time factor inf"),
    (lambda: RealTimeClock(0.05, rtf=-1.0), "real-time factor -1.0"),
    (lambda: RealTimeClock(0.05, overrun="drop"), "overrun policy 'drop': choose one of catch-up, skip"),
    (lambda: RealTimeClock(0.0), "step size 0.0 must be > 0"),
])
def test_a_bad_clock_setting_is_refused_naming_it(make, message):
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        make()
    assert check_rtf(2.5) == 2.5 and check_rtf(1) == 1
