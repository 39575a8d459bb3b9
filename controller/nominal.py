"""The controller's belief about the vehicle: the nominal earth-frame model (paper eq. 4, 50-53).

The nominal body-frame model is diagonal (eq. 50, 51) with the restoring vector (52) for r_G = 0
(pitch row -z_B B s(theta), see SPEC). It is carried into the earth frame with the simplified
J of eq. (53), which rotates only in yaw, through eq. (4):
    M_eta = J^-T M J^-1,  C_eta = J^-T (C(nu) - M J^-1 J_dot) J^-1,  D_eta = J^-T D J^-1,  g_eta = J^-T g.
Standard library only: the controller FMU runs this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class NominalModel:
    """Nominal parameters; defaults are Leonard's identified values (eq. 50-52, Table 1)."""

    m: float = 28.0
    Ix: float = 0.35
    Iy: float = 0.69
    Iz: float = 0.65
    d: tuple[float, ...] = (30.0, 70.0, 80.0, 1.4, 2.5, 2.9)  # diagonal damping of (51), body frame
    W: float = 28.0 * 9.81
    B: float = 28.0 * 9.81 + 9.0
    zB: float = -0.02  # CB above CG (r_G = 0 in the nominal model)

    def __post_init__(self):
        for name in ("m", "Ix", "Iy", "Iz"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"parameter nominal.{name} = {value!r} must be > 0")
        for dof, value in zip("XYZKMN", self.d):
            if not value >= 0.0:
                raise ValueError(f"parameter nominal.d.{dof} = {value!r} must be >= 0")
        for name in ("W", "B", "zB"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"parameter nominal.{name} = {getattr(self, name)!r} is not finite")

    def params(self) -> list[float]:
        """The model as the array :func:`nominal_bias` reads (offsets NOM_M .. NOM_ZB)."""
        return [float(x) for x in (self.m, self.Ix, self.Iy, self.Iz, *self.d, self.W, self.B, self.zB)]

    def bias(self, eta, eta_dot, *xs) -> list[list[float]]:
        """(C_eta + D_eta) x + g_eta at the state (eta, eta_dot) for each x (:func:`nominal_bias`)."""
        nm = self.params()
        out = []
        for x in xs:
            out.append([0.0] * 6)
            nominal_bias(nm, eta, eta_dot, x, out[-1])
        return out


# offsets into NominalModel.params()
NOM_M, NOM_IX, NOM_IY, NOM_IZ, NOM_D, NOM_W, NOM_B, NOM_ZB = 0, 1, 2, 3, 4, 10, 11, 12


def nominal_bias(nm, eta, eta_dot, x, out) -> None:
    """(C_eta + D_eta) x + g_eta at the state (eta, eta_dot) into ``out``: the matrices of
    :func:`controller.nominal_matrices.evaluate` applied to x, in plain floats (tested equal to round-off),
    in the subset plant/ccode.py translates (the controller's kernel runs it compiled).

    With nu = J^T eta_dot, [a; b] = M nu and y = J^T x, J^T applied to the result is
    C(nu) y - M J^T J_dot y + D y + g = [y2 x a; y1 x a + y2 x b] + m psi_dot [y1, -y0, 0, ...] + d y + g.
    """
    c = math.cos(eta[5])
    s = math.sin(eta[5])
    m = nm[NOM_M]
    a0 = m * (c * eta_dot[0] + s * eta_dot[1])
    a1 = m * (c * eta_dot[1] - s * eta_dot[0])
    a2 = m * eta_dot[2]
    b0 = nm[NOM_IX] * eta_dot[3]
    b1 = nm[NOM_IY] * eta_dot[4]
    b2 = nm[NOM_IZ] * eta_dot[5]
    mr = m * eta_dot[5]
    cth = math.cos(eta[4])
    sth = math.sin(eta[4])
    cphi = math.cos(eta[3])
    sphi = math.sin(eta[3])
    WB = nm[NOM_W] - nm[NOM_B]
    zBB = nm[NOM_ZB] * nm[NOM_B]
    y0 = c * x[0] + s * x[1]
    y1 = c * x[1] - s * x[0]
    y2 = x[2]
    y3 = x[3]
    y4 = x[4]
    y5 = x[5]
    body0 = y4 * a2 - y5 * a1 + mr * y1 + nm[NOM_D] * y0 + WB * sth
    body1 = y5 * a0 - y3 * a2 - mr * y0 + nm[NOM_D + 1] * y1 - WB * cth * sphi
    out[2] = y3 * a1 - y4 * a0 + nm[NOM_D + 2] * y2 - WB * cth * cphi
    out[3] = y1 * a2 - y2 * a1 + y4 * b2 - y5 * b1 + nm[NOM_D + 3] * y3 - zBB * cth * sphi
    out[4] = y2 * a0 - y0 * a2 + y5 * b0 - y3 * b2 + nm[NOM_D + 4] * y4 - zBB * sth
    out[5] = y0 * a1 - y1 * a0 + y3 * b1 - y4 * b0 + nm[NOM_D + 5] * y5
    out[0] = c * body0 - s * body1
    out[1] = s * body0 + c * body1
