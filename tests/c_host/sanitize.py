"""The loader shim built with AddressSanitizer and ThreadSanitizer, driven by the C hosts (run by hand).

    .venv/bin/python tests/c_host/sanitize.py [--sanitizer address|thread] [--sequences N] [--sources DIR]
                                              [--fmus DIR] [--workers N]

For each sanitizer, each FMU and each FMI version: the shim (the loader*.c of ``--sources``, this checkout's
fmus/ by default) and both hosts are compiled with the sanitizer, every test of tests/c_host/shim_host.c that
applies is run, and the fuzzer makes ``--sequences`` sequences. A report is ours when a frame of its stack is
in fmus/loader*.c or tests/c_host/ (the shim or the hosts); it is CPython's or a runtime's otherwise, and
counted apart. Leaks of CPython's and the runtimes' are suppressed first (tests/c_host/lsan.supp: the
interpreter is never finalised in a C host, so all it allocated is still held at exit). Exit 0 when no host
failed and no report is ours.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.hosts import SANITIZERS, SHIM_TESTS, ShimHosts, sanitizer_reports  # noqa: E402

OURS = re.compile(r"#\d+ .*(loader(_fmi[23])?\.c|tests/c_host/)")
NAMES = ("AuvPlant", "StaController", "Trajectory", "Disturbance")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sanitizer", choices=sorted(SANITIZERS), action="append")
    parser.add_argument("--sequences", type=int, default=1000, help="fuzzed sequences per FMU and FMI version")
    parser.add_argument("--sources", type=Path, help="the folder of the loader*.c to build (default: fmus/)")
    parser.add_argument("--fmus", type=Path, help="a build folder (auv-cosim build); default: a fresh build")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="shim_sanitize_"))
    fmus = args.fmus
    if fmus is None:
        from fmus.build import build

        fmus = work / "fmus"
        build(fmus, versions=(2, 3))
    failed = ours = theirs = 0
    for sanitizer in args.sanitizer or sorted(SANITIZERS):
        hosts = ShimHosts(work / sanitizer, sanitizer, args.sources)
        jobs = []
        for fmi in (2, 3):
            for name in NAMES:
                fmu = fmus / ("" if fmi == 2 else "fmi3") / f"{name}.fmu"
                prepared = hosts.prepare(fmu)
                jobs += [(f"{name} FMI {fmi}.0 {test}", hosts, hosts.shim_host, [test, *prepared])
                         for test, versions in SHIM_TESTS.items() if fmi in versions]
                jobs.append((f"{name} FMI {fmi}.0 fuzz", hosts, hosts.fuzz, [*prepared, 35, args.sequences, 4]))
        with ThreadPoolExecutor(args.workers) as pool:
            results = list(pool.map(lambda job: (job[0], job[1].run(job[2], job[3], timeout=3600)), jobs))
        for label, res in results:
            reports = sanitizer_reports(res.stderr)
            mine = [r for r in reports if OURS.search(r)]
            failed += res.returncode != 0  # a report leaves the exit alone (hosts.SANITIZERS): a failure of the host
            ours += len(mine)
            theirs += len(reports) - len(mine)
            verdict = "ok" if res.returncode == 0 else f"exit {res.returncode}"
            print(f"{sanitizer:8} {label:40} {verdict:8} reports: {len(mine)} ours, {len(reports) - len(mine)} "
                  f"CPython's or a runtime's")
            for report in mine:
                print(report)
    print(f"sanitizers: {failed} host(s) failed, {ours} report(s) in the shim or the hosts, {theirs} in CPython or "
          "the runtimes")
    return 1 if failed or ours else 0


if __name__ == "__main__":
    sys.exit(main())
