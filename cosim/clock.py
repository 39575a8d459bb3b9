"""The master's own real-time clock: it paces the loop to a monotonic wall clock and measures the pacing.

Step k is due at ``start + k h / rtf`` on ``time.monotonic_ns``: an absolute schedule, so a late wake-up
delays one step and is not carried into the next, as a sleep of one period per step would carry it.
The loop calls :meth:`RealTimeClock.tick` before each step and :meth:`RealTimeClock.stop` after the
last; each call closes the step before it (its compute time, in total and per component, and whether
its work ended after the next deadline: an overrun) and sleeps until the next deadline.

On an overrun the clock either **catches up** (``catch-up``, the default: the steps that are due run at
once, back to back, until the loop is on its schedule again; simulated time never falls behind the
wall clock) or **skips** (``skip``: the deadlines that were missed are given up and the schedule
moves on by whole periods, so steps stay a period apart but simulated time falls behind by a period
for each skipped deadline, which is counted). Neither changes a result: every step is computed.

The clock sleeps to shortly before each deadline and busy-waits the rest: at most ``SPIN_S`` and at most
``SPIN_SHARE`` of a period, whichever is less, and a wake-up that comes early sleeps again. So the busy-wait
takes at most 2 % of one CPU at any real-time factor, also when the loop runs under ``SCHED_FIFO``, where a
thread that spins keeps every ordinary process off its CPU (:mod:`cosim.scheduling`, which the loop runs
under through :meth:`RealTimeClock.running`).
"""

from __future__ import annotations

import math
import time
import warnings
from contextlib import contextmanager

import numpy as np

from .errors import CosimWarning
from .scheduling import SchedulingRequest, realtime_scheduling, refusal_line

OVERRUN_POLICIES = ("catch-up", "skip")
# Sleep to this long before a deadline, then spin on the clock. Measured on this machine (50 ms period,
# 100 deadlines): sleeping all the way starts steps 0.13 ms late (p50; p99 0.39 ms); with a 0.5 ms spin
# 1 us late (p99 1 us) for 0.9 % of a core, against 0.1 % for sleep alone. benchmarks/realtime.py
# measures it again.
SPIN_S = 0.0005
SPIN_SHARE = 0.02  # of a period: the bound that holds at a high real-time factor, where the period is short


def check_rtf(rtf) -> float:
    """``rtf`` if it is a real-time factor (a positive, finite number), else a ValueError naming it."""
    if not (isinstance(rtf, (int, float)) and not isinstance(rtf, bool) and math.isfinite(rtf) and rtf > 0):
        raise ValueError(f"real-time factor {rtf!r}: it must be a positive number (1 is real time, 2 twice as fast)")
    return rtf


