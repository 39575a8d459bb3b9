"""What a paced run asks of the operating system, and what it got: real-time scheduling for the loop's thread.

Under the default policy (``SCHED_OTHER``) a run shares the cores with whatever else runs: with two CPU-bound
processes beside it on two cores its steps start milliseconds late. :func:`realtime_scheduling` asks, for the
thread that runs the loop and only while it runs,

* ``SCHED_FIFO`` at a stated priority (``os.sched_setscheduler``): the loop then preempts every ordinary
  process. The default, 40, stays below the threaded interrupt handlers of a PREEMPT_RT kernel (50), so the
  loop never holds up a network or disk interrupt; ``SCHED_RESET_ON_FORK`` keeps it from children;
* memory locked (``mlockall(MCL_CURRENT | MCL_FUTURE)`` through libc), so that no step waits on a page fault
  that reads a page back from disk;
* optionally one CPU (``os.sched_setaffinity``).

Each part is asked on its own. A part the machine refuses (no CAP_SYS_NICE and an RLIMIT_RTPRIO below the
priority, no CAP_IPC_LOCK and a small RLIMIT_MEMLOCK, a container without the capability) is named in the
record, with how to grant it, and the run goes on without it. Afterwards the thread's policy, priority and
CPUs are put back and memory is unlocked.

The loop's own demands stay bounded under ``SCHED_FIFO``: the clock busy-waits at most
:data:`cosim.clock.SPIN_S` or :data:`cosim.clock.SPIN_SHARE` of the period before each deadline, whichever is
less, and sleeps otherwise; a loop whose work alone fills its periods is held by the kernel's real-time
throttling (``/proc/sys/kernel/sched_rt_runtime_us`` of every ``sched_rt_period_us``), which the record
states.
"""

from __future__ import annotations

import ctypes
import errno
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

DEFAULT_PRIORITY = 40
MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h>
POLICIES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR",
            os.SCHED_BATCH: "SCHED_BATCH", os.SCHED_IDLE: "SCHED_IDLE"}
THROTTLE = Path("/proc/sys/kernel")
_libc = ctypes.CDLL(None, use_errno=True)


@dataclass(frozen=True)
class SchedulingRequest:
    """SCHED_FIFO at ``priority`` (1-99), memory locked if ``lock_memory``, pinned to ``cpu`` if given."""

    priority: int = DEFAULT_PRIORITY
    cpu: int | None = None
    lock_memory: bool = True

    def __post_init__(self):
        low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if isinstance(self.priority, bool) or not isinstance(self.priority, int) or not low <= self.priority <= high:
            raise ValueError(f"real-time priority {self.priority!r}: SCHED_FIFO takes an integer from {low} to {high}")
        if self.cpu is not None:
            allowed = sorted(os.sched_getaffinity(0))
            if isinstance(self.cpu, bool) or not isinstance(self.cpu, int) or self.cpu not in allowed:
                raise ValueError(f"--cpu {self.cpu!r}: this process may run on CPU {_cpus(allowed)} only")


def _cpus(cpus) -> str:
    return ", ".join(map(str, sorted(cpus)))


def _errno_text(err: OSError) -> str:
    return f"{errno.errorcode.get(err.errno, err.errno)}: {os.strerror(err.errno)}" if err.errno else str(err)


def _locked_kib() -> int:
    """VmLck of this process, KiB (0 where /proc says nothing)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmLck:"):
            return int(line.split()[1])
    return 0


def throttle() -> dict:
    """The kernel's bound on real-time threads: ``runtime_us`` of every ``period_us`` (-1: none)."""
    try:
        return {"runtime_us": int((THROTTLE / "sched_rt_runtime_us").read_text()),
                "period_us": int((THROTTLE / "sched_rt_period_us").read_text())}
    except OSError:
        return {}


def how_to_grant(refused: list[dict], priority: int) -> str:
    """What to change so that the refused parts are granted: the capability, or the limit to raise."""
    hints = []
    for part in refused:
        if part["what"] == "SCHED_FIFO":
            hints.append(f"CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority} (ulimit -r {priority}; "
                         f"/etc/security/limits.conf 'rtprio {priority}'; docker run --cap-add SYS_NICE "
                         f"--ulimit rtprio={priority})")
        elif part["what"] == "mlockall":
            hints.append("CAP_IPC_LOCK or an RLIMIT_MEMLOCK above the process's size (ulimit -l unlimited; docker "
                         "run --cap-add IPC_LOCK --ulimit memlock=-1)")
        else:
            hints.append("a CPU among those the process's cpuset allows")
    return "; ".join(hints)


def refusal_line(record: dict) -> str:
    """One line: what was refused, what the run goes on with, how to grant it."""
    asked = ", ".join(f"{p['what']} ({p['error']})" for p in record["refused"])
    return (f"real-time scheduling refused: {asked}; the run goes on under {record['policy']}, memory "
            f"{'locked' if record['memory_locked'] else 'not locked'}. To grant it: "
            f"{how_to_grant(record['refused'], record['requested']['priority'])}; --no-rt-scheduling does not ask")


@contextmanager
def realtime_scheduling(request: SchedulingRequest | None):
    """Ask for ``request`` (nothing if None) for the calling thread while the block runs; yields the record
    ``summary.json`` keeps under ``realtime.scheduling``: what was requested, the policy, priority and CPUs
    the block ran with, whether memory was locked, what was refused and why, and the kernel's throttling."""
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0))
    refused: list[dict] = []
    locked = False
    if request is not None:
        if request.cpu is not None:
            try:
                os.sched_setaffinity(0, {request.cpu})
            except OSError as err:
                refused.append({"what": f"CPU {request.cpu}", "error": _errno_text(err)})
        if request.lock_memory:
            if _libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
                locked = True
            else:
                refused.append({"what": "mlockall", "error": _errno_text(OSError(ctypes.get_errno(), ""))})
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(request.priority))
        except OSError as err:
            refused.append({"what": "SCHED_FIFO", "error": _errno_text(err)})
    policy = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
    record = {
        "requested": None if request is None else {"policy": "SCHED_FIFO", "priority": request.priority,
                                                   "cpu": request.cpu, "memory_locked": request.lock_memory},
        "policy": POLICIES.get(policy, str(policy)), "priority": os.sched_getparam(0).sched_priority,
        "cpus": sorted(os.sched_getaffinity(0)), "memory_locked": locked or _locked_kib() > 0,
        "refused": refused, "rt_throttle": throttle(),
    }
    try:
        yield record
    finally:
        if request is not None:
            _restore(*before, locked)


def _restore(policy: int, priority: int, cpus: set, locked: bool) -> None:
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except PermissionError:  # only a privileged thread may clear SCHED_RESET_ON_FORK; it only acts on forks
        os.sched_setscheduler(0, policy | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    os.sched_setaffinity(0, cpus)
    if locked:
        _libc.munlockall()
