"""Build the project's FMUs: ``python -m fmus.build [OUT_DIR]``.

An FMU is assembled here from parts: pythonfmu's native binary (the FMI-to-Python bridge), our loader
shim in front of it (``fmus/loader.c``), the bundle of Python modules its slave imports
(``fmus/bundle.py``: standard library only, under a package name of its own), the model description
its slave class writes, and its documentation. pythonfmu's own builder is not used: it copies
pythonfmu under its generic name beside the script and insists on the installed base class, which
would put generic top-level modules into every host again.
"""

from __future__ import annotations

import html
import importlib
import importlib.util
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

from .bundle import collect

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_OUT = HERE / "build"


@dataclass(frozen=True)
class FmuRecipe:
    name: str  # model name and identifier
    shell: str  # module of the slave class
    options: dict = field(default_factory=dict)


# What every FMU declares: it runs in-process with no tool behind it (needsExecutionTool="false";
# the Python runtime is a library dependency, loaded by the shim), and its state can be saved,
# restored and serialised (TableSlave pickles its model objects).
OPTIONS = {"needsExecutionTool": False, "canGetAndSetFMUstate": True, "canSerializeFMUstate": True}

RECIPES = (
    FmuRecipe("AuvPlant", "fmus.auv_plant_fmu"),
    FmuRecipe("StaController", "fmus.sta_controller_fmu", {"canHandleVariableCommunicationStepSize": False}),
    FmuRecipe("Trajectory", "fmus.trajectory_fmu"),
    FmuRecipe("Disturbance", "fmus.disturbance_fmu"),
)

# The module pythonfmu imports by the name in resources/slavemodule.txt: one import of the bundled class.
_SLAVE_SCRIPT = '''\
"""{name}: the module pythonfmu loads; the model is {package}.{shell}.{name}."""
# pythonfmu executes this file again in this module's namespace on every fmi2Instantiate, then
# releases one reference to that namespace that it never took (PyModule_GetDict's result is
# borrowed). Keeping one reference per execution balances it, so the namespace outlives the module.
globals().setdefault("_namespace_references", []).append(globals())
from {package}.{shell} import {name}  # noqa: E402, F401
'''


def _pythonfmu_binaries() -> Path:
    spec = importlib.util.find_spec("pythonfmu")
    return Path(next(iter(spec.submodule_search_locations))) / "resources" / "binaries"


