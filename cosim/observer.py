"""The observer against the truth: the lumped disturbance the STA observer was meant to estimate.

In simulation the true state is known, so the disturbance of eq. (8) can be rebuilt from it in the
observer's own coordinates (earth frame, z1 = eta, z2 = eta_dot = J(eta) nu, sigma = z2 + Gamma z1,
sigma_dot = f(z, tau) + d with the known drift f = F(z) + Gamma z2 + Mn^-1 J(eta)^-T tau):

    d_k = (sigma_k - sigma_{k-1}) / h  -  [ f(z_{k-1}, tau_k) + f(z_k, tau_k) ] / 2

for the interval [t_{k-1}, t_k] between communication points (t_k = t_0 + k h), from the plant's
true pose and velocity at both ends, the controller's nominal model (50)-(53) and Gamma, and tau_k,
the body-frame force the plant actually applied over the interval (``plant.tau_applied`` logged at
t_k, after saturation). It is the interval's mean of what the nominal model fails to explain of the
true motion, given the force that acted; the trapezoid makes it equal a disturbance held over the
interval to O(h^2) (tested with an injected force on a plant equal to the nominal model).

The observer's estimate of that interval comes from the measurement of t_k; the controller outputs
it in its next doStep, so it is logged one row later and is moved back here to the row of the
interval it describes. The implicit STA step estimates (sigma_k - sigma_{k-1}) / h - f(z_{k-1})
(``controller/observer.py``): with the true state measured, the right command delay and the error
inside the sliding band, the estimation error is therefore (f_k - f_{k-1}) / 2, which goes to zero
as the motion settles.

Columns added to a run's log (one per DOF): ``observer.d.<dof>`` the true disturbance,
``observer.d_hat.<dof>`` the estimate of the same interval, ``observer.error.<dof>`` their
difference (m/s2 or rad/s2), ``observer.sliding.<dof>`` 1 where the observer stayed in its sliding
band (its estimate moved by less than h K2/2), 0 where it moved at its maximum rate.
"""

from __future__ import annotations

import math

import numpy as np

from controller.laws import earth_from_body
from controller.nominal import NominalModel
from controller.observer import resolve_gains
from plant.kinematics import rate_rows, rotation_rows

DOFS = ("x", "y", "z", "phi", "theta", "psi")
FORCES = ("X", "Y", "Z", "K", "M", "N")
# The estimate has converged after an event once its error, averaged over WINDOW seconds (which
# averages sensor noise down), stays within BAND for HOLD seconds (m/s2 translations, rad/s2
# rotations; 0.05 m/s2 is 1.4 N on Leonard).
BAND = {"x": 0.05, "y": 0.05, "z": 0.05, "phi": 0.05, "theta": 0.05, "psi": 0.05}
WINDOW, HOLD = 0.5, 1.0


def controller_values(system) -> dict:
    """The controller's parameter values in ``system``: its FMU's start values, then the bindings."""
    from .scenario import parameter_starts

    comp = system.component("controller")
    return {**parameter_starts(system.fmu_path(comp)), **comp.parameters}


def nominal_model(values: dict) -> NominalModel:
    return NominalModel(m=values["nominal.m"], Ix=values["nominal.Ix"], Iy=values["nominal.Iy"],
                        Iz=values["nominal.Iz"], d=tuple(values[f"nominal.d.{f}"] for f in FORCES),
                        W=values["nominal.W"], B=values["nominal.B"], zB=values["nominal.zB"])


def true_disturbance(data: np.ndarray, values: dict, h: float) -> np.ndarray:
    """d_k of the module docstring for every row (row 0: NaN), shape (rows, 6)."""
    model = nominal_model(values)
    gamma = [float(values[f"Gamma.{d}"]) for d in DOFS]
    M_inv = [1.0 / x for x in (model.m, model.m, model.m, model.Ix, model.Iy, model.Iz)]
    eta = np.column_stack([data[f"plant.eta.{d}"] for d in DOFS]).tolist()
    nu = np.column_stack([data[f"plant.nu.{n}"] for n in ("u", "v", "w", "p", "q", "r")]).tolist()
    tau = np.column_stack([data[f"plant.tau_applied.{f}"] for f in FORCES]).tolist()
    d = np.full((len(eta), 6), math.nan)

    def state(e, n):
        R = rotation_rows(*e[3:])
        T = rate_rows(e[3], e[4])
        z2 = [sum(R[i][j] * n[j] for j in range(3)) for i in range(3)] + \
             [sum(T[i][j] * n[3 + j] for j in range(3)) for i in range(3)]
        (bias,) = model.bias(e, z2, z2)  # each state ends one interval and starts the next: once
        return e, z2, [b + g * a for a, b, g in zip(e, z2, gamma)], R, bias

    def drift(s, force):
        e, z2, _, R, bias = s
        tau_eta = earth_from_body(R, e[3], e[4], force)
        return [(t - b) * mi + g * z for b, mi, g, z, t in zip(bias, M_inv, gamma, z2, tau_eta)]

    prev = state(eta[0], nu[0])
    for k in range(1, len(eta)):
        now = state(eta[k], nu[k])
        mean_drift = [0.5 * (a + b) for a, b in zip(drift(prev, tau[k]), drift(now, tau[k]))]
        d[k] = [(s - ps) / h - f for s, ps, f in zip(now[2], prev[2], mean_drift)]
        prev = now
    return d


