"""Hosts we did not write, for the FMU tests: a C program, another Python, another machine."""

from __future__ import annotations

import glob
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import fmpy
from fmpy import extract, read_model_description

from cosim.fmu import FmuInstance

ROOT = Path(__file__).resolve().parent.parent

# per FMU: steps of 50 ms, the output printed, the values set before initialisation
HOST_CASES = {
    "AuvPlant": (20, "eta.z", [("tau.Z", 5.0)]),
    "StaController": (1, "tau.Z", [("eta_d.z", 0.05), ("eta.psi", 0.2)]),
    "Trajectory": (200, "eta_d.z", []),
    "Disturbance": (20, "w.Z", [("pulse1.t0", 0.5), ("pulse1.amplitude", 10.0)]),
}


def with_ctrl_c(cmd: list) -> list:
    """``cmd`` started as a terminal starts it, with Ctrl-C at its default. A shell without job control
    starts background jobs with SIGINT ignored, and children inherit that: a test run so (CI launched
    with ``&``) would otherwise send its interrupts to processes that ignore them."""
    return [sys.executable, "-c", "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
            "os.execv(sys.argv[1], sys.argv[1:])", *map(str, cmd)]

def compile_host(folder: Path, fmi: int = 2, source: str | None = None, flags: tuple = ()) -> Path:
    """A C host of tests/c_host/ compiled into ``folder``: by default the minimal one of FMI version ``fmi``,
    host.c (2) or host3.c (3); ``flags``: the compiler's, beyond the FMI headers (a sanitizer)."""
    source = source or ("host.c" if fmi == 2 else "host3.c")
    exe = folder / (source.removesuffix(".c") + "".join(f.replace("=", "_") for f in flags))
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["cc", "-g", *flags, str(ROOT / "tests" / "c_host" / source), f"-I{headers}",
                    f"-I{ROOT / 'tests' / 'c_host'}", "-ldl", "-lm", "-pthread", "-o", str(exe)], check=True)
    return exe


# Parameters the fuzzer leaves at their start values (none: the plant bounds its latencies, which once let
# exitInitializationMode build a delay line of 1e9 entries)
FUZZ_UNSET: tuple[str, ...] = ()


def variable_spec(fmu: Path, path: Path) -> Path:
    """The variables of ``fmu`` as tests/c_host/api.h reads them (value reference, kind, causality,
    variability: k for FUZZ_UNSET), written to ``path``."""
    rows = [f"{v.valueReference} {v.type[0].lower() if v.type != 'Float64' else 'r'} "
            f"{'n' if v.causality == 'independent' else v.causality[0]} "
            f"{'k' if v.name in FUZZ_UNSET else v.variability[0] if v.causality == 'parameter' else 'c'}"
            for v in read_model_description(str(fmu)).modelVariables]  # FMI 3.0's time too: n, independent
    path.write_text("\n".join(rows) + "\n")
    return path


def shim_binary(fmu: Path, folder: Path, sources: Path = ROOT / "fmus", flags: tuple = ()) -> Path:
    """Extract ``fmu`` into ``folder`` and put in it a loader shim compiled from the loader*.c of ``sources``
    (another checkout's, to compare) with ``flags`` (a sanitizer), instead of the one it was built with; as
    fmus/build.py's compile_loader compiles it otherwise. Returns ``folder``."""
    from fmus.build import VERSIONS, python_library

    md = read_model_description(str(fmu))
    fmi = VERSIONS[int(md.fmiVersion[0])]
    if not folder.exists():
        extract(str(fmu), str(folder))
    identifier = md.coSimulation.modelIdentifier
    shim = next((folder / "binaries").glob(f"*/{identifier}.so"))
    libpython, soname = python_library()
    time_vr = [f"-DTIME_VR={v.valueReference}" for v in md.modelVariables if v.causality == "independent"]
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", "-g", "-fvisibility=hidden", *flags,
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", f'-DLIBPYTHON="{libpython}"',
                    f'-DLIBPYTHON_SONAME="{soname}"', f'-DREAL_BINARY="{identifier}.{fmi.runtime}.so"', *time_vr,
                    str(sources / "loader.c"), str(sources / f"loader_fmi{fmi.number}.c"), "-o", str(shim), "-ldl",
                    "-lm", "-pthread"], check=True, capture_output=True)
    return folder


def _vr(fmu: Path, name: str) -> int:
    return {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}[name]


