"""The control laws in the consistent earth-frame form of SPEC.md, and the sampled controller.

A law is a baseline (PD (28), PID, BS (38)) optionally robustified by the STA observer: RPD (29-30)
is PD + observer, RBS (39-40) is BS + observer. The controller works on eta = [x y z phi theta psi]
and eta_dot = J(eta) nu, computes tau_eta, and sends the body-frame tau = J(eta)^T tau_eta.
"""

from __future__ import annotations

import ctypes
import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path

from plant.kinematics import SingularAttitudeError, rates, rotation, wrap_angle
from plant.native import ADDRESS, address, framed, load

from .nominal import NominalModel, nominal_bias
from .observer import (
    DEFAULT_L,
    OBS_D_HAT,
    OBS_SIGMA_HAT,
    StaObserver,
    levant_gains,
    sign,
    sta_drift,
    sta_sigma,
    sta_update,
)

LAWS = ("PD", "PID", "RPD", "BS", "RBS")
BASELINE = {"PD": "PD", "PID": "PID", "RPD": "PD", "BS": "BS", "RBS": "BS"}
ROBUST = ("RPD", "RBS")


def _six(x) -> list[float]:
    """A per-DOF gain as six floats: a 6-sequence, or one number for every DOF."""
    return [float(a) for a in x] if hasattr(x, "__len__") else [float(x)] * 6


@dataclass(frozen=True)
class Gains:
    """Per-DOF gains (6-vectors over x y z phi theta psi) and the adaptive-gain rates."""

    Kp: tuple = (40.0, 40.0, 120.0, 4.0, 4.0, 4.0)
    Kd: tuple = (40.0, 40.0, 60.0, 1.5, 1.5, 1.5)
    Ki: tuple = (10.0, 10.0, 40.0, 1.0, 1.0, 1.0)
    Lambda: tuple = (1.5,) * 6  # BS: e2 = e1_dot + Lambda e1 (the paper's second Gamma)
    Upsilon: tuple = (2.0,) * 6
    beta: float = 0.01  # RPD: K_hat_dot = beta ||e_dot||  (30)
    beta_BS: float = 0.01  # RBS: K_hat_dot = beta_BS ||e2||  (40)
    K_hat0: float = 0.0

    def validate(self, law: str, controlled) -> Gains:
        needed = {"PD": ("Kp", "Kd"), "PID": ("Kp", "Kd", "Ki"), "BS": ("Lambda", "Upsilon")}[BASELINE[law]]
        dofs = ("x", "y", "z", "phi", "theta", "psi")
        for name in needed:
            values = _six(getattr(self, name))
            for i in (i for i, c in enumerate(controlled) if c):
                if not values[i] > 0.0:
                    raise ValueError(f"gain {name}.{dofs[i]} = {values[i]!r} must be > 0 for {law} "
                                     "(positive definite)")
        for name in ("beta", "beta_BS", "K_hat0"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"gain {name} = {getattr(self, name)!r} must be >= 0")
        return self


@dataclass
class ControlOutput:
    tau: list  # body frame, saturated: what the plant receives
    tau_eta: list  # earth frame, before saturation
    e: list
    d_hat: list
    sigma_hat: list
    K_hat: float
    saturated: bool


# The controller's arrays, as the kernel function `sample` reads and writes them (offsets):
# parameters: per-DOF gains, nominal M_eta and its inverse, the controlled DOF, the actuator limits; then scalars
KP, KD, KI, LAMBDA, UPSILON, MASS, M_INV, MASK, LIMIT = 0, 6, 12, 18, 24, 30, 36, 42, 48
LAW_BASELINE, LAW_ROBUST, BETA, TS, DELAY, ACTUATOR_TAU, DECAY, SHARE, PARAMS = 54, 55, 56, 57, 58, 59, 60, 61, 62
BASELINE_CODE = {"PD": 0, "PID": 1, "BS": 2}
PID_CODE, BS_CODE = 1.0, 2.0
# state: the PID integral, the command sent last, the lagging actuators' force, the drift held, K_hat, psi
INTEGRAL, SENT, FORCE, F_PREV, K_HAT, PSI, PSI_SET, F_PREV_SET, STATE = 0, 6, 12, 18, 24, 25, 26, 27, 28
# inputs and outputs
ETA, NU, ETA_D, ETA_D_DOT, ETA_D_DDOT, INPUTS = 0, 6, 12, 18, 24, 30
INPUT_NAMES = ("eta", "nu", "eta_d", "eta_d_dot", "eta_d_ddot")
TAU, TAU_ETA, D_HAT, ERROR, SIGMA_HAT, K_HAT_OUT, SATURATED, OUTPUTS = 0, 6, 12, 18, 24, 30, 31, 32


