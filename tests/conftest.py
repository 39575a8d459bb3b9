"""Shared fixtures: the FMUs are built once per test session, fresh, into a temporary folder."""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from cosim.fmu import CACHE_ENV, FmuInstance
from fmus.build import build

# An FMU's bundle is a package of its own (auvplant_49db35e6ca7b.plant.auv ...). Under mutmut, the
# FMUs bundle the mutated code, and its trampolines pick the mutant to run by comparing the active
# mutant's module (plant.auv) with the function's __module__, and record which tests reach a function
# under that same name: inside an FMU neither matches, so the original code ran and the calls went
# unseen. Naming the bundled functions after the modules they were bundled from makes the mutants act,
# and count, inside the FMUs too.
_BUNDLED = re.compile(r"[a-z]+_[0-9a-f]{12}\.(.+)")


def _unbundled(function):
    match = _BUNDLED.fullmatch(getattr(function, "__module__", "") or "")
    if match:
        function.__module__ = match.group(1)
    return function


class _UnbundledMutants:
    """A bundled module's table of mutants, handing its functions out under their project module's name."""

    def __init__(self, table: dict):
        self.table = table

    def __getitem__(self, name):
        return _unbundled(self.table[name])

    def get(self, name, default=None):
        return _unbundled(self.table[name]) if name in self.table else default


MUTATION_RUN = os.environ.get("MUTANT_UNDER_TEST") is not None
if MUTATION_RUN:
    from mutmut.mutation import trampoline

    _wrap = trampoline.wrap_in_trampoline

    def _wrap_unbundled(mutants, is_classmethod=False):
        decorate = _wrap(_UnbundledMutants(mutants), is_classmethod)
        return lambda function: decorate(_unbundled(function))

    trampoline.wrap_in_trampoline = _wrap_unbundled


def _mutation_build() -> Path:
    """Under mutmut, one build of the mutated tree (both FMI versions) for all of its mutants (every mutant
    is in it, switched at run time), instead of one per mutant's pytest session: keyed by the sources'
    digest."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in sorted(f for pkg in ("plant", "controller", "fmus") for f in (root / pkg).rglob("*")
                       if f.suffix in (".py", ".json", ".c", ".h") and "build" not in f.parts):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    folder = Path(tempfile.gettempdir()) / "auv-cosim-mutation-fmus" / digest.hexdigest()[:16]
    if not folder.exists():
        staged = folder.with_name(f"{folder.name}.{os.getpid()}")
        build(staged)
        try:
            staged.rename(folder)
        except OSError:  # another mutant's run got there first
            shutil.rmtree(staged, ignore_errors=True)
    return folder


@pytest.fixture(scope="session", autouse=True)
def fmu_cache(tmp_path_factory):
    """The session's own cache of extracted FMUs (its subprocesses inherit it), not the user's."""
    folder = tmp_path_factory.mktemp("fmu-cache")
    before = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = str(folder)
    yield folder
    if before is None:
        os.environ.pop(CACHE_ENV)
    else:
        os.environ[CACHE_ENV] = before


@pytest.fixture(scope="session")
def fmu_build(tmp_path_factory) -> Path:
    """The build folder: the FMI 2.0 FMUs (the FMI 3.0 ones in its fmi3/ once ``fmus3`` is asked for)."""
    if MUTATION_RUN:
        return _mutation_build()
    out = tmp_path_factory.mktemp("fmus")
    build(out, versions=(2,))
    return out


@pytest.fixture(scope="session")
def fmus(fmu_build) -> dict:
    """The FMI 2.0 FMUs by model name."""
    return {p.stem: p for p in sorted(fmu_build.glob("*.fmu"))}


@pytest.fixture(scope="session")
def fmus3(fmu_build) -> dict:
    """The FMI 3.0 FMUs by model name, built beside the FMI 2.0 ones."""
    if not MUTATION_RUN:  # a mutation run's build has them already
        build(fmu_build, versions=(3,))
    return {p.stem: p for p in sorted((fmu_build / "fmi3").glob("*.fmu"))}


def parameter_values(instance: FmuInstance, overrides: dict) -> dict:
    """The parameter values an instance runs with: its start values, then the overrides."""
    values = {}
    for var in instance.md.modelVariables:
        if var.causality == "parameter" and var.type == "Real":
            values[var.name] = float(var.start)
    values.update(overrides)
    return values


def simulate(path, parameters=None, steps=200, dt=0.05, inputs=None, outputs=("eta.z",), name="sut"):
    """Run one FMU alone with constant inputs; returns time and each output, initial point included."""
    with FmuInstance(path, name, parameters or {}) as fmu:
        if inputs:
            fmu.set(list(inputs), list(inputs.values()))
        vrs = fmu.value_references(outputs)
        rows = [fmu.get_real(vrs)]
        for _ in range(steps):
            fmu.do_step(dt)
            rows.append(fmu.get_real(vrs))
        log = {"time": np.arange(steps + 1) * dt, **dict(zip(outputs, np.array(rows).T))}
        log["parameters"] = parameter_values(fmu, parameters or {})
    return log