def host_command(exe: Path, fmu: Path, folder: Path, rounds: int = 1, start: float | None = None,
                 steps: int | None = None) -> list[str]:
    """The C host's command line for one of HOST_CASES, on the FMU extracted into ``folder`` (``start``:
    the start time, FMI 3.0's host only; ``steps``: other than the case's)."""
    case_steps, output, values = HOST_CASES[fmu.stem]
    steps = case_steps if steps is None else steps
    if not folder.exists():
        extract(str(fmu), str(folder))
    md = read_model_description(str(fmu))
    return [str(exe), "-r", str(rounds), *(["-t", repr(start)] if start is not None else []), str(folder),
            md.coSimulation.modelIdentifier, md.guid, str(steps), "0.05",
            str(_vr(fmu, output))] + [f"{_vr(fmu, n)}={v!r}" for n, v in values]


def expected_output(fmu: Path, start: float = 0.0, steps: int | None = None) -> float:
    """What one of HOST_CASES gives through fmpy in this process."""
    case_steps, output, values = HOST_CASES[fmu.stem]
    steps = case_steps if steps is None else steps
    parameters = dict(v for v in values if v[0].startswith("pulse"))
    inputs = [v for v in values if not v[0].startswith("pulse")]
    with FmuInstance(fmu, "py", parameters, start_time=start) as f:
        if inputs:
            f.set([n for n, _ in inputs], [v for _, v in inputs])
        for k in range(steps):
            f.do_step(0.05, start + k * 0.05)  # as the C host counts time
        return float(f.get([output])[0])


# -- a Python host that has nothing but fmpy ---------------------------------------------------------
FMPY_SCRIPT = """\
import json, sys
from fmpy import simulate_fmu
START = {"AuvPlant": {"tau.Z": 5.0, "tau.N": 0.3, "seed": 3}, "StaController": {"eta_d.z": 0.05, "eta.psi": 0.2},
         "Trajectory": {}, "Disturbance": {"pulse1.t0": 0.5, "pulse1.amplitude": 10.0}}
out = {}
for path in sys.argv[1:]:
    folder, file = path.rsplit("/", 2)[-2:]
    r = simulate_fmu(path, stop_time=2.0, step_size=0.05, output_interval=0.05, start_values=START[file[:-4]])
    out[f"{folder}/{file}"] = {n: r[n].tolist() for n in r.dtype.names}
generic = ("plant", "controller", "fmus", "pythonfmu", "pythonfmu3")
mine = sorted(m for m in sys.modules if m.split(".")[0] in generic)
print(json.dumps({"results": out, "generic_modules": mine, "python": sys.version.split()[0]}))
"""


def run_fmpy_script(python: str, fmus: list[Path], env: dict | None = None, wrap=None) -> dict:
    """Run FMPY_SCRIPT with ``python`` on ``fmus`` (optionally through ``wrap``), and return its JSON."""
    script = Path(tempfile.mkdtemp(prefix="fmpy_host_")) / "host.py"
    script.write_text(FMPY_SCRIPT)
    cmd = [python, "-I", str(script)] + [str(f) for f in fmus]
    res = subprocess.run(wrap(cmd) if wrap else cmd, capture_output=True, text=True, env=env, cwd=script.parent)
    assert res.returncode == 0, f"exit {res.returncode}: {res.stderr[-3000:]}"
    return json.loads(res.stdout.strip().splitlines()[-1])


def other_python() -> tuple[str | None, str]:
    """A CPython >= 3.10 of another minor version than this one, with fmpy installed into a venv of its
    own (made once per machine under the temporary folder), or (None, why not)."""
    mine = f"{sys.version_info.major}.{sys.version_info.minor}"
    candidates = sorted(glob.glob(os.path.expanduser("~/.pyenv/versions/3.1[0-9]*/bin/python3.1[0-9]")) +
                        glob.glob("/usr/bin/python3.1[0-9]") + glob.glob("/usr/local/bin/python3.1[0-9]"))
    for python in candidates:
        minor = Path(python).name.removeprefix("python")
        if minor == mine:
            continue
        venv = Path(tempfile.gettempdir()) / "auv-cosim-test-hosts" / f"python{minor}-fmpy{fmpy.__version__}"
        ready = venv / "ready"
        if not ready.exists():
            made = subprocess.run([python, "-m", "venv", "--clear", str(venv)], capture_output=True, text=True)
            if made.returncode != 0:
                continue
            pip = subprocess.run([str(venv / "bin" / "pip"), "install", "--quiet", f"fmpy=={fmpy.__version__}"],
                                 capture_output=True, text=True)
            if pip.returncode != 0:
                return None, f"installing fmpy {fmpy.__version__} for {python} failed: {pip.stderr[-500:]}"
            ready.write_text(python)
        return str(venv / "bin" / "python"), f"{python} ({minor})"
    return None, f"no CPython 3.10+ other than {mine} found among {candidates or 'pyenv and /usr/bin'}"


