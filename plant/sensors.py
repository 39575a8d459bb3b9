"""What the controller is given of the vehicle's state: ideal noisy sensors, or Leonard's sensor chain.

Ideal: the true eta and nu plus independent white Gaussian noise per channel (``sigma``).

Leonard's chain (Table 1 of the paper): there is no DVL, so neither position x, y nor the velocities
u, v are measured (reported as 0). Depth comes from the MS5803-02BA pressure sensor at 50 ms, with
its noise and the 0.01 mbar step of its output; the heave velocity is a first-order filtered
difference of that depth (time constant ``heave_tau``). Roll, pitch and heading come from the
attitude solution (MPU-6000 and HMC5883L fused on the Atmega328), angular rates from the MPU-6000
gyro: each with noise, a constant bias and the quantisation of its output. Standard library only.

Sensor faults, per measured channel, from a given time t0 (after the sensor model, on what the
controller is given): a **freeze** holds the last value measured before t0 for ``duration`` seconds,
silently (the validity flag stays 1: a frozen sensor does not say so); a **dropout** holds that last
value as well but clears the channel's validity flag (``valid`` 0) for ``duration`` seconds, so a
controller that reads the flag can tell; a **bias** steps the output by a constant and a **drift**
adds a ramp of ``drift`` per second, both from t0 on, for good. A measurement at time t is faulty
when t0 <= t < t0 + duration, compared to 1 ns (EPS) so that communication times summed in floating
point fall on the side of a boundary they are meant to.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

CHANNELS = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
UNMEASURED = ("x", "y", "u", "v")  # no DVL, no camera positioning
_UNMEASURED = tuple(CHANNELS.index(name) for name in UNMEASURED)


FREEZE, DROPOUT = 1, 2
EPS = 1e-9  # s


@dataclass(frozen=True)
class SensorFault:
    """One channel's fault: ``mode`` 0 none, 1 freeze, 2 dropout (for ``duration`` s from ``t``), and a bias
    step and drift (unit/s) from ``t``."""

    mode: int = 0
    t: float = 0.0
    duration: float = 0.0
    bias: float = 0.0
    drift: float = 0.0

    def validate(self, channel: str) -> SensorFault:
        if self.mode not in (0, FREEZE, DROPOUT):
            raise ValueError(f"parameter fault.{channel}.mode = {self.mode!r} must be 0 (none), 1 (freeze) or "
                             "2 (dropout)")
        for name in ("t", "bias", "drift"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"parameter fault.{channel}.{name} = {getattr(self, name)!r} is not a finite number")
        if not self.duration >= 0.0:
            raise ValueError(f"parameter fault.{channel}.duration = {self.duration!r} must be >= 0")
        return self

    @property
    def active(self) -> bool:
        return self.mode != 0 or self.bias != 0.0 or self.drift != 0.0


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
    faults: tuple = ()  # a SensorFault per channel, or none

    def validate(self) -> Sensors:
        for name, fault in zip(CHANNELS, self.faults):
            fault.validate(name)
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
        self.faults = [(i, f) for i, f in enumerate(sensors.faults) if f.active]
        self.last: list[float] | None = None  # the last output, which a freeze or dropout holds
        self.valid = [1.0] * len(CHANNELS)

    def __call__(self, x, dt: float | None, t: float = 0.0) -> list[float]:
        """Measured [eta, nu] of the true state ``x`` at time ``t``; ``dt`` is the time since the last call
        (None at the first)."""
        y = self.sensor(x, dt)
        if self.faults:
            y = self.faulty(y, t)
        return y

    def faulty(self, y: list[float], t: float) -> list[float]:
        """y with each channel's fault at time t; updates ``valid`` and the held values."""
        held = self.last if self.last is not None else y
        out = list(y)
        for i, f in self.faults:
            if t < f.t - EPS:
                continue
            out[i] = y[i] + f.bias + f.drift * (t - f.t)
            hold = f.mode != 0 and t < f.t + f.duration - EPS
            if hold:
                out[i] = held[i]
            self.valid[i] = 0.0 if hold and f.mode == DROPOUT else 1.0
        self.last = out
        return out

    def sensor(self, x, dt: float | None) -> list[float]:
        """What the sensors report of ``x`` before any fault."""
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
        for i in _UNMEASURED:
            y[i] = 0.0
        return y
