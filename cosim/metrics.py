"""The paper's performance criteria computed from logged signals: RMSE (36) and INT (37).

Tracking errors use the plant's true pose against the reference (angles wrapped, reported in deg);
INT integrates the absolute generalised force the plant actually applied (body frame, after
saturation; for small roll and pitch the body Z and N are the earth-frame depth and yaw inputs).
Integrals are trapezoidal over the communication points.
"""

from __future__ import annotations

import numpy as np

DOFS = ("x", "y", "z", "phi", "theta", "psi")
FORCES = ("X", "Y", "Z", "K", "M", "N")
ANGLES = ("phi", "theta", "psi")


def trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def tracking_error(data: np.ndarray, dof: str) -> np.ndarray:
    """eta - eta_d for one DOF, in m or deg (angles wrapped to (-180, 180])."""
    e = data[f"plant.eta.{dof}"] - data[f"trajectory.eta_d.{dof}"]
    if dof in ANGLES:
        e = np.degrees(np.pi - np.mod(np.pi - e, 2 * np.pi))
    return e


def rmse(data: np.ndarray, dof: str) -> float:
    """(36): sqrt(1/T int_0^T e^2 dt)."""
    t = data["time"]
    return float(np.sqrt(trapezoid(tracking_error(data, dof) ** 2, t) / (t[-1] - t[0])))


def integral_abs_input(data: np.ndarray, dof: str) -> float:
    """(37): int |tau| dt of the applied force (N s) or moment (N m s) of one DOF."""
    return trapezoid(np.abs(data[f"plant.tau_applied.{FORCES[DOFS.index(dof)]}"]), data["time"])


METRICS = {"rmse": rmse, "int": integral_abs_input}
METRIC_KINDS = tuple(METRICS)


def compute_metric(data: np.ndarray, name: str) -> float:
    """A metric by its campaign name, ``<kind>.<dof>`` (``rmse.z``, ``int.psi``)."""
    kind, _, dof = name.partition(".")
    return METRICS[kind](data, dof)


def summarize(data: np.ndarray, dofs=("z", "psi")) -> dict:
    """{"rmse": {dof: value}, "int": {dof: value}} in the units of the paper's tables."""
    return {"rmse": {d: rmse(data, d) for d in dofs}, "int": {d: integral_abs_input(data, d) for d in dofs}}