# -- another machine: the checkout, the build venv and the building interpreter hidden ----------------
def hidden_paths() -> list[Path]:
    paths = {ROOT, Path(sys.prefix).resolve(), Path(sys.base_prefix).resolve()}
    # a folder inside another hidden one disappears with it
    return sorted(p for p in paths if p.is_dir() and not any(q != p and q in p.parents for q in paths))


def namespaces_available() -> tuple[bool, str]:
    probe = subprocess.run(["unshare", "--mount", "sh", "-c", "mount -t tmpfs tmpfs /mnt"], capture_output=True,
                           text=True)
    return probe.returncode == 0, probe.stderr.strip()


def on_another_machine(cmd: list[str], empty_env: bool = True) -> list[str]:
    """``cmd`` in a private mount namespace where hidden_paths() are empty directories, with an empty
    environment (``empty_env``) or PATH only."""
    hide = "".join(f"mount -t tmpfs -o size=1m tmpfs {shlex.quote(str(p))}; " for p in hidden_paths())
    env = "env -i" if empty_env else "env -i PATH=/usr/bin:/bin"
    return ["unshare", "--mount", "sh", "-c",
            f"set -e; mount --make-rprivate /; {hide}exec {env} " + " ".join(map(shlex.quote, cmd))]


# -- two hosts on a private network: network namespaces joined by a veth pair ----------------------------------
ADDRESSES = ("10.231.0.1", "10.231.0.2")  # /30, on the veth pair only, inside namespaces made for it


@contextmanager
def two_hosts():
    """Two network namespaces (this host's master, the other host) joined by a veth pair with ADDRESSES, and
    nothing else: no route leaves them and the host's own network is not touched. Yields their names and
    "", or None and why not where namespaces cannot be made."""
    names = (f"auv{os.getpid()}m", f"auv{os.getpid()}p")
    made: list[str] = []
    try:
        yield _make_hosts(names, made)
    finally:
        for name in made:
            subprocess.run(["ip", "netns", "delete", name], capture_output=True)


def _make_hosts(names, made: list) -> tuple:
    commands = [["ip", "link", "add", "veth0", "netns", names[0], "type", "veth", "peer", "name", "veth0",
                 "netns", names[1]]]
    for name, address in zip(names, ADDRESSES):
        commands += [["ip", "-n", name, "addr", "add", f"{address}/30", "dev", "veth0"],
                     ["ip", "-n", name, "link", "set", "veth0", "up"], ["ip", "-n", name, "link", "set", "lo", "up"]]
    try:
        for name in names:
            res = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
            if res.returncode != 0:
                return None, f"'ip netns add {name}' failed: {res.stderr.strip()}"
            made.append(name)
        for cmd in commands:
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                return None, f"'{' '.join(cmd)}' failed: {res.stderr.strip()}"
    except FileNotFoundError as err:  # no ip(8)
        return None, str(err)
    return names, ""


# -- ecos ----------------------------------------------------------------------------------------------------
ECOS_SCRIPT = """
import json, sys
from ecospy import EcosLib, EcosSimulation
EcosLib.set_log_level("warn")
sim = EcosSimulation(ssp_path=sys.argv[1], step_size=0.05)
sim.init(parameter_set="default")  # the name every binding of our SSD files carries
rows = []
for _ in range(int(sys.argv[2])):
    sim.step(1)
    rows.append([sim.get_time(), sim.get_real("plant::eta.z"), sim.get_real("plant::eta.psi")])
sim.terminate()
sim.free()
print(json.dumps(rows))
"""


