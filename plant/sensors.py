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

import ctypes
import math
import random
from array import array
from dataclasses import dataclass
from pathlib import Path

from .native import ADDRESS, address, framed, load

CHANNELS = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
UNMEASURED = ("x", "y", "u", "v")  # no DVL, no camera positioning: sense() zeroes y[0], y[1], y[6], y[7]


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


# the filter's state between samples, in an array the kernel reads and writes: whether a depth was measured,
# that depth, the heave estimate
SEEN, DEPTH, HEAVE = 0, 1, 2


def sense(x, noise, sigma, bias, resolution, chain, state, dt, heave_tau, y):
    """y = what the sensors report of the true state ``x`` given the 12 standard normal draws ``noise``; ``dt``
    is the time since the last sample (0 at the first). Written in the kernels' subset (plant/ccode.py): the
    plant's kernel runs this same text compiled."""
    for i in range(12):
        y[i] = x[i] + sigma[i] * noise[i]
    if chain == 0:
        return
    for i in range(12):
        a = y[i] + bias[i]
        if resolution[i] > 0.0:  # the output's step
            steps = a / resolution[i]
            if not math.isfinite(steps):  # a step too fine for a double: what round() raises
                raise OverflowError(steps)
            a = round(steps) * resolution[i]
        y[i] = a
    depth = y[2]
    if state[SEEN] != 0.0 and dt != 0.0:  # heave: the first-order filtered difference of the depth
        rate = (depth - state[DEPTH]) / dt
        state[HEAVE] += dt / (heave_tau + dt) * (rate - state[HEAVE])
    state[SEEN] = 1.0
    state[DEPTH] = depth
    y[8] = state[HEAVE]
    y[0] = 0.0  # UNMEASURED
    y[1] = 0.0
    y[6] = 0.0
    y[7] = 0.0


# -- the noise generator, compiled: CPython's random.Random (the Mersenne Twister MT19937, random() of 53 bits
# and gauss()) in the kernels' subset, so the kernel draws the interpreter's numbers. Its state is one array:
# the 624 words, the position, and gauss()'s second value (whether there is one, and it); Measurement moves it
# to and from a random.Random, which the interpreter draws from and an FMU state pickles.
WORDS, POSITION, HAS_NEXT, NEXT = 624, 624, 625, 626
TWOPI = 2.0 * math.pi  # random.TWOPI


def mt_word(mt):
    """The generator's next 32-bit word (CPython's genrand_uint32), as a float."""
    i = int(mt[POSITION])
    if i >= 624:  # the twist: every word anew
        for k in range(623):
            y = (int(mt[k]) & 0x80000000) | (int(mt[k + 1]) & 0x7fffffff)
            j = k + 397 if k < 227 else k - 227
            mt[k] = float(int(mt[j]) ^ (y >> 1) ^ (0x9908b0df if y & 1 else 0))
        y = (int(mt[623]) & 0x80000000) | (int(mt[0]) & 0x7fffffff)
        mt[623] = float(int(mt[396]) ^ (y >> 1) ^ (0x9908b0df if y & 1 else 0))
        i = 0
    y = int(mt[i])
    mt[POSITION] = float(i + 1)
    y = y ^ (y >> 11)
    y = y ^ ((y << 7) & 0x9d2c5680)
    y = y ^ ((y << 15) & 0xefc60000)
    y = y ^ (y >> 18)
    return float(y)


def mt_random(mt):
    """random.random(): 53 bits from two words, in [0, 1)."""
    a = int(mt_word(mt)) >> 5
    b = int(mt_word(mt)) >> 6
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0)


def mt_gauss(mt):
    """random.gauss(0.0, 1.0): Box-Muller, the second value kept for the next call."""
    if mt[HAS_NEXT] != 0.0:
        mt[HAS_NEXT] = 0.0
        return 0.0 + mt[NEXT] * 1.0
    x2pi = mt_random(mt) * TWOPI
    g2rad = math.sqrt(-2.0 * math.log(1.0 - mt_random(mt)))
    z = math.cos(x2pi) * g2rad
    mt[HAS_NEXT] = 1.0
    mt[NEXT] = math.sin(x2pi) * g2rad
    return 0.0 + z * 1.0


