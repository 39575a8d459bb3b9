"""Run an SSP system in the Open Simulation Platform's libcosim (``libcosimpy``), an independent C++
FMI master, and log the same columns as :func:`cosim.master.run_system` for comparison.

libcosim's fixed-step algorithm steps every component, then transfers each output to the inputs
connected to it: the Jacobi scheme, which is why our `--algorithm jacobi` matches it. It runs in this process,
as often as asked: the FMUs own their code, so loading them again after libcosim deleted its
extracted copies is safe.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

NANO = 1_000_000_000


def run_with_libcosim(ssd: str | Path, stop_time: float, timings: dict | None = None,
                      log_level: str = "WARNING") -> np.ndarray:
    """Outputs of every component at t_1 .. t_N (libcosim logs after each step), as a structured array.
    ``timings``, if given, receives libcosim's ``load`` and ``loop`` seconds. libcosim logs to stdout from
    ``log_level`` up (``TRACE``, ``DEBUG``, ``INFO``, ``WARNING``, ``ERROR``, ``FATAL``): left to itself it
    prints about 130 debug lines a run."""
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from .ssp import read_ssd

    timings = {} if timings is None else timings
    log_output_level(CosimLogLevel[log_level.upper()])
    start = time.perf_counter()
    system = read_ssd(ssd)
    steps = int(round((stop_time - system.start_time) / system.step_size))
    execution = CosimExecution.from_ssp_file(str(ssd), int(round(system.step_size * NANO)))
    if execution is None:
        raise RuntimeError(f"libcosim could not load {ssd}")
    observer = CosimObserver.create_time_series(buffer_size=steps + 2)
    execution.add_observer(observer)
    order = [c.name for c in system.components]
    outputs = []
    for name in order:
        index = execution.slave_index_from_instance_name(name)
        for v in execution.slave_variables(index):
            if v.causality == CosimVariableCausality.OUTPUT.value and v.type == CosimVariableType.REAL.value:
                observer.start_time_series(index, v.reference, CosimVariableType.REAL)
                outputs.append((f"{name}.{v.name.decode()}", index, v.reference))
    timings["load"] = time.perf_counter() - start
    start = time.perf_counter()
    if not execution.step(steps):
        raise RuntimeError(f"libcosim failed to step {ssd}")
    timings["loop"] = time.perf_counter() - start
    # the time-series observer samples after each step: rows t_1 .. t_N (not the initial point)
    data = np.empty(steps, dtype=[("time", "f8")] + [(c, "f8") for c, _, _ in outputs])
    for column, index, ref in outputs:
        times, _, values = observer.time_series_real_samples(index, ref, 1, steps)
        if len(values) != steps:
            raise RuntimeError(f"libcosim logged {len(values)} samples of {column}, expected {steps}")
        data[column] = values
        data["time"] = np.asarray(times, float) / NANO
    return data

