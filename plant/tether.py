"""A tether in a pool: the weight in water of its hanging part, and the drag on it.

The tether runs from the surface (the operator's hand or the pool's edge, held still) straight down to
its attachment point on the vehicle, so its hanging length is the attachment's depth. Its weight in
water, ``w`` per metre (positive: it sinks; a foam-jacketed tether floats, negative), pulls the vehicle
down by w L. Cross-flow drag, 0.5 rho Cd d v^2 per metre, acts on the hanging part; its speed grows
linearly from the still top to the vehicle, so the drag sums to 0.5 rho Cd d L |v| v / 3, all of it
taken here by the vehicle (an upper bound: the top carries a share). Moving along itself (heave) a
tether feels only skin friction, which is neglected. A tether whose top is at the pool's edge rather than
above the vehicle also pulls sideways: ``pull`` N horizontally, towards ``bearing`` (earth frame, 0 = +x),
held as the operator holds the top. All three are evaluated at the start of each
communication step and held over it, as the w.* inputs are: the hanging length moves by 6 mm at most
in 50 ms at the paper's 0.12 m/s. Standard library only: this is code the plant FMU runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .kinematics import rotation


@dataclass(frozen=True)
class Tether:
    w: float = 0.0  # weight in water per metre, N/m (+ sinks)
    d: float = 0.0  # diameter, m (0: no drag)
    Cd: float = 1.2  # cross-flow drag coefficient of a circular cylinder at these Reynolds numbers
    r: tuple[float, float, float] = (0.0, 0.0, 0.0)  # attachment point, body frame, m
    rho_water: float = 1000.0
    pull: float = 0.0  # horizontal pull towards the top, N
    bearing: float = 0.0  # its direction, earth frame, rad (0 = +x, pi/2 = +y)

    @property
    def acts(self) -> bool:
        return self.w != 0.0 or self.d * self.Cd > 0.0 or self.pull != 0.0

    def validate(self) -> Tether:
        values = {"tether.w": self.w, "tether.d": self.d, "tether.Cd": self.Cd, "tether.pull": self.pull,
                  "tether.bearing": self.bearing,
                  **dict(zip(("tether.x", "tether.y", "tether.z"), self.r))}
        for name, value in values.items():
            if not math.isfinite(value):
                raise ValueError(f"parameter {name} = {value!r} is not a finite number")
        for name in ("tether.d", "tether.Cd", "tether.pull"):
            if values[name] < 0.0:
                raise ValueError(f"parameter {name} = {values[name]!r} must be >= 0")
        return self

    def force(self, x) -> list[float]:
        """The body-frame generalised force (N, N m) of the tether on the vehicle in state ``x`` = [eta, nu]."""
        R = [0.0] * 9
        rotation(x[3], x[4], x[5], R)
        R00, R01, R02, R10, R11, R12, R20, R21, R22 = R
        rx, ry, rz = self.r
        L = max(0.0, x[2] + R20 * rx + R21 * ry + R22 * rz)  # the attachment's depth
        u, v, w, p, q, r = x[6:]
        # the attachment's velocity: body (v + omega x r), then its horizontal earth components; each sum
        # starts from 0.0, as sum() does (a sum of zeros is +0.0)
        vb0, vb1, vb2 = u + q * rz - r * ry, v + r * rx - p * rz, w + p * ry - q * rx
        vx = 0.0 + R00 * vb0 + R01 * vb1 + R02 * vb2
        vy = 0.0 + R10 * vb0 + R11 * vb1 + R12 * vb2
        k = 0.5 * self.rho_water * self.Cd * self.d * L / 3.0 * math.hypot(vx, vy)
        # the earth-frame force: the sideways pull, the drag, the weight
        ex = self.pull * math.cos(self.bearing) - k * vx
        ey = self.pull * math.sin(self.bearing) - k * vy
        ez = self.w * L
        fx = 0.0 + R00 * ex + R10 * ey + R20 * ez  # R^T F
        fy = 0.0 + R01 * ex + R11 * ey + R21 * ez
        fz = 0.0 + R02 * ex + R12 * ey + R22 * ez
        return [fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx]
