"""The paper's performance criteria computed from logged signals: RMSE (36) and INT (37); the
command's chatter; the observer's metrics against the true disturbance (``cosim/observer.py``).

Tracking errors use the plant's true pose against the reference (angles wrapped, reported in deg);
``rmse_measured`` uses the measured pose instead (``plant.y.*``), the only one a tank can compute;
INT integrates the absolute generalised force the plant actually applied (body frame, after
saturation; for small roll and pitch the body Z and N are the earth-frame depth and yaw inputs).
Integrals are trapezoidal over the communication points.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np

from .observer import observer_metrics

DOFS = ("x", "y", "z", "phi", "theta", "psi")
FORCES = ("X", "Y", "Z", "K", "M", "N")
ANGLES = ("phi", "theta", "psi")


def trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def tracking_error(data: np.ndarray, dof: str, pose: str = "eta") -> np.ndarray:
    """eta - eta_d for one DOF, in m or deg (angles wrapped to (-180, 180]); ``pose = "y"`` for the
    measured pose's."""
    e = data[f"plant.{pose}.{dof}"] - data[f"trajectory.eta_d.{dof}"]
    if dof in ANGLES:
        e = np.degrees(np.pi - np.mod(np.pi - e, 2 * np.pi))
    return e


def rmse(data: np.ndarray, dof: str, pose: str = "eta") -> float:
    """(36): sqrt(1/T int_0^T e^2 dt)."""
    t = data["time"]
    return float(np.sqrt(trapezoid(tracking_error(data, dof, pose) ** 2, t) / (t[-1] - t[0])))


def max_error(data: np.ndarray, dof: str) -> float:
    """The largest |eta - eta_d| of the run, m or deg."""
    return float(np.max(np.abs(tracking_error(data, dof))))


def applied(data: np.ndarray, dof: str) -> np.ndarray:
    """The force or moment the plant applied in one DOF; on a plant that does not report it (not ours),
    the controller's saturated command."""
    force = FORCES[DOFS.index(dof)]
    name = f"plant.tau_applied.{force}"
    return data[name] if name in data.dtype.names else data[f"controller.tau.{force}"]


def integral_abs_input(data: np.ndarray, dof: str) -> float:
    """(37): int |tau| dt of the applied force (N s) or moment (N m s) of one DOF."""
    return trapezoid(np.abs(applied(data, dof)), data["time"])


def chatter(data: np.ndarray, dof: str) -> float:
    """RMS of the applied force's sample-to-sample change (N or N m per sample): what a law's noise
    and switching cost the thrusters."""
    return float(np.sqrt(np.mean(np.diff(applied(data, dof)) ** 2)))


def _observer(data: np.ndarray, dof: str, key: str) -> float:
    """The observer's ``key`` metric (cosim.observer.observer_metrics)."""
    return observer_metrics(data, dof)[key]


# campaign and tuning metric names: <kind>.<dof>
METRICS = {"rmse": rmse, "rmse_measured": partial(rmse, pose="y"), "emax": max_error, "int": integral_abs_input,
           "chatter": chatter,
           **{f"d_{key}": partial(_observer, key=key) for key in ("converge", "rms", "max", "outside")}}
METRIC_KINDS = tuple(METRICS)
OBSERVER_KINDS = tuple(k for k in METRICS if k.startswith("d_"))  # need the observer's truth (cosim/observer.py)


def needs_observer_truth(metrics) -> bool:
    """Whether any of these metric names reads the observer.* columns that cosim.observer.analyse adds."""
    return any(str(m).partition(".")[0] in OBSERVER_KINDS for m in metrics)
UNITS = {"rmse": ("m", "deg"), "rmse_measured": ("m", "deg"), "emax": ("m", "deg"), "int": ("N s", "N m s"),
         "chatter": ("N", "N m"),
         "d_converge": ("s", "s"),
         "d_rms": ("m/s2", "rad/s2"), "d_max": ("m/s2", "rad/s2"), "d_outside": ("1", "1")}


def unit(name: str) -> str:
    """The unit of a metric named ``<kind>.<dof>``."""
    kind, dof = name.split(".")
    return UNITS[kind][dof in ANGLES]


def compute_metric(data: np.ndarray, name: str) -> float:
    """A metric by its campaign name, ``<kind>.<dof>`` (``rmse.z``, ``int.psi``, ``d_rms.z``)."""
    kind, dof = name.split(".")
    return METRICS[kind](data, dof)


def _plain(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def summarize(data: np.ndarray, dofs=("z", "psi")) -> dict:
    """{"rmse": {dof: value}, "int": ..., "chatter": ..., "observer": {metric: {dof: value}}} in the units
    of the paper's tables (NaN, a metric that does not exist for the run, becomes null)."""
    out = {kind: {d: _plain(METRICS[kind](data, d)) for d in dofs} for kind in ("rmse", "int", "chatter")}
    if "observer.error.z" in data.dtype.names:
        per_dof = {d: observer_metrics(data, d) for d in dofs}
        out["observer"] = {key: {d: _plain(per_dof[d][key]) for d in dofs} for key in next(iter(per_dof.values()))}
    return out
