"""External disturbance: a train of smooth force/moment pulses (the stick pushes of scenario 4).

Each pulse acts on one DOF in the **body frame** (a stick pushes on the hull), with the shape
A sin^2(pi (t - t0) / T) on [t0, t0 + T]: a push that builds up and releases in T seconds, with a
bounded rate, as Assumption 2 asks of the disturbance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FORCES = ("X", "Y", "Z", "K", "M", "N")


@dataclass(frozen=True)
class Pulse:
    t0: float
    duration: float
    dof: int  # 0..5 = X Y Z K M N
    amplitude: float  # N or N m

    def validate(self, name: str = "pulse") -> Pulse:
        if not (0 <= self.dof < 6):
            raise ValueError(f"{name}.dof = {self.dof!r} must be 0..5 (X Y Z K M N)")
        if not self.duration > 0.0:
            raise ValueError(f"{name}.duration = {self.duration!r} must be > 0")
        for attr in ("t0", "amplitude"):
            if not math.isfinite(getattr(self, attr)):
                raise ValueError(f"{name}.{attr} = {getattr(self, attr)!r} is not finite")
        return self

    def __call__(self, t: float) -> float:
        x = (t - self.t0) / self.duration
        return self.amplitude * math.sin(math.pi * x) ** 2 if 0.0 <= x <= 1.0 else 0.0


class PulseTrain:
    def __init__(self, pulses):
        self.pulses = [p.validate(f"pulse{i + 1}") for i, p in enumerate(pulses)]
        self.active = [p for p in self.pulses if p.amplitude != 0.0]

    def __call__(self, t: float) -> list[float]:
        w = [0.0] * 6
        for p in self.active:
            w[p.dof] += p(t)
        return w
