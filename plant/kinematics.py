"""Euler-angle kinematics (Fossen 2011, ch. 2; paper eq. 2 and 49), in plain floats.

eta = [x y z phi theta psi] in NED (z down, radians); nu = [u v w p q r] in the body frame.
The matrix forms (Rzyx, Tzyx, J) live in ``plant/dynamics.py`` with the other numpy references.
"""

from __future__ import annotations

import math

# Pitch beyond this is treated as the Euler singularity theta = +-90 deg (Assumption 1). The angle
# itself is tested, not cos(theta): an integration step can jump across the singular band.
THETA_MAX = math.pi / 2 - 1e-3


def rotation(phi: float, theta: float, psi: float, R) -> None:
    """Body-to-NED rotation J1 into R[0..8], row by row (eq. 49 with the (2,3) element corrected, see SPEC).
    Written in the subset plant/ccode.py translates: the controller's kernel runs it compiled."""
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(theta)
    sth = math.sin(theta)
    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    R[0] = cpsi * cth
    R[1] = -spsi * cphi + cpsi * sth * sphi
    R[2] = spsi * sphi + cpsi * cphi * sth
    R[3] = spsi * cth
    R[4] = cpsi * cphi + sphi * sth * spsi
    R[5] = -cpsi * sphi + spsi * cphi * sth
    R[6] = -sth
    R[7] = cth * sphi
    R[8] = cth * cphi


def rates(phi: float, theta: float, T) -> None:
    """Body angular rates to Euler-angle rates J2 into T[0..8], row by row (eq. 49); singular at +-90 deg."""
    if not abs(theta) < THETA_MAX:
        raise SingularAttitudeError(theta)
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(theta)
    tth = math.tan(theta)
    T[0] = 1.0
    T[1] = sphi * tth
    T[2] = cphi * tth
    T[3] = 0.0
    T[4] = cphi
    T[5] = -sphi
    T[6] = 0.0
    T[7] = sphi / cth
    T[8] = cphi / cth


def _rows(A) -> tuple:
    return (A[0], A[1], A[2]), (A[3], A[4], A[5]), (A[6], A[7], A[8])


def rotation_rows(phi: float, theta: float, psi: float) -> tuple:
    """J1 (:func:`rotation`) as three row tuples."""
    R = [0.0] * 9
    rotation(phi, theta, psi, R)
    return _rows(R)


def down_row(phi: float, theta: float) -> tuple:
    """J1's third row (:func:`rotation`'s R[6..8]): the earth's down axis in body axes, with the same bits."""
    cth = math.cos(theta)
    return -math.sin(theta), cth * math.sin(phi), cth * math.cos(phi)


def rate_rows(phi: float, theta: float) -> tuple:
    """J2 (:func:`rates`) as three row tuples."""
    T = [0.0] * 9
    rates(phi, theta, T)
    return _rows(T)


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
