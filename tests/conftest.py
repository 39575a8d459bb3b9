"""Shared fixtures: the FMUs are built once per test session, fresh, into a temporary folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.fmu import FmuInstance
from fmus.build import build


@pytest.fixture(scope="session")
def fmu_build(tmp_path_factory) -> Path:
    """The build folder: FMI 2.0 FMUs, and FMI 3.0 ones in its fmi3/."""
    out = tmp_path_factory.mktemp("fmus")
    build(out)
    return out


@pytest.fixture(scope="session")
def fmus(fmu_build) -> dict:
    """The FMI 2.0 FMUs by model name."""
    return {p.stem: p for p in sorted(fmu_build.glob("*.fmu"))}


@pytest.fixture(scope="session")
def fmus3(fmu_build) -> dict:
    """The FMI 3.0 FMUs by model name."""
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
