"""ecos (PyPI's ``ecospy``, the Open Simulation Platform's successor engine) run for the user, and systems in
which it runs chosen components in processes of their own or on other machines, through its ``proxyfmu``.

A component whose SSD source is ``proxyfmu://localhost?file=resources/AuvPlant.fmu`` runs in a ``proxyfmu``
process that ecos starts on this host (a Unix socket between them); with ``proxyfmu://HOST:PORT?file=...``
ecos sends the FMU to ``proxyfmu boot --port PORT`` on HOST, which starts a process for the instance on a
TCP port of 7000-9999 (ecos's ``tool/proxyfmu/proxyfmu.cpp``) and tells ecos which.

What this module copes with, so that a user does not meet it (each seen with ecospy 0.7.2):

* the wheel installs ``ecos`` and ``proxyfmu`` without their execute bit: :func:`executables` makes
  runnable copies in the user's cache folder (the installed wheel is left as it is);
* ecos reads a proxied component's Reals in one call whose reply must fit 512 bytes (``proxy_slave.cpp``),
  and its CSV log asks for every variable: 64 Reals or more do not fit (measured: the plant's 157 were
  logged as zeros and frozen values, and ecos exited 0). :func:`write_csv_config` writes the log's
  variables, at most 63 of a proxied component;
* every run from a ``.ssp`` file leaves its extracted copy in the temporary folder, a ``proxyfmu``
  writes ``logs/`` into its working folder, and the ``proxyfmu`` processes of a master that died stay,
  spinning: :class:`Sandbox` gives what it starts a private temporary folder and a session of its own,
  and removes the folder and kills each session by the process id it was started with.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import importlib.util
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .fmu import user_cache
from .master import PROXY_SCHEME
from .scenario import variable_types
from .ssp import NS, System

LOCAL = "local"
# ecos keeps a port in an int16_t (remote_info.hpp): a larger one is read as a negative number
MAX_PORT = 32767
MAX_PROXIED_READS = 63
PR_SET_CHILD_SUBREAPER, PR_GET_CHILD_SUBREAPER = 36, 37  # prctl(2)
_libc = ctypes.CDLL(None)
CSV_NS = "http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig"


def parse_remote(text: str, components: list[str]) -> dict[str, str]:
    """``plant=local`` or ``plant=HOST:PORT[,controller=...]`` as {component: "local" | "HOST:PORT"}."""
    remote = {}
    for item in (i.strip() for i in text.split(",") if i.strip()):
        name, sep, where = (s.strip() for s in item.partition("="))
        host, colon, port = where.rpartition(":")
        if not sep or not (where == LOCAL or (host and colon and port.isdigit() and 0 < int(port) <= MAX_PORT)):
            raise ValueError(f"--remote {item!r}: give component=local (a process of its own on this host) or "
                             f"component=HOST:PORT, the port of 'proxyfmu boot --port PORT' there (1 to {MAX_PORT})")
        if name not in components:
            raise ValueError(f"--remote {item!r}: no component {name!r}; the components are {', '.join(components)}")
        remote[name] = where
    if not remote:
        raise ValueError(f"--remote {text!r}: name at least one component, e.g. plant=local")
    return remote


def proxy_source(source: str, where: str) -> str:
    """The ecos source of an FMU at ``source`` (relative to the SSD) run ``where`` (``local`` or HOST:PORT)."""
    return f"{PROXY_SCHEME}{'localhost' if where == LOCAL else where}?file={source}"


def proxy(ssd: str | Path, remote: dict[str, str]) -> Path:
    """Rewrite the sources of the components ``remote`` names, in an SSD file or an ``.ssp`` archive."""
    ssd = Path(ssd)
    if ssd.suffix != ".ssp":
        ssd.write_text(_proxied(ssd.read_text(), remote))
        return ssd
    staged = ssd.with_name(f".{ssd.name}.{os.getpid()}")
    with zipfile.ZipFile(ssd) as packed, zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as out:
        for item in packed.infolist():
            data = packed.read(item)
            if item.filename == "SystemStructure.ssd":
                data = _proxied(data.decode(), remote).encode()
            out.writestr(item, data)
    staged.replace(ssd)
    return ssd


def _proxied(text: str, remote: dict[str, str]) -> str:
    root = ET.fromstring(text)
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        if comp.get("name") in remote:
            comp.set("source", proxy_source(comp.get("source"), remote[comp.get("name")]))
    return ET.tostring(root, encoding="unicode", xml_declaration=True)


def write_csv_config(path: str | Path, outputs: dict[str, list[str]], proxied: dict | set) -> Path:
    """An ecos CsvConfig that logs ``outputs`` (component -> variable names), at most 63 of each proxied
    component: ecos asks a proxy for all of them in one call."""
    path = Path(path)
    root = ET.Element(f"{{{CSV_NS}}}CsvConfig")
    components = ET.SubElement(root, f"{{{CSV_NS}}}components")
    for name, variables in outputs.items():
        comp = ET.SubElement(components, f"{{{CSV_NS}}}component", {"name": name})
        for v in variables[:MAX_PROXIED_READS] if name in proxied else variables:
            ET.SubElement(comp, f"{{{CSV_NS}}}variable", {"name": v})
    ET.register_namespace("ecos", CSV_NS)
    ET.indent(root)
    path.write_text(ET.tostring(root, encoding="unicode", xml_declaration=True))
    return path


def export_remote(out: Path, system: System, remote: dict[str, str]) -> str:
    """Make ``system``, written at ``out`` (.ssd or .ssp), run the components ``remote`` names through proxyfmu
    (:func:`parse_remote`), and write its CsvConfig beside it (``<out>.CsvConfig.xml``). Returns the command
    that runs it in ecos."""
    proxy(out, remote)
    types = variable_types({c.name: system.fmu_path(c) for c in system.components})
    outputs = {c.name: [v for (comp, v), (causality, _, _) in types.items() if comp == c.name and causality == "output"]
               for c in system.components}
    config = write_csv_config(out.with_name(f"{out.stem}.CsvConfig.xml"), outputs, remote)
    return (f"{sys.executable} -m cosim.ecos ecos simulate --path {out} --stepSize {system.step_size!r} "
            f"--stopTime {system.stop_time!r} --parameterSet default --csvConfig {config}")


# -- running ecos ----------------------------------------------------------------------------------------------
def executables() -> Path:
    """A folder in the user's cache with runnable copies of the ecospy wheel's ``ecos`` and ``proxyfmu``."""
    spec = importlib.util.find_spec("ecospy")  # not imported: its library needs libtbb on the library path
    if spec is None or spec.origin is None:
        raise FileNotFoundError("ecos is not installed: pip install ecospy tbb")
    wheel = Path(spec.origin).parent / "binaries"
    folder = user_cache() / f"ecos-{importlib.metadata.version('ecospy')}"
    for name in ("ecos", "proxyfmu"):
        copy = folder / name
        if not copy.exists() or copy.stat().st_size != (wheel / name).stat().st_size:
            folder.mkdir(parents=True, exist_ok=True)
            staged = folder / f".{name}.{os.getpid()}"
            shutil.copyfile(wheel / name, staged)
            staged.chmod(0o755)
            staged.replace(copy)  # atomic: another process may be starting the old one
    return folder


class Sandbox:
    """Where ecos and proxyfmu run: a private temporary folder (their TMPDIR, and the working folder unless
    told otherwise), the runnable executables first on PATH, ecospy's libtbb on the library path.

    Each process starts a session of its own, which the proxyfmu processes it starts share. :meth:`close`
    waits for every such session to end, up to ``grace`` seconds, then kills what is left of it by the id
    of the process that began it. This process is made the sub-reaper of its descendants, so the proxies
    of an ecos that ended come back to it to be reaped (else they stay as zombies of the system's init),
    until :meth:`close`.
    A proxy killed that way leaves its Unix socket in /tmp (proxyfmu's own choice, not TMPDIR): the sockets
    its log names are removed too."""

    def __init__(self, grace: float = 5.0):
        library = os.pathsep.join(p for p in (str(Path(sys.prefix) / "lib"), os.environ.get("LD_LIBRARY_PATH")) if p)
        path = f"{executables()}{os.pathsep}{os.environ.get('PATH', '')}"
        self._subreaper = ctypes.c_int()
        _libc.prctl(PR_GET_CHILD_SUBREAPER, ctypes.byref(self._subreaper), 0, 0, 0)
        _libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
        self.folder = Path(tempfile.mkdtemp(prefix="auv-cosim-ecos-"))
        self.env = {**os.environ, "PATH": path, "LD_LIBRARY_PATH": library, "TMPDIR": str(self.folder)}
        self.grace = grace
        self.processes: list[tuple[subprocess.Popen, Path]] = []

    def start(self, command: list[str], cwd: str | Path | None = None, **popen) -> subprocess.Popen:
        cwd = Path(cwd or self.folder)
        process = subprocess.Popen(command, cwd=cwd, env=self.env, start_new_session=True, **popen)
        self.processes.append((process, cwd))
        return process

    def close(self) -> None:
        end = time.monotonic() + self.grace
        for process, cwd in self.processes:
            while _running(process) and time.monotonic() < end:
                time.sleep(0.02)
            if _running(process):
                os.killpg(process.pid, signal.SIGKILL)
            while _running(process):
                time.sleep(0.02)
            for log in (cwd / "logs").glob("*.txt"):
                for socket in re.findall(r"using file '([^']+)'", log.read_text(errors="replace")):
                    if Path(socket).is_socket():
                        Path(socket).unlink()
        shutil.rmtree(self.folder, ignore_errors=True)
        _libc.prctl(PR_SET_CHILD_SUBREAPER, self._subreaper.value, 0, 0, 0)

    def __enter__(self) -> Sandbox:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def session(sid: int) -> dict[int, str]:
    """The processes of the session ``sid``: pid -> state (``Z`` for a zombie, one that ended unreaped)."""
    members = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
        except OSError:  # it ended meanwhile
            continue
        if int(fields[3]) == sid:
            members[int(stat.parent.name)] = fields[0]
    return members


def _running(process: subprocess.Popen) -> bool:
    """Whether the session ``process`` began has a process left, after reaping those that ended."""
    process.poll()
    members = session(process.pid)
    for pid, state in members.items():
        if state == "Z" and pid != process.pid:
            try:
                os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:  # an orphan of another reaper: it is not left to us
                pass
    return any(state != "Z" or pid == process.pid and process.returncode is None for pid, state in members.items())


def main(argv: list[str] | None = None) -> int:
    """``python -m cosim.ecos ecos|proxyfmu ARGS``: the wheel's executable in a sandbox, in this folder."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in ("ecos", "proxyfmu"):
        print("usage: python -m cosim.ecos ecos|proxyfmu [ARGS...], e.g. ecos simulate --path s2.ssp --stepSize "
              "0.05 --stopTime 70 --parameterSet default --csvConfig s2.CsvConfig.xml", file=sys.stderr)
        return 2
    with Sandbox() as sandbox:
        process = sandbox.start([str(executables() / argv[0]), *argv[1:]], cwd=os.getcwd())
        try:
            return process.wait()
        except KeyboardInterrupt:
            return 130


if __name__ == "__main__":
    sys.exit(main())