class InputNotFinite(ValueError):
    """The input at this index of a sample's inputs is NaN or infinite."""


@dataclass
class Controller:
    """Sampled observer + control law; call :meth:`update` once per sample time ``Ts``.

    The arithmetic of a sample is :func:`sample`, written in the subset of Python that plant/ccode.py
    translates to C: the compiled kernel (controller/ccode.py, built into the FMU) runs it where it
    loads, the interpreter where it does not or ``AUV_COSIM_PURE_PYTHON=1``, with the same numbers.
    """

    law: str = "RPD"
    gains: Gains = field(default_factory=Gains)
    nominal: NominalModel = field(default_factory=NominalModel)
    observer: StaObserver | None = None
    controlled: tuple = (False, False, True, False, False, True)
    tau_max: tuple = (65.0, 65.0, 65.0, 16.0, 16.0, 16.0)
    Ts: float = 0.05
    # Samples between computing a command and its acting on the plant, as the host's coupling imposes:
    # 0 in the paper's loop (read, compute, send within one sample: Gauss-Seidel, controller first),
    # 1 under Jacobi (libcosim, ecos, most FMI masters), where the command computed from the
    # measurement at t_k acts during [t_k+1, t_k+2]. The observer's drift uses the command that acts.
    delay: int = 0
    # Time constant (s) of a first-order lag between the command and the force the actuators produce, 0
    # for none. Told it, the observer's drift uses the force the lag lets through over each sample
    # instead of the command: on thrusters that lag, a drift model without the lag is off by the force
    # still to come, which the observer reads as a disturbance and feeds back (an oscillation).
    actuator_tau: float = 0.0

    def __post_init__(self):
        if self.law not in LAWS:
            raise ValueError(f"unknown law {self.law!r}; known laws: {', '.join(LAWS)}")
        if not (self.Ts > 0.0 and math.isfinite(self.Ts)):
            raise ValueError(f"sample time Ts = {self.Ts!r} must be > 0")
        if self.delay not in (0, 1):
            raise ValueError(f"parameter delay = {self.delay!r} must be 0 (Gauss-Seidel, controller first) or 1 "
                             "(Jacobi) samples")
        if not (self.actuator_tau >= 0.0 and math.isfinite(self.actuator_tau)):
            raise ValueError(f"parameter actuator.tau = {self.actuator_tau!r} must be >= 0 s (0: no lag)")
        self.mask = [bool(c) for c in self.controlled]
        self.limit = [float(x) for x in self.tau_max]
        if not all(x > 0.0 for x in self.limit):
            raise ValueError(f"actuator limits tau_max = {self.tau_max} must all be > 0")
        if self.observer is None:
            K1, K2 = zip(*map(levant_gains, DEFAULT_L))
            self.observer = StaObserver(K1=K1, K2=K2, Gamma=(1.0,) * 6, h=self.Ts)
        n = self.nominal
        # M_eta: the yaw rotation J (53) leaves the isotropic translational mass unchanged
        self.M = [float(x) for x in (n.m, n.m, n.m, n.Ix, n.Iy, n.Iz)]
        self.M_inv = [1.0 / x for x in self.M]
        self._decay = self._share = 0.0
        if self.actuator_tau > 0.0:  # the lag's exact step over a sample with its input held
            self._decay = math.exp(-self.Ts / self.actuator_tau)
            self._share = self.actuator_tau / self.Ts * (1.0 - self._decay)  # the decaying part's mean
        self._state = array("d", [0.0] * STATE)
        self._state[K_HAT] = float(self.gains.K_hat0)
        self._params = array("d", [0.0] * PARAMS)
        self._nominal_params = array("d", self.nominal.params())
        self._out = array("d", [0.0] * OUTPUTS)
        self.retune(self.gains)
        self._bind()

    def _bind(self) -> None:
        """Run the samples compiled where the kernel loads, else interpreted; ``kernel_notice`` says why
        not, or is empty. Both work on the same arrays of doubles."""
        library, self.kernel_notice = load(Path(__file__).parent, "controller")
        self._kernel = None
        if library is not None:
            self._kernel, self._frame = framed(library, "sample", **dict.fromkeys(("p", "nm", "op", "os", "st", "inp",
                                                                                  "out"), ADDRESS))
            f = self._frame
            f.p, f.nm, f.op, f.os, f.st, f.out = map(address, (self._params, self._nominal_params, self.observer.params,
                                                               self.observer.state, self._state, self._out))

    def attach(self, table, inputs: int, outputs: int, count: int) -> None:
        """Sample from and into ``table``, a writable buffer of doubles (an FMU's variables): the inputs from
        table[inputs:inputs + 30] (eta, nu, eta_d, eta_d_dot, eta_d_ddot) and the first ``count`` outputs
        (offsets above) into table[outputs:outputs + count], with :meth:`sample_attached`."""
        row = table[inputs:inputs + INPUTS]
        self._attached = row, ctypes.addressof(ctypes.c_char.from_buffer(row)), table[outputs:outputs + count], \
            memoryview(self._out)[:count]

    # pickling (FMU state): the kernel is bound again when restored, and the table attached again by its owner
    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items()
                if k not in ("_kernel", "_frame", "_attached")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    @property
    def integral(self) -> list[float]:
        return list(self._state[INTEGRAL:INTEGRAL + 6])

    @property
    def K_hat(self) -> float:
        return self._state[K_HAT]

    def retune(self, gains: Gains) -> None:
        """Take new law gains and adaptive rates from the next sample on; the observer, the integral and
        K_hat keep their state (K_hat0 matters only at the start)."""
        gains.validate(self.law, self.mask)
        self.gains = gains
        self.Kp, self.Kd, self.Ki = _six(gains.Kp), _six(gains.Kd), _six(gains.Ki)
        self.Lambda, self.Upsilon = _six(gains.Lambda), _six(gains.Upsilon)
        baseline = BASELINE[self.law]
        values = [*self.Kp, *self.Kd, *self.Ki, *self.Lambda, *self.Upsilon, *self.M, *self.M_inv,
                  *(1.0 if c else 0.0 for c in self.mask), *self.limit, float(BASELINE_CODE[baseline]),
                  1.0 if self.law in ROBUST else 0.0, float(gains.beta_BS if baseline == "BS" else gains.beta),
                  float(self.Ts), float(self.delay), float(self.actuator_tau), self._decay, self._share]
        for i, x in enumerate(values):
            self._params[i] = x

    def update(self, eta, nu, eta_d, eta_d_dot, eta_d_ddot) -> ControlOutput:
        out = self.compute([*eta, *nu, *eta_d, *eta_d_dot, *eta_d_ddot]).tolist()
        return ControlOutput(out[TAU:TAU + 6], out[TAU_ETA:TAU_ETA + 6], out[ERROR:ERROR + 6], out[D_HAT:D_HAT + 6],
                             out[SIGMA_HAT:SIGMA_HAT + 6], out[K_HAT_OUT], out[SATURATED] != 0.0)

    def compute(self, row) -> array:
        """One sample from its inputs in a row (eta, nu, eta_d, eta_d_dot, eta_d_ddot: the offsets above): the
        outputs' array (offsets above), valid until the next sample."""
        inputs = array("d", row)
        if len(inputs) != INPUTS:
            raise ValueError(f"a sample takes 6 numbers for each of {', '.join(INPUT_NAMES)}, not {len(inputs)} in all")
        self._sample(inputs, address(inputs))
        return self._out

    def sample_attached(self) -> None:
        """One sample from the attached table's inputs into its outputs (:meth:`attach`)."""
        inputs, at, outputs, out = self._attached
        self._sample(inputs, at)
        outputs[:] = out

    def _sample(self, inputs, at: int) -> None:
        """One sample of the 30 doubles ``inputs``, at address ``at``, into the outputs' array."""
        try:
            if self._kernel is not None:
                self._frame.inp = at
                code = self._kernel()
                if code == 1:
                    raise SingularAttitudeError(self._frame.error_value)
                if code == 2:
                    raise InputNotFinite(int(self._frame.error_value))
            else:
                obs = self.observer
                sample(self._params, self._nominal_params, obs.params, obs.state, self._state, inputs, self._out)
        except InputNotFinite as bad:
            i = bad.args[0] // 6
            raise ValueError(f"input {INPUT_NAMES[i]} = {inputs[6 * i:6 * i + 6].tolist()} is not finite") from None


