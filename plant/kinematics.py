"""Euler-angle kinematics (Fossen 2011, ch. 2; paper eq. 2 and 49).

eta = [x y z phi theta psi] in NED (z down, radians); nu = [u v w p q r] in the body frame.
"""

from __future__ import annotations

import math

import numpy as np

# Pitch beyond this is treated as the Euler singularity theta = +-90 deg (Assumption 1). The angle
# itself is tested, not cos(theta): an integration step can jump across the singular band.
THETA_MAX = np.pi / 2 - 1e-3


def Smtrx(a: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix S(a) with S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rotation_rows(phi: float, theta: float, psi: float) -> tuple:
    """Body-to-NED rotation J1 as three row tuples (eq. 49 with the (2,3) element corrected, see SPEC).
    Plain floats: the controller applies it every sample, where a numpy 3x3 would cost more."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return (
        (cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth),
        (spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + spsi * cphi * sth),
        (-sth, cth * sphi, cth * cphi),
    )


def rate_rows(phi: float, theta: float) -> tuple:
    """Body angular rates to Euler-angle rates J2 as three row tuples (eq. 49); singular at +-90 deg."""
    if not abs(theta) < THETA_MAX:
        raise SingularAttitudeError(theta)
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, tth = math.cos(theta), math.tan(theta)
    return ((1.0, sphi * tth, cphi * tth), (0.0, cphi, -sphi), (0.0, sphi / cth, cphi / cth))


def Rzyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """J1 as a matrix."""
    return np.array(rotation_rows(phi, theta, psi))


def Tzyx(phi: float, theta: float) -> np.ndarray:
    """J2 as a matrix."""
    return np.array(rate_rows(phi, theta))


def J(eta: np.ndarray) -> np.ndarray:
    """6x6 transformation eta_dot = J(eta) nu (eq. 2, 49)."""
    out = np.zeros((6, 6))
    out[:3, :3] = Rzyx(eta[3], eta[4], eta[5])
    out[3:, 3:] = Tzyx(eta[3], eta[4])
    return out


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


class SingularAttitudeError(ValueError):
    """Pitch reached +-90 deg, where the Euler-angle kinematics are undefined (Assumption 1)."""

    def __init__(self, theta: float):
        super().__init__(
            f"pitch theta = {np.degrees(theta):.3f} deg reached the Euler singularity at +-90 deg "
            "(Assumption 1); the attitude cannot be propagated"
        )
        self.theta = theta
