"""The nominal earth-frame model as the matrices of eq. (4) with (50)-(53), in numpy.

The readable reference form: ``NominalModel.bias`` computes the same products in plain floats for
the controller FMU and is tested against :func:`evaluate`. Not bundled into any FMU.
"""

from __future__ import annotations

import math

import numpy as np

from plant.dynamics import m2c

from .nominal import NominalModel


def J(psi: float) -> np.ndarray:
    """The simplified transformation (53): yaw rotation of the translations only."""
    c, s = math.cos(psi), math.sin(psi)
    out = np.eye(6)
    out[:2, :2] = [[c, -s], [s, c]]
    return out


def mass(model: NominalModel) -> np.ndarray:
    """M (50), which (53) leaves unchanged in the earth frame."""
    return np.diag([model.m, model.m, model.m, model.Ix, model.Iy, model.Iz])


def evaluate(model: NominalModel, eta, eta_dot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """C_eta, D_eta and g_eta at one state, sharing the yaw rotation J (53).

    C_eta = J (C(nu) - M J^T J_dot) J^T with nu = J^T eta_dot, where J^T J_dot = S(psi_dot e_z) in the
    translational block; D_eta = J D J^T (51); g_eta = J g with g of (52) for r_G = 0.
    """
    eta, eta_dot = np.asarray(eta, float), np.asarray(eta_dot, float)
    M = mass(model)
    Jn = J(eta[5])
    nu = Jn.T @ eta_dot
    JtJdot = np.zeros((6, 6))
    JtJdot[0, 1], JtJdot[1, 0] = -eta_dot[5], eta_dot[5]
    C = Jn @ (m2c(M, nu) - M @ JtJdot) @ Jn.T
    D = Jn @ np.diag(model.d) @ Jn.T
    phi, theta = eta[3], eta[4]
    WB = model.W - model.B
    zBB = model.zB * model.B
    body = np.array([
        WB * math.sin(theta),
        -WB * math.cos(theta) * math.sin(phi),
        -WB * math.cos(theta) * math.cos(phi),
        -zBB * math.cos(theta) * math.sin(phi),
        -zBB * math.sin(theta),
        0.0,
    ])
    return C, D, Jn @ body
