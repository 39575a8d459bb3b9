"""Leonard's six thrusters: allocation, Seabotix BTD150 limits and dynamics, Syren10 quantisation.

The commanded body-frame force tau is allocated to six thruster forces f = B^-1 tau, where column i
of B is [e_i; r_i x e_i] for thruster i pushing along e_i at r_i. Each force then meets what the
hardware does to it: a dead band (no thrust below it), the driver's command quantisation (a level
out of ``levels`` per direction), the thruster's forward and reverse limits, and a first-order lag of
time constant ``tau`` between command and thrust. Over a communication step the command is held;
the lag is integrated exactly, and each RK4 sub-step gets the mean thrust over it. Standard library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .inertia import inverse


@dataclass(frozen=True)
class Thrusters:
    positions: tuple  # six (x, y, z) in the body frame, m
    directions: tuple  # six unit vectors
    forward: float = 21.6  # N
    reverse: float = 14.0  # N
    deadband: float = 0.4  # N
    tau: float = 0.1  # s
    levels: int = 127

    def validate(self) -> Thrusters:
        for name in ("forward", "reverse", "tau"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"parameter thruster.{name} = {value!r} must be > 0")
        if not (0.0 <= self.deadband < min(self.forward, self.reverse)):
            raise ValueError(f"parameter thruster.deadband = {self.deadband!r} must be >= 0 and below the limits")
        if not (isinstance(self.levels, int) and self.levels >= 1):
            raise ValueError(f"parameter thruster.levels = {self.levels!r} must be a whole number >= 1")
        return self

    def allocation(self) -> list[list[float]]:
        """B (6 x 6): the body force and moment of unit thrust on each thruster."""
        columns = []
        for (x, y, z), (a, b, c) in zip(self.positions, self.directions):
            columns.append([a, b, c, y * c - z * b, z * a - x * c, x * b - y * a])
        return [[col[i] for col in columns] for i in range(6)]

    def command(self, tau, B_inv) -> list[float]:
        """The thrust each driver is told to produce for ``tau``: allocated, dead band, quantised, limited."""
        out = []
        for row in B_inv:
            f = sum(a * t for a, t in zip(row, tau))
            if abs(f) < self.deadband:
                out.append(0.0)
                continue
            scale = self.forward if f > 0.0 else self.reverse
            level = max(-self.levels, min(self.levels, round(f / scale * self.levels)))
            out.append(level / self.levels * scale)
        return out


class ThrusterState:
    """The six thrusts, lagging their commands."""

    def __init__(self, thrusters: Thrusters):
        self.thrusters = thrusters.validate()
        self.B = thrusters.allocation()
        self.B_inv = inverse(self.B)
        self.thrust = [0.0] * 6

    def body(self, f) -> list[float]:
        return [sum(b * x for b, x in zip(row, f)) for row in self.B]

    def substeps(self, tau, n: int, h: float) -> list[list[float]]:
        """The mean body force over each of n sub-steps of length h with ``tau`` commanded (and held)."""
        command = self.thrusters.command(tau, self.B_inv)
        decay = math.exp(-h / self.thrusters.tau)
        share = self.thrusters.tau / h * (1.0 - decay)  # mean of the decaying part over a sub-step
        forces = []
        for _ in range(n):
            mean = [c + (f - c) * share for f, c in zip(self.thrust, command)]
            self.thrust = [c + (f - c) * decay for f, c in zip(self.thrust, command)]
            forces.append(self.body(mean))
        return forces
