"""What an FMU carries of our Python code: the modules its slave imports, under a name of its own.

Starting from a slave's shell module (``fmus.auv_plant_fmu``) and its FMI version's adapter
(``fmus.fmi2`` or ``fmus.fmi3``), the import statements are followed through the project's packages
and the runtime of pythonfmu or pythonfmu3; exactly those modules are bundled, so a
module that needs numpy (``plant/dynamics.py``, the matrix reference forms) never enters an FMU.
Every import between bundled modules is rewritten as a relative import, and the bundle sits in a
package named after the FMU and a digest of the bundled text. Two FMUs, or two builds of one FMU
with different code, therefore never share a module in a host process, and nothing an FMU imports
can come from the host's own ``plant``, ``controller``, ``pythonfmu`` or ``pythonfmu3``.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from dataclasses import dataclass
from pathlib import Path

PROJECT_PACKAGES = ("plant", "controller", "fmus")
# the FMI 2.0 and 3.0 runtimes: slave base classes and variable types; their builders stay behind
RUNTIME_PACKAGES = ("pythonfmu", "pythonfmu3")
# data a bundled module reads when it is first imported, as (module, glob) pairs
DATA = {"plant.parameters": ("vehicles/*.json",)}
# a runtime's __init__ imports its builder (and with it argparse, zipfile, ...): the bundle imports
# the runtime modules directly and gets this package file instead
RUNTIME_INIT = '"""The runtime part of {}, bundled with this FMU."""\n'


class BundleError(RuntimeError):
    """A bundled module imports something the bundle cannot carry as it is."""


@dataclass(frozen=True)
class Bundle:
    package: str  # the bundle's top-level package, e.g. auvplant_3f9a0c1b2d4e
    files: dict[str, bytes]  # path inside the package -> content
    digest: str  # sha256 of the bundled files

    def write(self, folder: Path) -> Path:
        """Write the package into ``folder``; returns its directory."""
        root = folder / self.package
        for rel, data in self.files.items():
            path = root / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        return root


def _roots(project_root: Path) -> dict[str, Path]:
    roots = {p: project_root / p for p in PROJECT_PACKAGES}
    for runtime in RUNTIME_PACKAGES:
        spec = importlib.util.find_spec(runtime)
        if spec is None or not spec.submodule_search_locations:
            raise BundleError(f"{runtime} is not installed; it is needed to build the FMUs")
        roots[runtime] = Path(next(iter(spec.submodule_search_locations)))
    return roots


def _source(module: str, roots: dict[str, Path]) -> tuple[Path, bool] | None:
    """(file, is_package) of a bundlable module, or None if it is not one of ours."""
    top, *rest = module.split(".")
    if top not in roots:
        return None
    base = roots[top].joinpath(*rest)
    if (base / "__init__.py").is_file():
        return base / "__init__.py", True
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py"), False
    return None


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    parts = module.split(".") if is_package else module.split(".")[:-1]
    parts = parts[: len(parts) - node.level + 1]
    return ".".join(parts + ([node.module] if node.module else []))


def _level(module: str, is_package: bool) -> int:
    """The relative-import level that reaches the bundle's package from ``module`` inside it."""
    return len(module.split(".")) - (0 if is_package else 1) + 1


def _rewrite(text: str, edits: list[tuple[ast.ImportFrom, str]]) -> str:
    lines = text.splitlines(keepends=True)
    for node, statement in sorted(edits, key=lambda e: (e[0].lineno, e[0].col_offset), reverse=True):
        first, last = node.lineno - 1, node.end_lineno - 1
        head, tail = lines[first][: node.col_offset], lines[last][node.end_col_offset:]
        lines[first: last + 1] = [head + statement + tail]
    return "".join(lines)


def collect(modules: list[str], project_root: Path, name: str, beside: dict[str, dict[str, bytes]] | None = None) \
        -> Bundle:
    """The bundle of ``modules`` (e.g. ``fmus.auv_plant_fmu``, ``fmus.fmi3``) and what they import, for
    FMU ``name``. ``beside`` maps a module to files (name -> content) that go into its folder when it is
    bundled: the compiled kernels (fmus/build.py)."""
    roots = _roots(project_root)
    files: dict[str, bytes] = {}
    pending, seen = list(modules), set()
    while pending:
        module = pending.pop()
        if module in seen:
            continue
        seen.add(module)
        found = _source(module, roots)
        if found is None:
            raise BundleError(f"cannot bundle {module!r}: no such module in {sorted(roots)}")
        path, is_package = found
        # the packages a module lives in are imported before it
        parents = module.split(".")[:-1]
        pending += [".".join(parents[: i + 1]) for i in range(len(parents))]
        text = RUNTIME_INIT.format(module) if module in RUNTIME_PACKAGES else path.read_text()
        tree = ast.parse(text, filename=str(path))
        edits = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                ours = [a.name for a in node.names if a.name.split(".")[0] in roots]
                if ours:
                    raise BundleError(f"{path}:{node.lineno}: 'import {ours[0]}' cannot be bundled; "
                                      "use 'from ... import ...'")
            if not isinstance(node, ast.ImportFrom):
                continue
            target = _absolute(node, module, is_package)
            if target.split(".")[0] not in roots:
                continue
            if node not in tree.body:
                raise BundleError(f"{path}:{node.lineno}: import of {target} inside a function or block: a "
                                  "bundled module imports what it needs when it is itself imported")
            pending.append(target)
            pending += [f"{target}.{a.name}" for a in node.names if _source(f"{target}.{a.name}", roots)]
            if not node.level:
                aliases = ", ".join(a.name if a.asname is None else f"{a.name} as {a.asname}" for a in node.names)
                edits.append((node, f"from {'.' * _level(module, is_package)}{target} import {aliases}"))
        rel_path = Path(*module.split(".")[:-1 if not is_package else None]) / path.name
        files[rel_path.as_posix()] = _rewrite(text, edits).encode()
        for pattern in DATA.get(module, ()):
            for data in sorted(path.parent.glob(pattern)):
                files[(rel_path.parent / data.relative_to(path.parent)).as_posix()] = data.read_bytes()
        for file_name, data in (beside or {}).get(module, {}).items():
            files[(rel_path.parent / file_name).as_posix()] = data
    digest = hashlib.sha256()
    for rel in sorted(files):
        digest.update(rel.encode() + b"\0" + files[rel] + b"\0")
    hexdigest = digest.hexdigest()
    return Bundle(f"{name.lower()}_{hexdigest[:12]}", dict(sorted(files.items())), hexdigest)