def sense_drawn(mt, x, noise, sigma, bias, resolution, chain, state, dt, heave_tau, y):
    """The kernel's entry: the 12 draws from the generator ``mt`` in channel order, then sense()."""
    for i in range(12):
        noise[i] = mt_gauss(mt)
    sense(x, noise, sigma, bias, resolution, chain, state, dt, heave_tau, y)


def generator_array(rng: random.Random) -> array:
    """The compiled generator's state array at ``rng``'s position."""
    _, words, following = rng.getstate()
    return array("d", [*words, 0.0 if following is None else 1.0, 0.0 if following is None else following])


def generator_state(mt: array) -> tuple:
    """random.Random.getstate() of the compiled generator's state array."""
    return 3, tuple(int(w) for w in mt[:WORDS + 1]), mt[NEXT] if mt[HAS_NEXT] else None


def native_sense(library, mt: array, sigma: array, bias: array, resolution: array, chain: bool, state: array,
                 heave_tau: float):
    """sense_drawn() as the compiled kernel over a Measurement's arrays, which it is bound to once: the function
    it returns takes the true state and the time since the last sample (the same bits as the interpreter)."""
    A = ADDRESS
    kernel, frame = framed(library, "sense_drawn", mt=A, x=A, noise=A, sigma=A, bias=A, resolution=A,
                           chain=ctypes.c_long, state=A, dt=ctypes.c_double, heave_tau=ctypes.c_double, y=A)
    noise, y = array("d", [0.0] * 12), array("d", [0.0] * 12)
    frame.mt, frame.noise, frame.sigma, frame.bias, frame.resolution, frame.state, frame.y = map(
        address, (mt, noise, sigma, bias, resolution, state, y))
    frame.chain, frame.heave_tau = int(chain), heave_tau

    def compiled(x, dt: float) -> list[float]:
        xs = array("d", x)
        if len(xs) != 12:  # the kernel reads exactly these many
            raise ValueError(f"the sensors take 12 channels, not {len(xs)}")
        frame.x, frame.dt = address(xs), dt
        if kernel():
            raise OverflowError(frame.error_value)
        return y.tolist()

    compiled.arrays = mt, noise, sigma, bias, resolution, state, y  # kept alive with the function that writes them
    return compiled


class Measurement:
    """The sensors' state between samples: the noise generator and, for the chain, the heave filter."""

    def __init__(self, sensors: Sensors):
        self.sensors = sensors
        self.rng = random.Random(sensors.seed)
        self.sigma = array("d", sensors.sigma)
        self.bias, self.resolution = array("d", sensors.bias), array("d", sensors.resolution)
        self.filter = array("d", [0.0, 0.0, 0.0])  # SEEN, DEPTH, HEAVE
        if any(len(a) != len(CHANNELS) for a in (self.sigma, self.bias, self.resolution)):
            raise ValueError(f"the sensors take a sigma, bias and resolution per channel ({len(CHANNELS)})")
        self.faults = [(i, f) for i, f in enumerate(sensors.faults) if f.active]
        self.last: list[float] | None = None  # the last output, which a freeze or dropout holds
        self.valid = [1.0] * len(CHANNELS)
        self._kernel()

    def _kernel(self) -> None:
        """The draws and sense() compiled where the plant's kernel loads (the plant reports why not), from a
        state array kept at ``rng``'s position; else interpreted, from ``rng``."""
        library, _ = load(Path(__file__).parent, "plant")
        self.compiled = self.generator = None
        if library is not None:
            s = self.sensors
            self.generator = generator_array(self.rng)
            self.compiled = native_sense(library, self.generator, self.sigma, self.bias, self.resolution, s.chain,
                                         self.filter, s.heave_tau)

    # pickling (FMU state): the generator as a random.Random at its position; the kernel is found again
    def __getstate__(self) -> dict:
        if self.generator is not None:
            self.rng.setstate(generator_state(self.generator))
        return {k: v for k, v in self.__dict__.items() if k not in ("compiled", "generator")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._kernel()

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
        if self.compiled is not None:
            return self.compiled(x, dt or 0.0)
        gauss = self.rng.gauss
        draws = [gauss(0.0, 1.0) for _ in CHANNELS]  # in channel order: the stream the results depend on
        y = [0.0] * len(CHANNELS)
        sense(x, draws, self.sigma, self.bias, self.resolution, int(s.chain), self.filter, dt or 0.0, s.heave_tau, y)
        return y
