"""The loader shim (fmus/loader*.c) in front of hosts that do everything FMI forbids, through C hosts.

tests/c_host/shim_host.c holds one test per defect the shim had (docs/shim.md): each must pass on every FMI
version it applies to, the first one (two threads making a process's first instances at once) 20 times over.
tests/c_host/fuzz.c drives every FMU in both versions through thousands of seeded random call sequences and
checks every status against the FMI state machine. The sanitizer builds and the mutants of the shim are scripts
run by hand (tests/c_host/sanitize.py, tests/c_host/mutants.py), but for the race on the instance count, which
only ThreadSanitizer sees.
"""

from __future__ import annotations

import pytest

from .hosts import SHIM_TESTS, ShimHosts, sanitizer_reports

FUZZ_SEED, FUZZ_SEQUENCES, FUZZ_LENGTH = 35, 5000, 4


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> ShimHosts:
    return ShimHosts(tmp_path_factory.mktemp("shim_hosts"))


def _fmu(fmus, fmus3, fmi: int, name: str = "Trajectory"):
    return (fmus if fmi == 2 else fmus3)[name]


@pytest.mark.parametrize("test,fmi", [(t, v) for t, versions in SHIM_TESTS.items() for v in versions])
def test_the_shim_survives_what_once_broke_it(hosts, fmus, fmus3, test, fmi):
    args = hosts.prepare(_fmu(fmus, fmus3, fmi))
    for run in range(20 if test == "threads" else 1):  # a race: one pass proves little
        res = hosts.run(hosts.shim_host, [test, *args], timeout=120)
        assert res.returncode == 0, f"run {run}: exit {res.returncode}\n{res.stdout}{res.stderr[-3000:]}"
        assert f"passed {test}" in res.stdout


@pytest.mark.parametrize("fmi", (2, 3))
def test_instances_made_and_freed_in_threads_race_on_nothing(fmus, fmus3, tmp_path, fmi):
    """ThreadSanitizer on the first instantiations in threads (the runtime's functions looked up once) and on
    instances made and freed in threads (the instance count)."""
    tsan = ShimHosts(tmp_path, "thread")
    for test in ("threads", "race"):
        res = tsan.run(tsan.shim_host, [test, *tsan.prepare(_fmu(fmus, fmus3, fmi))], timeout=300)
        assert res.returncode == 0 and not sanitizer_reports(res.stderr), res.stderr[-5000:]


@pytest.mark.parametrize("fmi", (2, 3))
@pytest.mark.parametrize("name", ("AuvPlant", "StaController", "Trajectory", "Disturbance"))
def test_random_call_sequences_crash_hang_or_mislead_nothing(hosts, fmus, fmus3, name, fmi):
    res = hosts.run(hosts.fuzz, [*hosts.prepare(_fmu(fmus, fmus3, fmi, name)), FUZZ_SEED, FUZZ_SEQUENCES,
                                 FUZZ_LENGTH], timeout=600)
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}{res.stderr[-5000:]}"
    assert f"{FUZZ_SEQUENCES} sequences" in res.stdout
    print(res.stdout.strip())