def with_observer_truth(data: np.ndarray, values: dict, h: float) -> np.ndarray:
    """``data`` with the observer.* columns of the module docstring added."""
    if "controller.d_hat.z" not in data.dtype.names or "plant.tau_applied.Z" not in data.dtype.names:
        return data  # not our controller on our plant: nothing to compare
    d = true_disturbance(data, values, h)
    d_hat = np.full_like(d, math.nan)
    d_hat[:-1] = np.column_stack([data[f"controller.d_hat.{x}"] for x in DOFS])[1:]
    _, K2, _ = resolve_gains(DOFS, *([float(values[f"{g}.{x}"]) for x in DOFS] for g in ("L", "K1", "K2")),
                             [False] * 6)
    k2 = 0.5 * np.array(K2)
    step = np.abs(np.diff(d_hat, axis=0, prepend=math.nan))
    sliding = np.where(np.isnan(step), math.nan, (step < h * k2 * (1.0 - 1e-9)).astype(float))
    columns = {}
    for j, x in enumerate(DOFS):
        columns[f"observer.d.{x}"] = d[:, j]
        columns[f"observer.d_hat.{x}"] = d_hat[:, j]
        columns[f"observer.error.{x}"] = d_hat[:, j] - d[:, j]
        columns[f"observer.sliding.{x}"] = sliding[:, j]
    out = np.empty(len(data), dtype=data.dtype.descr + [(c, "f8") for c in columns])
    for name in data.dtype.names:
        out[name] = data[name]
    for name, column in columns.items():
        out[name] = column
    return out


def events(data: np.ndarray) -> list[int]:
    """Rows where a disturbance event starts: the run's start, each push that begins (an external
    force w.* leaving zero) and each touch-down or lift-off of the payload (the rope tension changing)."""
    names = data.dtype.names
    pushing = np.zeros(len(data), bool)
    for f in FORCES:
        if f"disturbance.w.{f}" in names:
            pushing |= data[f"disturbance.w.{f}"] != 0.0
    starts = np.flatnonzero(pushing[1:] & ~pushing[:-1]) + 1
    if "plant.rope.T" in names:
        starts = np.union1d(starts, np.flatnonzero(np.diff(data["plant.rope.T"]) != 0.0) + 1)
    return [1] + [int(k) for k in starts if k > 1]


def convergence_times(data: np.ndarray, dof: str) -> list[float]:
    """Seconds from each event until the WINDOW-averaged estimation error stays within BAND for HOLD
    seconds (NaN if it never does before the next event or the end)."""
    t = data["time"]
    h = float(t[1] - t[0])
    error = data[f"observer.error.{dof}"]
    valid = np.isfinite(error)
    n = max(1, int(round(WINDOW / h)))
    # trailing mean over the last n valid samples (fewer at the start)
    total = np.concatenate([[0.0], np.cumsum(np.where(valid, error, 0.0))])
    count = np.concatenate([[0], np.cumsum(valid)])
    k = np.arange(1, len(error) + 1)
    lo = np.maximum(k - n, 0)
    with np.errstate(invalid="ignore"):  # 0 / 0 where the window holds no valid sample
        averaged = (total[k] - total[lo]) / (count[k] - count[lo])
    inside = valid & (np.abs(averaged) <= BAND[dof])
    hold = int(round(HOLD / h))
    starts = events(data)
    times = []
    for i, start in enumerate(starts):
        end = starts[i + 1] if i + 1 < len(starts) else len(t) - 1
        found = math.nan
        for k in range(start, max(start, end - hold) + 1):
            if inside[k: k + hold].all():
                found = float(t[k] - t[start])
                break
        times.append(found)
    return times


def observer_metrics(data: np.ndarray, dof: str) -> dict:
    """Per DOF: convergence time after the start (s) and the longest after a later event, RMS and
    largest estimation error after the first convergence, share of samples outside the sliding band."""
    times = convergence_times(data, dof)
    t = data["time"]
    error = data[f"observer.error.{dof}"]
    sliding = data[f"observer.sliding.{dof}"]
    first, later = times[0], times[1:]
    after = error[(t >= t[1] + first) & np.isfinite(error)]  # nothing if it never converged (first is NaN)
    return {
        "converge": first,
        "converge_events": max(later, default=0.0) if all(map(math.isfinite, later)) else math.nan,
        "events": len(times),
        "rms": float(np.sqrt(np.mean(after**2))) if after.size else math.nan,
        "max": float(np.max(np.abs(after))) if after.size else math.nan,
        "outside": float(np.mean(1.0 - sliding[np.isfinite(sliding)])),
    }


def analyse(data: np.ndarray, system) -> np.ndarray:
    """A run's log with the observer.* columns, when ``system`` has our controller and plant."""
    if not any(c.name == "controller" for c in system.components) or len(data) < 2:
        return data
    return with_observer_truth(data, controller_values(system), system.step_size)
