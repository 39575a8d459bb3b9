"""What the controller is given of the vehicle's state: ideal noisy sensors, or Leonard's sensor chain.

Ideal: the true eta and nu plus independent white Gaussian noise per channel (``sigma``).

Leonard's chain (Table 1 of the paper): there is no DVL, so neither position x, y nor the velocities
u, v are measured (reported as 0). Depth comes from the MS5803-02BA pressure sensor at 50 ms, with
its noise and the 0.01 mbar step of its output; the heave velocity is a first-order filtered
difference of that depth (time constant ``heave_tau``). Roll, pitch and heading come from the
attitude solution (MPU-6000 and HMC5883L fused on the Atmega328), angular rates from the MPU-6000
gyro: each with noise, a constant bias and the quantisation of its output. Standard library only.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

CHANNELS = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
UNMEASURED = ("x", "y", "u", "v")  # no DVL, no camera positioning


@dataclass(frozen=True)
class Sensors:
    """The measurement model: 12 noise standard deviations, and for the chain their resolutions and
    biases, and the heave filter's time constant."""

    sigma: tuple[float, ...] = (0.0,) * 12
    enabled: bool = True
    seed: int = 0
    chain: bool = False
    resolution: tuple[float, ...] = (0.0,) * 12
    bias: tuple[float, ...] = (0.0,) * 12
    heave_tau: float = 0.1

    def validate(self) -> Sensors:
        for name, values, rule in (("sigma", self.sigma, ">= 0"), ("resolution", self.resolution, ">= 0")):
            for n, s in zip(CHANNELS, values):
                if not (s >= 0.0 and math.isfinite(s)):
                    raise ValueError(f"parameter {name}.{n} = {s!r} must be {rule}")
        for n, b in zip(CHANNELS, self.bias):
            if not math.isfinite(b):
                raise ValueError(f"parameter bias.{n} = {b!r} is not a finite number")
        if not (self.heave_tau >= 0.0 and math.isfinite(self.heave_tau)):
            raise ValueError(f"parameter heave.tau = {self.heave_tau!r} must be >= 0")
        return self


def quantise(x: float, step: float) -> float:
    return round(x / step) * step if step > 0.0 else x


class Measurement:
    """The sensors' state between samples: the noise generator and, for the chain, the heave filter."""

    def __init__(self, sensors: Sensors):
        self.sensors = sensors
        self.rng = random.Random(sensors.seed)
        self.sigma = [float(s) for s in sensors.sigma]
        self.depth: float | None = None  # the last measured depth, for the heave filter
        self.heave = 0.0

    def __call__(self, x, dt: float | None) -> list[float]:
        """Measured [eta, nu] of the true state ``x``; ``dt`` is the time since the last call (None at
        the first)."""
        s = self.sensors
        if not s.enabled:
            return list(x)
        gauss = self.rng.gauss
        noisy = [a + sd * gauss(0.0, 1.0) for a, sd in zip(x, self.sigma)]
        if not s.chain:
            return noisy
        y = [quantise(a + b, q) for a, b, q in zip(noisy, s.bias, s.resolution)]
        depth = y[2]
        if self.depth is not None and dt:
            rate = (depth - self.depth) / dt
            self.heave += dt / (s.heave_tau + dt) * (rate - self.heave)
        self.depth = depth
        y[8] = self.heave
        for i, name in enumerate(CHANNELS):
            if name in UNMEASURED:
                y[i] = 0.0
        return y
