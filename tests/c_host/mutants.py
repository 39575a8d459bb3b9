"""Hand-made mutants of the loader shim (fmus/loader*.c), each run against the C hosts (run by hand).

    .venv/bin/python tests/c_host/mutants.py [--fmus DIR] [--sequences N] [--only NAME]

Each mutant is one edit of the shim's C that undoes a guarantee it gives (docs/shim.md). For each, the shim is
rebuilt from the mutated sources into the Trajectory FMU of both FMI versions, and killed when any of these
fails: every test of tests/c_host/shim_host.c that applies (the thread tests three times), the fuzzer
(``--sequences`` per version), and the minimal C hosts' round trip (tests/c_host/host.c, host3.c). Prints each
mutant's fate and the kill count; a survivor says what no test checks.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.hosts import SHIM_TESTS, ShimHosts, compile_host, host_command  # noqa: E402

# name: (file, the original text, the mutated text)
MUTANTS = {
    'load not once': (
        'loader.c',
        'pthread_once(&loading, load_once);',
        'if (!loaded) load_once();'),
    'count not atomic': (
        'loader.c',
        '__atomic_sub_fetch(&live, 1, __ATOMIC_ACQ_REL) == 0',
        '--live == 0'),
    'instantiation unserialised': (
        'loader_fmi2.c',
        '    lifecycle_lock();\n    table_expect',
        '    table_expect'),
    'a logged fatal not escalated': (
        'loader.c',
        'return logged != 2 && logged > returned',
        'return (logged == 1 || logged == 3) && logged > returned'),
    'exception left pending': (
        'loader.c',
        '    if (py.occurred()) {\n        format_exception',
        '    if (0) {\n        format_exception'),
    "formatting's exception left pending": (
        'loader.c',
        '    py.clear();\n    void *held[]',
        '    void *held[]'),
    'integer fraction read': (
        'loader.c',
        '|| x != floor(x)) return i;',
        ') return i;'),
    'integer range too wide': (
        'loader.c',
        'x <= 2147483647.0',
        'x <= 4294967295.0'),
    'reference bound off by one': (
        'loader.c',
        'if (vr[i] >= table->n) return 0;',
        'if (vr[i] > table->n) return 0;'),
    'FMI 2.0 NULL references forwarded': (
        'loader_fmi2.c',
        'if (n && (!vr || !v)) return refuse',
        'if (n && !v) return refuse'),
    'FMI 3.0 NULL values forwarded': (
        'loader_fmi3.c',
        '(nvr && (!vr || !v)), 0))',
        '(nvr && !vr), 0))'),
    'FMI 3.0 nValues unchecked': (
        'loader_fmi3.c',
        'in->fatal || nv != nvr ||',
        'in->fatal ||'),
    'FMI 2.0 calls after Fatal forwarded': (
        'loader_fmi2.c',
        '        if (in->fatal) return fmi2Fatal;',
        '        if (0) return fmi2Fatal;'),
    'FMI 3.0 Fatal forgotten': (
        'loader_fmi3.c',
        '    if (status == fmi3Fatal) in->fatal = 1;',
        ''),
    'FMI 2.0 step after failure made': (
        'loader_fmi2.c',
        '    if (in->failure) return refuse(in, "fmi2DoStep"',
        '    if (0) return refuse(in, "fmi2DoStep"'),
    'FMI 3.0 escaped exception not a failure': (
        'loader_fmi3.c',
        '            in->failure = strdup(text);\n',
        ''),
    'FMI 2.0 reset keeps fmi2Terminated': (
        'loader_fmi2.c',
        '    in->terminated = fmi2False;\n',
        ''),
    'FMI 2.0 reset keeps the old step': (
        'loader_fmi2.c',
        '    in->table.step = NULL;\n    table_expect',
        '    table_expect'),
    'FMI 3.0 reset keeps the failure': (
        'loader_fmi3.c',
        '    free(in->failure);\n    in->failure = before && !in->table.step',
        '    in->failure = in->failure ? in->failure : before && !in->table.step'),
    'FMI 2.0 message as a format': (
        'loader_fmi2.c',
        'category, "%s", message ? message : "");',
        'category, message ? message : "");'),
    'FMI 2.0 freed state left set': (
        'loader_fmi2.c',
        '    if (s && status <= fmi2Warning) *s = NULL;\n',
        ''),
    'FMI 2.0 refused step moves the last time': (
        'loader_fmi2.c',
        '    if (done) in->last_successful = t + h;',
        '    in->last_successful = t + h;'),
    'FMI 2.0 start time not kept': (
        'loader_fmi2.c',
        '((Instance *)c)->start = ((Instance *)c)->last_successful = t0;',
        '(void)0;'),
    'FMI 3.0 refused step OK': (
        'loader_fmi3.c',
        'escalate(done ? fmi3OK : fmi3Error, delivered)',
        'escalate(fmi3OK, delivered)'),
    "FMI 2.0 delivery's status dropped": (
        'loader_fmi2.c',
        'fmi2Status delivered = made == STEP_DONE ? fmi2OK : deliver(in);',
        'fmi2Status delivered = made == STEP_DONE ? fmi2OK : (deliver(in), fmi2OK);'),
    'FMI 2.0 Integer read unchecked': (
        'loader_fmi2.c',
        'GET(fmi2GetInteger, fmi2Integer, INTEGER, (fmi2Integer)x, 1)',
        'GET(fmi2GetInteger, fmi2Integer, INTEGER, (fmi2Integer)x, 0)'),
    'FMI 3.0 refusals after Fatal not Fatal': (
        'loader_fmi3.c',
        '        if (in && in->fatal) return fmi3Fatal;',
        '        if (0) return fmi3Fatal;'),
}


def killed_by(hosts: ShimHosts, fmus: Path, sequences: int, work: Path) -> str | None:
    """The first check the shim in ``hosts`` fails, or None."""
    for fmi in (2, 3):
        fmu = fmus / ("" if fmi == 2 else "fmi3") / "Trajectory.fmu"
        args = hosts.prepare(fmu)
        for test, versions in SHIM_TESTS.items():
            for _ in range(3 if test in ("threads", "race") and fmi in versions else fmi in versions):
                try:
                    res = hosts.run(hosts.shim_host, [test, *args], timeout=120)
                except subprocess.TimeoutExpired:
                    return f"FMI {fmi}.0 {test}: a hang"
                if res.returncode:
                    return f"FMI {fmi}.0 {test} (exit {res.returncode})"
        try:
            res = hosts.run(hosts.fuzz, [*args, 35, sequences, 4], timeout=600)
        except subprocess.TimeoutExpired:
            return f"FMI {fmi}.0 fuzz: a hang"
        if res.returncode:
            return f"FMI {fmi}.0 fuzz (exit {res.returncode})"
        host = compile_host(work, fmi)
        folder = Path(args[1])
        res = subprocess.run(host_command(host, fmu, folder, rounds=2), capture_output=True, text=True, timeout=300)
        if res.returncode:
            return f"FMI {fmi}.0 minimal host (exit {res.returncode})"
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fmus", type=Path, help="a build folder (auv-cosim build); default: a fresh build")
    parser.add_argument("--sequences", type=int, default=300)
    parser.add_argument("--only", action="append", help="run only this mutant (by name)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="shim_mutants_"))
    fmus = args.fmus
    if fmus is None:
        from fmus.build import build

        fmus = work / "fmus"
        build(fmus, versions=(2, 3))
    hosts = ShimHosts(work / "hosts")
    survivors = []
    chosen = {k: v for k, v in MUTANTS.items() if not args.only or k in args.only}
    for k, (name, (file, original, mutated)) in enumerate(chosen.items()):
        sources = work / f"mutant{k}"
        sources.mkdir()
        for path in (ROOT / "fmus").glob("loader*"):
            shutil.copy(path, sources)
        text = (sources / file).read_text()
        if text.count(original) != 1:
            raise SystemExit(f"mutant {name!r}: its original text is in {file} {text.count(original)} times, not once")
        (sources / file).write_text(text.replace(original, mutated))
        try:
            verdict = killed_by(ShimHosts(sources / "hosts", sources=sources, hosts=hosts), fmus, args.sequences,
                                sources)
        except subprocess.CalledProcessError as err:
            verdict = f"does not compile ({err.stderr.decode()[:200] if err.stderr else err})"
        print(f"{'killed ' if verdict else 'SURVIVED'} {name}: {verdict or 'no check failed'}", flush=True)
        if not verdict:
            survivors.append(name)
    print(f"mutants: {len(chosen) - len(survivors)} of {len(chosen)} killed; survivors: {survivors or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