def sample(p, nm, op, os, st, inp, out) -> None:
    """One sample of the observer and the law: parameters ``p``, nominal model ``nm``, observer parameters
    ``op`` and state ``os``, controller state ``st``, inputs ``inp`` (offsets above); the outputs into ``out``."""
    for j in range(INPUTS):
        if not math.isfinite(inp[j]):
            raise InputNotFinite(j)
    eta = [0.0] * 6
    nu = [0.0] * 6
    eta_d = [0.0] * 6
    eta_d_dot = [0.0] * 6
    eta_d_ddot = [0.0] * 6
    z1 = [0.0] * 6
    for j in range(6):
        eta[j] = inp[ETA + j]
        nu[j] = inp[NU + j]
        eta_d[j] = inp[ETA_D + j]
        eta_d_dot[j] = inp[ETA_D_DOT + j]
        eta_d_ddot[j] = inp[ETA_D_DDOT + j]
        z1[j] = eta[j]
    # continuous yaw for the observer, whether or not the plant wraps its heading
    if st[PSI_SET] == 0.0:
        st[PSI] = z1[5]
    else:
        st[PSI] = st[PSI] + wrap_angle(z1[5] - st[PSI])
    st[PSI_SET] = 1.0
    z1[5] = st[PSI]
    R = [0.0] * 9
    T = [0.0] * 9
    rotation(eta[3], eta[4], eta[5], R)
    rates(eta[3], eta[4], T)
    z2 = [0.0] * 6  # eta_dot = J(eta) nu
    for i in range(3):
        z2[i] = R[3 * i] * nu[0] + R[3 * i + 1] * nu[1] + R[3 * i + 2] * nu[2]
        z2[3 + i] = T[3 * i] * nu[3] + T[3 * i + 1] * nu[4] + T[3 * i + 2] * nu[5]
    e = [0.0] * 6
    e_dot = [0.0] * 6
    for j in range(6):
        e[j] = z1[j] - eta_d[j]
        if j >= 3:
            e[j] = wrap_angle(e[j])
        e_dot[j] = z2[j] - eta_d_dot[j]

    sigma = [0.0] * 6
    sta_sigma(op, z1, z2, sigma)
    f_prev = [0.0] * 6
    for j in range(6):
        f_prev[j] = st[F_PREV + j]
    sta_update(op, os, sigma, f_prev, st[F_PREV_SET] != 0.0)
    bias_z2 = [0.0] * 6
    bias_ref = [0.0] * 6
    nominal_bias(nm, z1, z2, z2, bias_z2)
    nominal_bias(nm, z1, z2, eta_d_dot, bias_ref)
    F = [0.0] * 6  # F(z) = -M^-1 (C z2 + D z2 + g), eq. (8)
    for j in range(6):
        F[j] = -(bias_z2[j] * p[M_INV + j])

    baseline = p[LAW_BASELINE]
    robust = p[LAW_ROBUST] != 0.0
    s = [0.0] * 6  # the sliding variable: e2 for BS, e_dot otherwise
    K_sgn = [0.0] * 6  # the adaptive switching term K_hat sgn(s)
    tau_eta = [0.0] * 6
    for j in range(6):
        s[j] = e_dot[j] + p[LAMBDA + j] * e[j] if baseline == BS_CODE else e_dot[j]
        if robust and p[MASK + j] != 0.0:
            K_sgn[j] = st[K_HAT] * sign(s[j])
        d_hat = os[OBS_D_HAT + j]
        if baseline == BS_CODE:
            lam = p[LAMBDA + j]
            bracket = eta_d_ddot[j] - e[j] - F[j] + lam * (lam * e[j] - s[j]) - p[UPSILON + j] * s[j]
            if robust:  # the STA compensation -d_hat and the adaptive switching term
                bracket = bracket - d_hat - K_sgn[j]
            tau_eta[j] = p[MASS + j] * bracket
        else:
            t = p[MASS + j] * eta_d_ddot[j] + bias_ref[j] - p[KP + j] * e[j] - p[KD + j] * e_dot[j]
            if baseline == PID_CODE:
                t = t - p[KI + j] * st[INTEGRAL + j]
            if robust:
                t = t - p[MASS + j] * d_hat - K_sgn[j]
            tau_eta[j] = t
        if p[MASK + j] == 0.0:
            tau_eta[j] = 0.0

    # tau = J^T tau_eta, saturated
    tau_cmd = [0.0] * 6
    tau = [0.0] * 6
    saturated = False
    for j in range(3):
        tau_cmd[j] = R[j] * tau_eta[0] + R[3 + j] * tau_eta[1] + R[6 + j] * tau_eta[2]
        tau_cmd[3 + j] = T[j] * tau_eta[3] + T[3 + j] * tau_eta[4] + T[6 + j] * tau_eta[5]
    for j in range(6):
        tau[j] = min(max(tau_cmd[j], -p[LIMIT + j]), p[LIMIT + j])
        if tau[j] != tau_cmd[j]:
            saturated = True
    applied = [0.0] * 6
    if saturated:
        to_earth(R, eta[3], eta[4], tau, applied)
    else:
        for j in range(6):
            applied[j] = tau_eta[j]
    if baseline == PID_CODE:  # no integrator growth while the actuators cannot follow (anti-windup)
        for j in range(6):
            grows = p[MASK + j] != 0.0 and abs(applied[j] - tau_eta[j]) <= 1e-9 * (1.0 + abs(tau_eta[j]))
            st[INTEGRAL + j] = st[INTEGRAL + j] + (e[j] if grows else 0.0) * p[TS]
    if robust and not saturated:  # nor adaptive-gain growth
        norm2 = 0.0
        for j in range(6):
            if p[MASK + j] != 0.0:
                norm2 = norm2 + s[j] * s[j]
        st[K_HAT] = st[K_HAT] + p[TS] * p[BETA] * math.sqrt(norm2)
    # the force acting over [t_k, t_k+1]: this sample's command, or the previous one carried into
    # the earth frame at this sample's attitude; behind a lag, the mean of what the lag lets through
    acting = [0.0] * 6
    command = [0.0] * 6
    for j in range(6):
        command[j] = tau[j] if p[DELAY] == 0.0 else st[SENT + j]
    if p[ACTUATOR_TAU] > 0.0:
        mean = [0.0] * 6
        for j in range(6):
            c = command[j]
            f = st[FORCE + j]
            mean[j] = c + (f - c) * p[SHARE]
            st[FORCE + j] = c + (f - c) * p[DECAY]
        to_earth(R, eta[3], eta[4], mean, acting)
    elif p[DELAY] == 0.0:
        for j in range(6):
            acting[j] = applied[j]
    else:
        to_earth(R, eta[3], eta[4], command, acting)
    minv_acting = [0.0] * 6
    for j in range(6):
        st[SENT + j] = tau[j]
        minv_acting[j] = p[M_INV + j] * acting[j]
    sta_drift(op, F, z2, minv_acting, f_prev)
    for j in range(6):
        st[F_PREV + j] = f_prev[j]
    st[F_PREV_SET] = 1.0

    for j in range(6):
        out[TAU + j] = tau[j]
        out[TAU_ETA + j] = tau_eta[j]
        out[ERROR + j] = e[j]
        out[D_HAT + j] = os[OBS_D_HAT + j]
        out[SIGMA_HAT + j] = os[OBS_SIGMA_HAT + j]
    out[K_HAT_OUT] = st[K_HAT]
    out[SATURATED] = 1.0 if saturated else 0.0


def to_earth(R, phi: float, theta: float, tau, out) -> None:
    """J^-T tau into ``out``, R the rotation's 9 entries: R^-T = R, and T^-T from the closed form
    T^-1 = [[1, 0, -s0], [0, c1, c0 s1], [0, -s1, c0 c1]] (s0 = sin theta, c1 = cos phi, ...)."""
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(theta)
    sth = math.sin(theta)
    for i in range(3):
        out[i] = R[3 * i] * tau[0] + R[3 * i + 1] * tau[1] + R[3 * i + 2] * tau[2]
    out[3] = tau[3]
    out[4] = cphi * tau[4] - sphi * tau[5]
    out[5] = -sth * tau[3] + cth * sphi * tau[4] + cth * cphi * tau[5]


def earth_from_body(R, phi: float, theta: float, tau) -> list[float]:
    """J^-T tau (:func:`to_earth`) for R as three row tuples."""
    out = [0.0] * 6
    to_earth([x for row in R for x in row], phi, theta, tau, out)
    return out
