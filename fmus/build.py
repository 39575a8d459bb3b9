"""Build the project's FMUs, FMI 2.0 into OUT_DIR and FMI 3.0 into OUT_DIR/fmi3:
``python -m fmus.build [OUT_DIR]``.

An FMU is assembled here from parts: the native binary of pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0),
the FMI-to-Python bridge; our loader shim in front of it (``fmus/loader*.c``); the bundle of Python
modules its slave imports (``fmus/bundle.py``: standard library only, under a package name of its
own); the model description its slave class writes; and its documentation. The builders of pythonfmu
and pythonfmu3 are not used: they copy the runtime under its generic name beside the script and insist
on the installed base class, which would put generic top-level modules into every host again.
"""

from __future__ import annotations

import html
import importlib
import importlib.util
import json
import os
import py_compile
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy

from plant.native import library_name

from .bundle import collect

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_OUT = HERE / "build"


@dataclass(frozen=True)
class FmuRecipe:
    name: str  # model name and identifier
    shell: str  # module of the slave class
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FmiVersion:
    """What differs between an FMI 2.0 and an FMI 3.0 build of the same model."""

    number: int
    runtime: str  # the package whose binary bridges FMI and Python
    adapter: str  # our module adapting the variable table to that runtime
    base: str  # the runtime's slave base class, as the adapter module names it
    windows: str  # the folder under binaries/ for Windows
    token: str  # the model description's attribute for the build's identity
    subfolder: str  # where the build goes, under the output folder

    @property
    def platform(self) -> str:
        """The folder under binaries/ for Linux, where the adapter looks for the loader shim."""
        return getattr(importlib.import_module(f"fmus.{self.adapter}"), f"Fmi{self.number}Adapter").BINARIES

    @property
    def shim_sources(self) -> list[Path]:
        return [HERE / "loader.c", HERE / f"loader_fmi{self.number}.c"]


FMI2 = FmiVersion(2, "pythonfmu", "fmi2", "Fmi2Slave", "win64", "guid", "")
FMI3 = FmiVersion(3, "pythonfmu3", "fmi3", "Fmi3Slave", "x86_64-windows", "instantiationToken",
                  "fmi3")
VERSIONS = {2: FMI2, 3: FMI3}


def fmu_folder(out: str | Path, fmi: int) -> Path:
    """Where ``build(out)`` writes the FMUs of FMI version ``fmi`` (2 or 3)."""
    if fmi not in VERSIONS:
        raise ValueError(f"FMI version {fmi!r}: choose 2 or 3")
    return Path(out) / VERSIONS[fmi].subfolder


# What every FMU declares: it runs in-process with no tool behind it (needsExecutionTool="false";
# the Python runtime is a library dependency, loaded by the shim), and its state can be saved,
# restored and serialised (TableSlave pickles its model objects).
OPTIONS = {"needsExecutionTool": False, "canHandleVariableCommunicationStepSize": True,
           "canGetAndSetFMUstate": True, "canSerializeFMUstate": True}

RECIPES = (
    FmuRecipe("AuvPlant", "fmus.auv_plant_fmu"),
    FmuRecipe("StaController", "fmus.sta_controller_fmu", {"canHandleVariableCommunicationStepSize": False}),
    FmuRecipe("Trajectory", "fmus.trajectory_fmu"),
    FmuRecipe("Disturbance", "fmus.disturbance_fmu"),
)

# The module the runtime's binary imports by the name in resources/slavemodule.txt. It composes the FMU's
# class from the bundled model, adapter and base class, and keeps nothing else of type `type` in its
# namespace: pythonfmu takes the class from there, pythonfmu3 by a pattern on this text.
_SLAVE_SCRIPT = '''\
"""{name} (FMI {fmi}.0): the module {runtime} loads; the model is {package}.{shell}.{name}."""
{preamble}from {package}.{shell_package} import {shell_module} as _model  # noqa: E402
from {package}.fmus import {adapter} as _adapter  # noqa: E402


class {name}(_adapter.{adapter_class}, _model.{name}, _adapter.{base}):
    __doc__ = _model.{name}.__doc__
'''
# pythonfmu executes the script again in its module's namespace on every fmi2Instantiate, then releases
# one reference to that namespace that it never took (PyModule_GetDict's result is borrowed). Keeping
# one reference per execution balances it, so the namespace outlives the module.
_FMI2_PREAMBLE = 'globals().setdefault("_namespace_references", []).append(globals())\n'