def python_library() -> tuple[str, str]:
    """Path and soname of the shared libpython of the interpreter that builds the FMUs."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise RuntimeError(
            f"{sys.executable} is a statically linked Python: non-Python FMI hosts need a shared libpython "
            "(build Python with --enable-shared, or use your distribution's python3)")
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    return str(Path(sysconfig.get_config_var("LIBDIR")) / soname), soname


def compile_loader(out: Path, real_binary: str, libpython: str, soname: str) -> Path:
    """Compile the loader shim (fmus/loader.c) that brings a libpython and forwards to ``real_binary``."""
    compiled = subprocess.run(
        ["cc", "-shared", "-fPIC", "-O2", "-fvisibility=hidden", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
         f'-DLIBPYTHON="{libpython}"', f'-DLIBPYTHON_SONAME="{soname}"', f'-DREAL_BINARY="{real_binary}"',
         str(HERE / "loader.c"), "-o", str(out), "-ldl"],
        capture_output=True, text=True,
    )
    if compiled.returncode != 0:
        raise RuntimeError(f"compiling the loader shim failed (a C compiler 'cc' is needed to build the FMUs):\n"
                           f"{compiled.stderr}")
    return out


def _describe(recipe: FmuRecipe, package: str, resources: Path, digest: str) -> tuple[bytes, bytes]:
    """modelDescription.xml and documentation/index.html, written by the bundled slave class itself."""
    sys.path.insert(0, str(resources))
    try:
        module = importlib.import_module(f"{package}.{recipe.shell}")
        cls = getattr(module, recipe.name)
        slave = cls(instance_name="build", resources=str(resources))
        root = slave.to_xml({**OPTIONS, **recipe.options})
    finally:
        sys.path.remove(str(resources))
        for name in [m for m in sys.modules if m == package or m.startswith(package + ".")]:
            del sys.modules[name]
    # the same code gives the same GUID: a host can tell two builds apart by it
    root.set("guid", "{" + str(uuid.UUID(digest[:32])) + "}")
    root.set("generationTool", f"auv-cosim ({root.get('generationTool')})")
    ET.indent(root)
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    return xml, documentation(cls, module.__doc__ or "", root).encode()


def documentation(cls, module_doc: str, root: ET.Element) -> str:
    """The FMU's documentation/index.html (FMI 2.0 section 2.1): what it is, its equations, its variables."""
    rows = []
    for sv in root.find("ModelVariables"):
        typed = sv[0]
        rows.append("<tr>" + "".join(f"<td>{html.escape(x)}</td>" for x in (
            sv.get("name"), sv.get("causality", "local"), typed.tag, typed.get("start", ""),
            typed.get("unit", ""), sv.get("description", ""))) + "</tr>")
    paragraphs = "".join(f"<p>{html.escape(p.strip())}</p>" for p in (cls.__doc__ or "").split("\n\n") if p.strip())
    notes = "".join(f"<p>{html.escape(p.strip())}</p>" for p in getattr(cls, "DOCUMENTATION", "").split("\n\n")
                    if p.strip())
    name = root.get("modelName")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{name}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}td,th{{border:1px solid #ccc;padding:2px 6px}}
table{{border-collapse:collapse;font-size:90%}}</style></head><body>
<h1>{name}</h1>
<p>{html.escape(module_doc.strip())}</p>
{paragraphs}{notes}
<p>FMI 2.0 co-simulation, SI units, radians; variable names follow the structured naming convention.
The FMU runs Python code: it needs a CPython 3.10 or newer shared library (the one it was built with,
the same soname, or libpython3.X.so.1.0 on the library path; set AUV_COSIM_LIBPYTHON to name one)
and nothing else. GUID {html.escape(root.get("guid"))}.</p>
<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>type</th><th>start</th><th>unit</th><th>description</th></tr>
{chr(10).join(rows)}
</table></body></html>
"""


def build_one(recipe: FmuRecipe, out: Path, root: Path = ROOT) -> Path:
    bundle = collect(recipe.shell, root, recipe.name)
    script = f"{bundle.package}_fmu"
    binaries = _pythonfmu_binaries()
    libpython, soname = python_library()
    with tempfile.TemporaryDirectory(prefix="auv_fmu_") as tmp:
        resources = Path(tmp) / "resources"
        bundle.write(resources)
        xml, doc = _describe(recipe, bundle.package, resources, bundle.digest)
        real = f"{recipe.name}.pythonfmu.so"
        shim = compile_loader(Path(tmp) / f"{recipe.name}.so", real, libpython, soname)
        path = out / f"{recipe.name}.fmu"
        staged = Path(tmp) / "fmu.zip"
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.writestr("documentation/index.html", doc)
            z.write(shim, f"binaries/linux64/{recipe.name}.so")
            z.write(binaries / "linux64" / "libpythonfmu-export.so", f"binaries/linux64/{real}")
            z.write(binaries / "win64" / "pythonfmu-export.dll", f"binaries/win64/{recipe.name}.dll")
            z.writestr("resources/slavemodule.txt", script)
            z.writestr(f"resources/{script}.py", _SLAVE_SCRIPT.format(name=recipe.name, package=bundle.package,
                                                                      shell=recipe.shell))
            for rel, data in bundle.files.items():
                z.writestr(f"resources/{bundle.package}/{rel}", data)
        shutil.move(staged, path)
    return path


def build(out_dir: str | Path = DEFAULT_OUT, names: list[str] | None = None, root: str | Path = ROOT) -> list[Path]:
    """Build the FMUs (all, or those named) into ``out_dir`` from the source tree at ``root``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    unknown = set(names or ()) - {r.name for r in RECIPES}
    if unknown:
        raise ValueError(f"unknown FMU {sorted(unknown)}; known: {[r.name for r in RECIPES]}")
    return [build_one(r, out, Path(root)) for r in RECIPES if not names or r.name in names]


if __name__ == "__main__":
    for p in build(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_OUT):
        print(p)
