"""A minimal closed loop over the built FMUs (reference -> controller -> plant, each stepped in turn),
for the controller tests; the project's master lives in cosim/."""

from __future__ import annotations

import numpy as np

from cosim.fmu import FmuInstance

DOFS = ("x", "y", "z", "phi", "theta", "psi")
NU = ("u", "v", "w", "p", "q", "r")
FORCES = ("X", "Y", "Z", "K", "M", "N")
REFS = [f"{k}.{d}" for k in ("eta_d", "eta_d_dot", "eta_d_ddot") for d in DOFS]


def closed_loop(fmus, law, plant=None, controller=None, trajectory=None, steps=800, dt=0.05, w=None,
                measured=True):
    """Run and return the log: time, eta (true), eta_d, tau, d_hat, e as arrays (one row per step)."""
    names = {"eta": [f"eta.{d}" for d in DOFS], "nu": [f"nu.{n}" for n in NU]}
    sensed = {"eta": [f"y.{d}" for d in DOFS], "nu": [f"y.{n}" for n in NU]} if measured else names
    tau = [f"tau.{f}" for f in FORCES]
    log = {k: [] for k in ("time", "eta", "eta_d", "tau", "d_hat", "e", "K_hat")}
    # the vehicle starts on the reference's first point (0.2 m depth for the default profile)
    plant = {"eta0.z": 0.2, **(plant or {})}
    with FmuInstance(fmus["AuvPlant"], "plant", plant) as p, \
            FmuInstance(fmus["StaController"], "ctrl", {"law": law, "delay": 0, **(controller or {})}) as c, \
            FmuInstance(fmus["Trajectory"], "ref", trajectory or {}) as r:
        if w is not None:
            p.set([f"w.{f}" for f in FORCES], w)
        for k in range(steps):
            refs = r.get(REFS)
            c.set(names["eta"] + names["nu"] + REFS,
                  np.concatenate([p.get(sensed["eta"]), p.get(sensed["nu"]), refs]))
            c.do_step(dt)
            p.set(tau, c.get(tau))
            p.do_step(dt)
            r.do_step(dt)
            log["time"].append((k + 1) * dt)
            log["eta"].append(p.get(names["eta"]))
            log["eta_d"].append(r.get(REFS[:6]))
            log["tau"].append(c.get(tau))
            log["d_hat"].append(c.get([f"d_hat.{d}" for d in DOFS]))
            log["e"].append(c.get([f"e.{d}" for d in DOFS]))
            log["K_hat"].append(c.get(["K_hat"])[0])
    return {k: np.array(v) for k, v in log.items()}


def rmse(log, dof: int, start: int = 0) -> float:
    err = log["eta"][start:, dof] - log["eta_d"][start:, dof]
    return float(np.sqrt(np.mean(err**2)))
