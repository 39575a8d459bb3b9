"""External disturbance: a train of smooth force/moment pulses (the stick pushes of scenario 4).

Each pulse acts on one DOF in the **body frame** (a stick pushes on the hull), with the shape
A sin^2(pi (t - t0) / T) on [t0, t0 + T]: a push that builds up and releases in T seconds, with a
bounded rate, as Assumption 2 asks of the disturbance.

The arithmetic of a sample is :func:`pulses_sample`, in the subset of Python that plant/ccode.py
translates to C: the controller's kernel runs it where it loads, the interpreter where it does not.
"""

from __future__ import annotations

import ctypes
import math
from array import array
from dataclasses import dataclass
from pathlib import Path

from plant.native import ADDRESS, Sampled, load

FORCES = ("X", "Y", "Z", "K", "M", "N")
PULSE_FIELDS = 4  # a pulse in the train's array: t0, duration, dof, amplitude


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


def pulses_sample(pulses, n, t, out) -> None:
    """The body-frame force and moment w at time ``t`` into out[0:6], from the ``n`` pulses of the array
    ``pulses`` (PULSE_FIELDS numbers each), summed in their order."""
    for j in range(6):
        out[j] = 0.0
    for k in range(n):
        at = k * PULSE_FIELDS
        x = (t - pulses[at]) / pulses[at + 1]
        if 0.0 <= x and x <= 1.0:
            dof = int(pulses[at + 2])
            out[dof] = out[dof] + pulses[at + 3] * math.sin(math.pi * x) ** 2


class PulseTrain(Sampled):
    """w(t) of the pulses with a nonzero amplitude. ``out``, a writable buffer of at least 6 doubles (an FMU's
    variable table), is where :meth:`sample` writes; the kernel is bound to its address once."""

    SIZE, KERNEL = 6, "pulses_sample"

    def __init__(self, pulses, out=None):
        self.pulses = [p.validate(f"pulse{i + 1}") for i, p in enumerate(pulses)]
        active = [p for p in self.pulses if p.amplitude != 0.0]
        self.train = array("d", [float(x) for p in active for x in (p.t0, p.duration, p.dof, p.amplitude)])
        self.count = len(active)
        self._start(out)

    def load(self):
        return load(Path(__file__).parent, "controller")

    def fields(self) -> dict:
        return {"pulses": (ADDRESS, self.train.buffer_info()[0]), "n": (ctypes.c_long, self.count)}

    def interpreted(self, t: float) -> None:
        pulses_sample(self.train, self.count, t, self.out)

    def __call__(self, t: float) -> list[float]:
        self.sample(t)
        return list(self.out[:6])