def runtime_binaries(fmi: FmiVersion = FMI2) -> Path:
    """The folder of the runtime's prebuilt binaries, one subfolder per platform."""
    spec = importlib.util.find_spec(fmi.runtime)
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(f"{fmi.runtime} is not installed; it is needed to build FMI {fmi.number}.0 FMUs")
    return Path(next(iter(spec.submodule_search_locations))) / "resources" / "binaries"


def python_library() -> tuple[str, str]:
    """Path and soname of the shared libpython of the interpreter that builds the FMUs."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise RuntimeError(
            f"{sys.executable} is a statically linked Python: non-Python FMI hosts need a shared libpython "
            "(build Python with --enable-shared, or use your distribution's python3)")
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    return str(Path(sysconfig.get_config_var("LIBDIR")) / soname), soname


def compile_loader(out: Path, real_binary: str, libpython: str, soname: str, fmi: FmiVersion = FMI2,
                   defines: dict | None = None) -> Path:
    """Compile the loader shim (fmus/loader*.c) that brings a libpython and forwards to ``real_binary``."""
    compiled = subprocess.run(
        ["cc", "-shared", "-fPIC", "-O2", "-fvisibility=hidden", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
         f'-DLIBPYTHON="{libpython}"', f'-DLIBPYTHON_SONAME="{soname}"', f'-DREAL_BINARY="{real_binary}"',
         *(f"-D{k}={v}" for k, v in (defines or {}).items()),
         *map(str, fmi.shim_sources), "-o", str(out), "-ldl"],
        capture_output=True, text=True,
    )
    if compiled.returncode != 0:
        raise RuntimeError(f"compiling the loader shim failed (a C compiler 'cc' is needed to build the FMUs):\n"
                           f"{compiled.stderr}")
    return out


# The models' compiled kernels: the modules that load each (the kernel goes into its folder in the bundle),
# its name, and the function of the tree's own code that writes its C (plant/ccode.py translates the models'
# Python). IEEE double as the interpreter computes it: no fast-math, no FMA contraction, and libm's own sin,
# cos, tan, exp, log, fmod and pow rather than the compiler's folded or fused (sincos) versions.
KERNELS = ((("plant.auv",), "plant", "plant.ccode:plant_source"),
           (("controller.laws", "controller.trajectory", "controller.disturbance"), "controller",
            "controller.ccode:controller_source"))
KERNEL_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-ffp-contract=off", "-fno-fast-math",
                "-fno-builtin-sin", "-fno-builtin-cos", "-fno-builtin-tan", "-fno-builtin-exp", "-fno-builtin-log",
                "-fno-builtin-fmod", "-fno-builtin-pow")


def kernel_sources(root: str | Path = ROOT) -> dict[str, str]:
    """The C of each kernel, written by the code of the tree at ``root`` (not this process's imports)."""
    script = ("import importlib, json, sys\n"
              "out = {}\n"
              "for name, spec in json.loads(sys.argv[1]):\n"
              "    module, function = spec.split(':')\n"
              "    out[name] = getattr(importlib.import_module(module), function)()\n"
              "print(json.dumps(out))\n")
    done = subprocess.run([sys.executable, "-c", script, json.dumps([(k, spec) for _, k, spec in KERNELS])],
                          cwd=str(root), capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"writing the kernels' C from {root} failed:\n{done.stderr}")
    return json.loads(done.stdout)


def compile_kernels(out: Path, root: str | Path = ROOT) -> dict[str, Path]:
    """Compile each kernel (KERNELS) of the tree at ``root`` into ``out``; kernel name -> library."""
    libraries = {}
    for name, text in kernel_sources(root).items():
        source = out / f"{name}_kernel.c"
        source.write_text(text)
        library = out / library_name(name)
        compiled = subprocess.run(["cc", *KERNEL_FLAGS, str(source), "-o", str(library), "-lm"],
                                  capture_output=True, text=True)
        if compiled.returncode != 0:
            raise RuntimeError(f"compiling the {name} kernel failed (a C compiler 'cc' is needed to build the "
                               f"FMUs):\n{compiled.stderr}")
        libraries[name] = library
    return libraries


def install_kernels(root: str | Path = ROOT) -> list[Path]:
    """Compile the kernels into the tree's package folders, where the models load them when run directly
    (outside an FMU); returns their paths."""
    paths = []
    with tempfile.TemporaryDirectory(prefix="auv_kernels_") as tmp:
        for (_, name, _), library in zip(KERNELS, compile_kernels(Path(tmp), root).values()):
            target = Path(root) / name / library.name
            staged = target.with_name(f".{target.name}.{os.getpid()}")
            shutil.copyfile(library, staged)
            os.replace(staged, target)  # a new file: a process that has the old one mapped keeps it intact
            paths.append(target)
    return paths


def _describe(recipe: FmuRecipe, fmi: FmiVersion, package: str, script: str, resources: Path,
              digest: str) -> tuple[bytes, bytes, int]:
    """modelDescription.xml, documentation/index.html and the value reference of ``time`` (FMI 3.0;
    else -1), written by the FMU's class as the slave script composes it."""
    sys.path.insert(0, str(resources))
    try:
        cls = getattr(importlib.import_module(script), recipe.name)
        slave = cls(instance_name="build", resources=str(resources))
        root = slave.to_xml({**OPTIONS, **recipe.options})
    finally:
        sys.path.remove(str(resources))
        for name in [m for m in sys.modules if m in (package, script) or m.startswith(package + ".")]:
            del sys.modules[name]
    # the same code gives the same identity: a host can tell two builds apart by it
    root.set(fmi.token, "{" + str(uuid.UUID(digest[:32])) + "}")
    root.set("generationTool", f"auv-cosim ({root.get('generationTool')})")
    ET.indent(root)
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    return xml, documentation(cls, root).encode(), getattr(slave, "time_reference", -1)


# What every page may name by a marker in an FMU's DOCUMENTATION: the paper, and how the FMUs connect.
PAPER = ("Guerrero, Chemori, Creuze and Torres, <i>Robust super-twisting-based disturbance observer for "
         "autonomous underwater vehicles: design, stability analysis, and real-time experiments</i> (J. Guerrero, "
         "Tecnol&oacute;gico Nacional de M&eacute;xico / ITS Abasolo; A. Chemori and V. Creuze, LIRMM, University "
         "of Montpellier, CNRS; J. Torres, CINVESTAV, Mexico City)")
WIRING = """<table><tr><th>from</th><th>to</th><th>notes</th></tr>
<tr><td>AuvPlant (or your plant) <code>y.x .. y.psi</code>, <code>y.u .. y.r</code></td>
<td>StaController <code>eta.*</code>, <code>nu.*</code></td>
<td>measured NED pose (m, rad; z down) and body velocity (m/s, rad/s); a plant without measured outputs gives
its true <code>eta.*</code> and <code>nu.*</code></td></tr>
<tr><td>Trajectory <code>eta_d.*</code>, <code>eta_d_dot.*</code>, <code>eta_d_ddot.*</code></td>
<td>StaController, the same names</td><td>earth-frame references</td></tr>
<tr><td>StaController <code>tau.X .. tau.N</code></td><td>AuvPlant <code>tau.*</code></td>
<td>body-frame force (N) and moment (N m), saturated</td></tr>
<tr><td>Disturbance <code>w.X .. w.N</code></td><td>AuvPlant <code>w.*</code></td><td>body-frame pushes</td></tr>
</table>
<p>Communication step 50 ms (the controller's <code>Ts</code>). No FMU has direct feedthrough, so a host may
step them in any order: Jacobi (all from the outputs of the same instant; set the controller's
<code>delay = 1</code>) or Gauss-Seidel with the controller first (<code>delay = 0</code>).</p>"""


def documentation(cls, root: ET.Element) -> str:
    """The FMU's documentation/index.html (FMI 2.0 section 2.1): what it is, its equations, how it connects,
    its variables with their units."""
    rows = []
    fmi3 = root.get("fmiVersion").startswith("3")
    for sv in root.find("ModelVariables"):
        typed = sv if fmi3 else sv[0]
        rows.append("<tr>" + "".join(f"<td>{html.escape(x)}</td>" for x in (
            sv.get("name"), sv.get("causality", "local"), sv.get("variability", "continuous"), typed.tag,
            typed.get("start", ""), typed.get("unit", ""), sv.get("description", ""))) + "</tr>")
    body = cls.DOCUMENTATION.replace("<!--paper-->", PAPER).replace("<!--wiring-->", WIRING)
    name = root.get("modelName")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{name}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}td,th{{border:1px solid #ccc;padding:2px 6px}}
table{{border-collapse:collapse;font-size:90%}}pre{{background:#f6f6f6;padding:0.5em;overflow-x:auto}}</style>
</head><body>
<h1>{name}</h1>
<p><b>{html.escape(root.get("description") or "")}</b></p>
{body}
<h2>Running it</h2>
<p>FMI {html.escape(root.get("fmiVersion"))} co-simulation, SI units, radians; variable names follow the
structured naming convention.
The FMU runs Python code: it needs a CPython 3.10 or newer shared library (the one it was built with,
the same soname, or libpython3.X.so.1.0 on the library path; set AUV_COSIM_LIBPYTHON to name one)
and nothing else. Build identity {html.escape(root.get("guid") or root.get("instantiationToken"))}.</p>
<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>start</th><th>unit</th>
<th>description</th></tr>
{chr(10).join(rows)}
</table></body></html>
"""


def build_one(recipe: FmuRecipe, out: Path, root: Path = ROOT, fmi: FmiVersion = FMI2,
              kernels: dict[str, Path] | None = None) -> Path:
    """Build one FMU; ``kernels`` (compile_kernels) go inside it beside the modules that load them."""
    beside = {module: {kernels[name].name: kernels[name].read_bytes()} for modules, name, _ in KERNELS
              for module in modules if name in (kernels or {})}
    bundle = collect([recipe.shell, f"fmus.{fmi.adapter}"], root, recipe.name, beside)
    script = f"{bundle.package}_fmu"
    binaries = runtime_binaries(fmi)
    libpython, soname = python_library()
    shell_package, _, shell_module = recipe.shell.rpartition(".")
    text = _SLAVE_SCRIPT.format(
        name=recipe.name, fmi=fmi.number, runtime=fmi.runtime, package=bundle.package, shell=recipe.shell,
        shell_package=shell_package, shell_module=shell_module, adapter=fmi.adapter,
        adapter_class=f"Fmi{fmi.number}Adapter", base=fmi.base, preamble=_FMI2_PREAMBLE if fmi is FMI2 else "")
    with tempfile.TemporaryDirectory(prefix="auv_fmu_") as tmp:
        resources = Path(tmp) / "resources"
        bundle.write(resources)
        (resources / f"{script}.py").write_text(text)
        xml, doc, time_reference = _describe(recipe, fmi, bundle.package, script, resources, bundle.digest)
        real = f"{recipe.name}.{fmi.runtime}.so"
        shim = compile_loader(Path(tmp) / f"{recipe.name}.so", real, libpython, soname, fmi,
                              {"TIME_VR": time_reference} if fmi is FMI3 else None)
        path = out / f"{recipe.name}.fmu"
        staged = Path(tmp) / "fmu.zip"
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.writestr("documentation/index.html", doc)
            z.write(shim, f"binaries/{fmi.platform}/{recipe.name}.so")
            z.write(binaries / fmi.platform / "libpythonfmu-export.so", f"binaries/{fmi.platform}/{real}")
            z.write(binaries / fmi.windows / "pythonfmu-export.dll", f"binaries/{fmi.windows}/{recipe.name}.dll")
            z.writestr("resources/slavemodule.txt", script)
            z.writestr(f"resources/{script}.py", text)
            for rel, data in bundle.files.items():
                z.writestr(f"resources/{bundle.package}/{rel}", data)
            for rel, data in _bytecode(bundle, Path(tmp) / "bytecode").items():
                z.writestr(f"resources/{bundle.package}/{rel}", data)
        shutil.move(staged, path)
    return path


def _bytecode(bundle, folder: Path) -> dict[str, bytes]:
    """The bundle's modules compiled by this interpreter, as the ``__pycache__`` entries an import looks for,
    checked against their source's hash rather than its time (unzipping does not keep times). A host on this
    Python minor version imports them without compiling, which was the largest part of loading the four FMUs
    in a fresh process (69 of 178 ms); any other compiles the source, as without them."""
    root = bundle.write(folder)
    compiled = {}
    for rel in bundle.files:
        if rel.endswith(".py"):
            cache = Path(importlib.util.cache_from_source(rel))
            py_compile.compile(str(root / rel), cfile=str(root / cache), dfile=f"{bundle.package}/{rel}",
                               doraise=True, invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
            compiled[cache.as_posix()] = (root / cache).read_bytes()
    return compiled


def build(out_dir: str | Path = DEFAULT_OUT, names: list[str] | None = None, root: str | Path = ROOT,
          versions=(2, 3)) -> list[Path]:
    """Build the FMUs (all, or those named) of each FMI version in ``versions`` from the source tree at
    ``root``: FMI 2.0 into ``out_dir``, FMI 3.0 into ``out_dir/fmi3``."""
    unknown = set(names or ()) - {r.name for r in RECIPES}
    if unknown:
        raise ValueError(f"unknown FMU {sorted(unknown)}; known: {[r.name for r in RECIPES]}")
    paths = []
    with tempfile.TemporaryDirectory(prefix="auv_kernels_") as tmp:
        kernels = compile_kernels(Path(tmp), root)
        for number in versions:
            out = fmu_folder(out_dir, number)
            out.mkdir(parents=True, exist_ok=True)
            paths += [build_one(r, out, Path(root), VERSIONS[number], kernels) for r in RECIPES
                      if not names or r.name in names]
    return paths


if __name__ == "__main__":
    for p in build(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_OUT):
        print(p)