def ecos_rows(sandbox, ssp: Path, steps: int, prefix: tuple = (), watched: set | None = None):
    """Time, depth and yaw after each step, from ecospy in a process of ``sandbox`` (cosim.ecos.Sandbox;
    ``prefix``: run it through that command); ``watched`` collects the processes of the sandbox's sessions
    seen while it runs."""
    import numpy as np

    from cosim.ecos import session

    ecos = sandbox.start([*prefix, sys.executable, "-c", ECOS_SCRIPT, str(ssp), str(steps)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while ecos.poll() is None and watched is not None:
        for process, _ in sandbox.processes:
            watched.update(session(process.pid))
        time.sleep(0.05)
    out, err = ecos.communicate(timeout=300)
    assert ecos.returncode == 0, f"exit {ecos.returncode}\n{err[-3000:]}"
    return np.array(json.loads(out.strip().splitlines()[-1]))


# -- the shim driven hard: tests/c_host/shim_host.c, fuzz.c, under sanitizers ------------------------------------
SHIM_TESTS = {  # shim_host.c's tests (a defect of the shim's past each) and the FMI versions they apply to
    "threads": (2, 3), "systemexit": (2, 3), "lasttraceback": (2, 3), "fatal": (2, 3), "afterfatal": (2, 3),
    "escaped": (2, 3), "nullarrays": (2, 3), "nvalues": (3,), "race": (2, 3), "reset": (2,), "integer": (2, 3),
    "format": (2, 3), "retake": (2, 3)}
# What a sanitizer needs, compiling and running. An ASAN host links libstdc++ up front: the runtimes' binaries are
# C++, dlopen'ed later, and ASAN's __cxa_throw interceptor finds no real one otherwise. CPython is never finalised
# in a C host (fmus/loader.c), so everything it allocated is still held at exit: LeakSanitizer's suppressions
# (tests/c_host/lsan.supp) drop a leak with a frame in libpython or a runtime's binary, and what is left is ours.
SANITIZERS = {
    "address": (("-fsanitize=address", "-fno-omit-frame-pointer"), ("-Wl,--no-as-needed", "-lstdc++"),
                {"ASAN_OPTIONS": "detect_leaks=1", "LSAN_OPTIONS": "exitcode=0:print_suppressions=0:"
                 f"suppressions={ROOT / 'tests' / 'c_host' / 'lsan.supp'}"}),
    "thread": (("-fsanitize=thread",), (), {"TSAN_OPTIONS": "halt_on_error=0:exitcode=0"}),
}


def sanitizer_reports(stderr: str) -> list[str]:
    """The sanitizer reports in ``stderr`` (ASAN errors, leaks LSAN did not suppress, TSAN warnings), each as its
    text up to the next blank line."""
    reports, lines = [], stderr.splitlines()
    for i, line in enumerate(lines):
        if "ERROR: AddressSanitizer" in line or "ERROR: LeakSanitizer" in line or "WARNING: ThreadSanitizer" in line:
            end = next((j for j in range(i + 1, len(lines)) if lines[j].startswith("SUMMARY")), len(lines))
            reports.append("\n".join(lines[i:end + 1]))
    return reports


class ShimHosts:
    """shim_host and fuzz compiled into ``folder`` (with a sanitizer's flags, if named), and each FMU extracted
    there with its spec; the shim rebuilt from ``sources`` (fmus/ of this checkout by default) when a sanitizer
    or other sources are asked for, else the one the FMU was built with."""

    def __init__(self, folder: Path, sanitizer: str | None = None, sources: Path | None = None,
                 hosts: ShimHosts | None = None):
        self.folder, self.sanitizer, self.sources = folder, sanitizer, sources
        compile_flags, link, self.env = SANITIZERS[sanitizer] if sanitizer else ((), (), {})
        folder.mkdir(parents=True, exist_ok=True)
        if hosts:  # the same hosts, compiled once, for another shim
            self.shim_host, self.fuzz = hosts.shim_host, hosts.fuzz
        else:
            self.shim_host = compile_host(folder, source="shim_host.c", flags=compile_flags + link)
            self.fuzz = compile_host(folder, source="fuzz.c", flags=compile_flags + link)
        self.compile_flags = compile_flags

    def prepare(self, fmu: Path) -> list[str]:
        """The arguments shim_host and fuzz take after their first: FMI version, folder, identifier, token, spec."""
        md = read_model_description(str(fmu))
        fmi = int(md.fmiVersion[0])
        folder = self.folder / f"{fmu.stem}{fmi}"
        if not folder.exists():
            if self.sanitizer or self.sources:
                shim_binary(fmu, folder, self.sources or ROOT / "fmus", self.compile_flags)
            else:
                extract(str(fmu), str(folder))
            variable_spec(fmu, folder / "spec.txt")
        return [str(fmi), str(folder), md.coSimulation.modelIdentifier, md.guid, str(folder / "spec.txt")]

    def run(self, exe: Path, args: list, timeout: float = 300) -> subprocess.CompletedProcess:
        return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=timeout,
                              env={**os.environ, **self.env})