class RealTimeClock:
    """Paces steps of ``step_size`` simulated seconds at ``rtf`` times real time and records their timing."""

    def __init__(self, step_size: float, rtf: float = 1.0, overrun: str = "catch-up", spin: float = SPIN_S,
                 scheduling: SchedulingRequest | None = None):
        check_rtf(rtf)
        if overrun not in OVERRUN_POLICIES:
            raise ValueError(f"overrun policy {overrun!r}: choose one of {', '.join(OVERRUN_POLICIES)}")
        if not step_size > 0:
            raise ValueError(f"step size {step_size!r} must be > 0")
        self.step_size, self.rtf, self.overrun = step_size, rtf, overrun
        self.period_ns = step_size / rtf * 1e9
        self.spin_ns = int(min(spin * 1e9, SPIN_SHARE * self.period_ns))
        self.scheduling = scheduling  # what running() asks of the operating system (None: nothing)
        self.scheduling_record: dict | None = None  # what it got, once running() ran
        self.spent: dict[str, float] = {}  # seconds per component in the current step (the master adds to it)
        self.start_ns = 0
        self.skipped = 0  # deadlines given up under the skip policy
        self.starts: list[int] = []  # when each tick returned, ns
        self.deadlines: list[int] = []
        self.late: list[bool] = []  # the loop reached the tick after its deadline: the work before ran past it
        self.compute: list[float] = []  # seconds of work per closed step
        self.components: dict[str, list[float]] = {}
        self.overruns: list[bool] = []
        self.overrun_count = 0
        self.worst_lateness = 0.0

    def tick(self, k: int) -> None:
        """Close step k - 1 and return at step k's deadline (at once if it has passed)."""
        now = time.monotonic_ns()
        if k == 0:
            self.start_ns = now
            self.spent.update(dict.fromkeys(self.spent, 0.0))  # the initial read is not step 0's work
        else:
            self._close(k, now)
        deadline = self.start_ns + round((k + self.skipped) * self.period_ns)
        while (left := deadline - time.monotonic_ns()) > self.spin_ns:  # an early wake-up sleeps again
            time.sleep((left - self.spin_ns) / 1e9)
        while (started := time.monotonic_ns()) < deadline:
            pass
        self.late.append(now > deadline)
        self.starts.append(started)
        self.deadlines.append(deadline)
        self.worst_lateness = max(self.worst_lateness, (started - deadline) / 1e9)

    def stop(self) -> None:
        """Close the last step begun and wait for the end of its period: a run of N steps lasts N h / rtf."""
        self.tick(len(self.starts))

    @contextmanager
    def running(self):
        """The block (the master's loop) runs under the scheduling asked for (:mod:`cosim.scheduling`); what
        it got is kept for :meth:`summary`, and what was refused is warned of in one line."""
        with realtime_scheduling(self.scheduling) as record:
            self.scheduling_record = record
            if record["refused"]:
                warnings.warn(refusal_line(record), CosimWarning, stacklevel=3)
            yield record

    def _close(self, k: int, now: int) -> None:
        self.compute.append((now - self.starts[-1]) / 1e9)
        for name, seconds in self.spent.items():
            self.components.setdefault(name, []).append(seconds)
            self.spent[name] = 0.0
        due = self.start_ns + round((k + self.skipped) * self.period_ns)
        self.overruns.append(now > due)
        self.overrun_count += now > due
        if now > due and self.overrun == "skip":
            self.skipped += int((now - due) // self.period_ns) + 1

    # -- what was measured --------------------------------------------------------------------------
    def wall(self) -> float:
        """Seconds since the first tick."""
        return (time.monotonic_ns() - self.start_ns) / 1e9 if self.starts else 0.0

    def log(self, start_time: float = 0.0) -> np.ndarray:
        """One row per closed step: its simulated start time, lateness, compute time (total and per
        component), and whether it started late or overran."""
        n = len(self.compute)
        names = list(self.components)
        data = np.empty(n, dtype=[(c, "f8") for c in ("time", "lateness_s", "compute_s", "late", "overrun")]
                        + [(f"compute.{c}_s", "f8") for c in names])
        data["time"] = start_time + self.step_size * np.arange(n)
        data["lateness_s"] = (np.array(self.starts[:n]) - np.array(self.deadlines[:n])) / 1e9
        data["compute_s"] = self.compute
        data["late"] = self.late[:n]
        data["overrun"] = self.overruns
        for c in names:
            data[f"compute.{c}_s"] = self.components[c]
        return data

    def summary(self) -> dict:
        """``summary.json``'s ``realtime`` entry: lateness and compute time percentiles (seconds), overruns,
        the longest run of steps that started late, deadlines skipped, and the drift of the last tick from
        the unskipped schedule (the run's wall time less its simulated time / rtf); the bound on the busy-wait
        before each deadline, and the scheduling the loop ran under (None if not under :meth:`running`)."""
        n = len(self.compute)
        log = self.log()
        longest = run = 0
        for late in self.late[:n]:
            run = run + 1 if late else 0
            longest = max(longest, run)
        end = len(self.starts) - 1
        return {
            "rtf": self.rtf, "overrun_policy": self.overrun, "steps": n,
            "lateness_s": _percentiles(log["lateness_s"]),
            "compute_s": {**_percentiles(log["compute_s"]),
                          "components": {c: _percentiles(v) for c, v in self.components.items()}},
            "overruns": self.overrun_count, "longest_late_run": longest, "skipped": self.skipped,
            "drift_s": (self.starts[end] - self.start_ns - end * self.period_ns) / 1e9 if n else 0.0,
            "wall_s": (self.starts[end] - self.start_ns) / 1e9 if n else 0.0,
            "spin_s": self.spin_ns / 1e9, "scheduling": self.scheduling_record,
        }

    def status(self) -> str:
        """The live view: wall time, worst lateness so far, overruns."""
        return (f"wall {self.wall():7.2f} s, worst lateness {self.worst_lateness * 1e3:6.2f} ms, "
                f"{self.overrun_count} overruns")


def _percentiles(values) -> dict:
    values = np.asarray(values, float)
    if not len(values):
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(values.max())}
