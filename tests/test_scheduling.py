"""Real-time scheduling of a paced run (cosim/scheduling.py): the bound on the clock's busy-wait, what the
run records, the refusal of a machine that does not grant it (without privilege, everywhere) and the grant
and its undoing (as root, where the machine allows SCHED_FIFO)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import cosim.clock
from cosim.cli import main
from cosim.clock import SPIN_S, SPIN_SHARE, RealTimeClock
from cosim.scheduling import DEFAULT_PRIORITY, SchedulingRequest, _locked_kib

H = 0.05
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


class FakeTime:
    """A monotonic clock that costs 1 us per reading (a busy-wait's every turn) and a sleep that wakes
    ``early`` of its length too soon (as a signal or a coarse timer may)."""

    def __init__(self, early: float = 0.0):
        self.now = self.busy = self.woke = 0  # woke: the busy count at the last wake-up
        self.early = early

    def monotonic_ns(self) -> int:
        self.now += 1000
        self.busy += 1000
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += int(seconds * 1e9 * (1 - self.early))
        self.woke = self.busy


@pytest.mark.parametrize("rtf", [1.0, 100.0])
@pytest.mark.parametrize("early", [0.0, 0.5])
def test_the_busy_wait_before_a_deadline_is_bounded_by_a_share_of_the_period(monkeypatch, rtf, early):
    """Under SCHED_FIFO a thread that spins keeps ordinary processes off its CPU, so the spin is at most
    0.5 ms and at most 2 % of the period (at 100 x real time, 10 us of a 0.5 ms period), also when a sleep
    wakes halfway: the clock sleeps again instead of spinning the rest."""
    fake = FakeTime(early)
    monkeypatch.setattr(cosim.clock, "time", fake)
    clock = RealTimeClock(H, rtf=rtf)
    assert clock.spin_ns == int(min(SPIN_S * 1e9, SPIN_SHARE * clock.period_ns))
    spins = []
    for k in range(200):
        before = fake.busy
        clock.tick(k)
        spins.append(fake.busy - max(before, fake.woke))  # the readings after the last sleep: the spin
    readings = 3_000  # the readings around the spin: the check after the sleep and the one past the deadline
    print(f"rtf {rtf:g}, early {early:g}: spin bound {clock.spin_ns / 1e3:g} us, longest spin {max(spins) / 1e3:g} us, "
          f"spinning {sum(spins) / fake.now * 100:.2f} % of the time")
    assert max(spins) <= clock.spin_ns + readings
    assert sum(spins) / fake.now <= SPIN_SHARE + readings / clock.period_ns
    assert clock.summary()["spin_s"] == clock.spin_ns / 1e9


@pytest.mark.parametrize("kwargs, message", [
    (dict(priority=0), "real-time priority 0: SCHED_FIFO takes an integer from 1 to 99"),
    (dict(priority=100), "real-time priority 100"),
    (dict(priority=True), "real-time priority True"),
    (dict(cpu=4096), "--cpu 4096: this process may run on CPU"),
    (dict(cpu=-1), "--cpu -1"),
])
def test_a_bad_priority_or_cpu_is_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SchedulingRequest(**kwargs)


@pytest.mark.parametrize("args, message", [
    (["--realtime", "--rt-priority", "0"], "real-time priority 0"),
    (["--realtime", "--cpu", "4096"], "--cpu 4096: this process may run on CPU"),
    (["--cpu", "0"], "--cpu: real-time scheduling is for a paced run: give --realtime too"),
    (["--no-rt-scheduling"], "--no-rt-scheduling: real-time scheduling is for a paced run"),
    (["--realtime", "--no-rt-scheduling", "--rt-priority", "10"], "--no-rt-scheduling with --rt-priority: choose one"),
])
def test_bad_scheduling_options_are_refused_before_anything_runs(fmu_dir, tmp_path, capsys, args, message):
    assert main(["run", "--stop", "1", "--fmus", str(fmu_dir), "--out", str(tmp_path)] + args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()


def _run(args: list[str], out: Path, fmu_dir: Path, prefix: tuple = ()) -> subprocess.CompletedProcess:
    command = [*prefix, sys.executable, "-m", "cosim.cli", "run", "--scenario", "s2_parametric", "--law", "RPD",
               "--stop", "2", "--fmus", str(fmu_dir), "--quiet", "--out", str(out), *args]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)


def _entry(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())["s2_parametric"]["RPD"]


@pytest.fixture(scope="module")
def free_run(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("free")
    assert main(["run", "--scenario", "s2_parametric", "--law", "RPD", "--stop", "2", "--fmus", str(fmu_dir),
                 "--quiet", "--out", str(out)]) == 0
    return (out / "s2_parametric" / "RPD.csv").read_text()


def test_no_rt_scheduling_asks_nothing_and_records_what_the_loop_ran_under(fmu_dir, tmp_path, capsys, free_run):
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert main(["run", "--scenario", "s2_parametric", "--law", "RPD", "--stop", "2", "--fmus", str(fmu_dir),
                 "--quiet", "--out", str(tmp_path), "--realtime", "--no-rt-scheduling"]) == 0
    captured = capsys.readouterr()
    record = _entry(tmp_path)["realtime"]["scheduling"]
    assert record["requested"] is None and record["refused"] == [] and "refused" not in captured.err
    assert record["policy"] == "SCHED_OTHER"
    assert record["cpus"] == sorted(os.sched_getaffinity(0)) and record["memory_locked"] is False
    assert f"RPD: scheduling SCHED_OTHER priority 0, CPU {record['cpus']}, memory not locked\n" in captured.out
    assert (tmp_path / "s2_parametric" / "RPD.csv").read_text() == free_run


UNPRIVILEGED = ("setpriv", "prlimit")


@pytest.mark.skipif(not all(map(shutil.which, UNPRIVILEGED)), reason="needs util-linux's setpriv and prlimit")
def test_a_machine_that_refuses_says_so_in_one_line_and_the_run_goes_on(fmu_dir, tmp_path, free_run):
    """Without CAP_SYS_NICE and CAP_IPC_LOCK (dropped from every set root's next program would get them
    from) and with RLIMIT_RTPRIO and RLIMIT_MEMLOCK at 0 (which an unprivileged user may always set), both
    requests are refused: one line names them and how to grant them, the summary records it, the run
    finishes with the results of the free run."""
    caps = "-sys_nice,-ipc_lock"
    drop = ("setpriv", f"--inh-caps={caps}", f"--ambient-caps={caps}", f"--bounding-set={caps}") if os.geteuid() == 0 \
        else ()
    done = _run(["--realtime"], tmp_path, fmu_dir, (*drop, "prlimit", "--rtprio=0", "--memlock=0", "--"))
    print(done.stderr)
    assert done.returncode == 0, done.stderr
    lines = [line for line in done.stderr.splitlines() if "refused" in line]
    assert len(lines) == 1 and lines[0].startswith("auv-cosim: warning: real-time scheduling refused: mlockall (EPERM")
    assert all(word in lines[0] for word in ("SCHED_FIFO (EPERM", "CAP_SYS_NICE", f"ulimit -r {DEFAULT_PRIORITY}",
                                             "CAP_IPC_LOCK", "ulimit -l", "--cap-add SYS_NICE"))
    record = _entry(tmp_path)["realtime"]["scheduling"]
    assert [p["what"] for p in record["refused"]] == ["mlockall", "SCHED_FIFO"]
    assert record["policy"] == "SCHED_OTHER" and record["memory_locked"] is False
    assert record["requested"] == {"policy": "SCHED_FIFO", "priority": DEFAULT_PRIORITY, "cpu": None,
                                   "memory_locked": True}
    assert "refused: mlockall, SCHED_FIFO" in done.stdout
    assert (tmp_path / "s2_parametric" / "RPD.csv").read_text() == free_run


def _fifo_allowed() -> str:
    """Why SCHED_FIFO cannot be tested here, or '' if it can."""
    if os.geteuid() != 0:
        return "granting SCHED_FIFO and mlockall needs root (CAP_SYS_NICE, CAP_IPC_LOCK)"
    probe = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
                            "os.sched_param(1))"], capture_output=True, text=True)
    return "" if probe.returncode == 0 else f"this machine refuses SCHED_FIFO even to root: {probe.stderr.strip()}"


FIFO_REFUSED = _fifo_allowed()


@pytest.mark.skipif(bool(FIFO_REFUSED), reason=FIFO_REFUSED or "SCHED_FIFO is granted here")
def test_granted_scheduling_is_recorded_and_undone_after_the_loop(fmu_dir, tmp_path, capsys, free_run):
    """As root: the loop runs under SCHED_FIFO at the priority asked, on the CPU asked, memory locked; and
    afterwards this process is as it was (policy, CPUs, no memory locked), the results are the free run's.
    How late its steps were is the machine's: printed here, measured quietly by benchmarks/realtime.py."""
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0))
    cpu = max(os.sched_getaffinity(0))
    assert main(["run", "--scenario", "s2_parametric", "--law", "RPD", "--stop", "2", "--fmus", str(fmu_dir),
                 "--quiet", "--out", str(tmp_path), "--realtime", "--rt-priority", "10", "--cpu", str(cpu)]) == 0
    assert "refused" not in capsys.readouterr().err
    timing = _entry(tmp_path)["realtime"]
    record = timing["scheduling"]
    print(record, timing["lateness_s"], f"{timing['overruns']} overruns")
    assert record["policy"] == "SCHED_FIFO" and record["priority"] == 10 and record["cpus"] == [cpu]
    assert record["memory_locked"] is True and record["refused"] == []
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0)) == before
    assert _locked_kib() == 0
    assert (tmp_path / "s2_parametric" / "RPD.csv").read_text() == free_run
