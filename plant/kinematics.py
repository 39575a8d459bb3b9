"""Euler-angle kinematics (Fossen 2011, ch. 2; paper eq. 2 and 49), in plain floats.

eta = [x y z phi theta psi] in NED (z down, radians); nu = [u v w p q r] in the body frame.
The matrix forms (Rzyx, Tzyx, J) live in ``plant/dynamics.py`` with the other numpy references.
"""

from __future__ import annotations

import math

# Pitch beyond this is treated as the Euler singularity theta = +-90 deg (Assumption 1). The angle
# itself is tested, not cos(theta): an integration step can jump across the singular band.
THETA_MAX = math.pi / 2 - 1e-3


def rotation_rows(phi: float, theta: float, psi: float) -> tuple:
    """Body-to-NED rotation J1 as three row tuples (eq. 49 with the (2,3) element corrected, see SPEC)."""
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


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


class SingularAttitudeError(ValueError):
    """Pitch reached +-90 deg, where the Euler-angle kinematics are undefined (Assumption 1)."""

    def __init__(self, theta: float):
        super().__init__(
            f"pitch theta = {math.degrees(theta):.3f} deg reached the Euler singularity at +-90 deg "
            "(Assumption 1); the attitude cannot be propagated"
        )
