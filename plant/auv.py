"""The simulated vehicle: state, fixed-step RK4 integration, scenario physics and sensors.

Standard library only: this is the code the plant FMU runs.
"""

from __future__ import annotations

import ctypes
import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path

from . import thrusters as _thrusters
from .current import Current, CurrentState
from .inertia import inverse, mass_matrix_rows
from .kinematics import THETA_MAX, SingularAttitudeError, down_row, rotation_rows
from .latency import DelayLine
from .native import ADDRESS, address, framed, load
from .parameters import LINEAR_DAMPING, QUADRATIC_DAMPING, Vehicle
from .sensors import Measurement, Sensors
from .tether import Tether
from .thrusters import MAX_THRUSTERS, Thrusters, ThrusterState

DOF_FORCES = ("X", "Y", "Z", "K", "M", "N")
ETA = ("x", "y", "z", "phi", "theta", "psi")
NU = ("u", "v", "w", "p", "q", "r")
# A communication step is split into at most this many RK4 sub-steps (about 0.2 s of computing): a
# longer step or a smaller h is refused rather than left to run unbounded.
MAX_SUBSTEPS = 10_000
# A latency is a delay line of that many samples, made at initialisation: bounded like the sub-steps so
# that no value makes exitInitializationMode run unbounded (1,000 samples are 50 s at 50 ms).
MAX_LATENCY = 1_000
_TAU = [f"tau.{d}" for d in DOF_FORCES]
_W = [f"w.{d}" for d in DOF_FORCES]


@dataclass(frozen=True)
class Payload:
    """A mass on a rope, tied at ``r`` (body frame); it pulls only while it hangs above the floor.

    The rope tension is the payload's weight in water; its inertia and drag (335 g against a 28 kg
    vehicle with ~18 kg heave added mass) are neglected, so it acts as a quasi-static force.
    """

    m: float = 0.0
    rho: float = 7850.0
    r: tuple[float, float, float] = (0.0, 0.0, 0.0)
    L: float = 0.6
    floor_z: float = 2.0
    rho_water: float = 1000.0

    def wet_weight(self, g: float) -> float:
        return self.m * g * (1.0 - self.rho_water / self.rho)

    def validate(self) -> Payload:
        checks = (
            ("payload.m", self.m, self.m >= 0.0, ">= 0"),
            ("payload.rho", self.rho, self.rho > 0.0, "> 0"),
            ("rope.L", self.L, self.L >= 0.0, ">= 0"),
            ("rho_water", self.rho_water, self.rho_water > 0.0, "> 0"),
        )
        _check_all(checks)
        _check_finite({"floor.z": self.floor_z, **dict(zip(("payload.x", "payload.y", "payload.z"), self.r))})
        return self


@dataclass(frozen=True)
class ScenarioPhysics:
    """Physical changes of the paper's scenarios, what a real pool adds, and the actuator limits.

    ``trim_B`` is the net-buoyancy error of the vehicle's trim against its parameter set's B (water
    density, trapped air, trim weights), acting at the CB like the floater. The latencies delay, by
    whole communication steps, the measured outputs and the command the plant applies."""

    floater_B: float = 0.0
    trim_B: float = 0.0
    extra_damping: tuple[float, ...] = (0.0,) * 6
    payload: Payload = field(default_factory=Payload)
    tether: Tether = field(default_factory=Tether)
    tau_max: tuple[float, ...] = (math.inf,) * 6
    thrusters: Thrusters | None = None  # None: the force is applied as commanded, within tau_max
    measurement_latency: int = 0
    command_latency: int = 0
    current: Current = field(default_factory=Current)

    def validate(self) -> ScenarioPhysics:
        _check_finite({"floater.B": self.floater_B, "trim.B": self.trim_B})
        checks = [
            (f"extra_damping.{d}", x, x > -1.0, "> -1 (damping may not turn negative)")
            for d, x in zip(DOF_FORCES, self.extra_damping)
        ]
        checks += [(f"tau_max.{d}", x, x > 0.0, "> 0") for d, x in zip(DOF_FORCES, self.tau_max)]
        _check_all(checks)
        self.payload.validate()
        self.tether.validate()
        for name, k in (("latency.measurement", self.measurement_latency), ("latency.command", self.command_latency)):
            if not 0 <= k <= MAX_LATENCY:
                raise ValueError(f"parameter {name} = {k!r} must be a whole number of samples from 0 to {MAX_LATENCY}")
        self.current.validate()
        if self.thrusters is not None:
            self.thrusters.validate()
        return self


STATE = ETA + NU
_DERIVATIVES = tuple(f"d{n}" for n in STATE)

# x_dot = f(x, force) as statements over the scalar names STATE and f0..f5, giving d<name> for each
# state. The same physics as plant/dynamics.py's matrices (eq. 1-2, 41-49; tested equal to round-off),
# written out because numpy's per-call cost on 6x6 matrices would be most of a step's time. {a0}..{b2}
# (M nu) and {M_inv0}..{M_inv5} (M^-1 F) are the mass matrix's nonzero terms, filled in per vehicle.
_RHS = """\
if not abs(theta) < THETA_MAX:
    raise SingularAttitudeError(theta)
cphi = cos(phi); sphi = sin(phi); cth = cos(theta); sth = sin(theta); cpsi = cos(psi); spsi = sin(psi)
# J1 = Rzyx and J2 = Tzyx (eq. 49)
R01 = -spsi * cphi + cpsi * sth * sphi; R02 = spsi * sphi + cpsi * cphi * sth
R11 = cpsi * cphi + sphi * sth * spsi; R12 = -cpsi * sphi + spsi * cphi * sth
R20 = -sth; R21 = cth * sphi; R22 = cth * cphi
# C(nu) nu = [-(a x nu2); -(a x nu1) - (b x nu2)] with [a; b] = M nu (Fossen's m2c)
a0 = {a0}; a1 = {a1}; a2 = {a2}; b0 = {b0}; b1 = {b1}; b2 = {b2}
# generalised force: f + payload - C nu - D nu - g
F0 = f0 + a1 * r - a2 * q - (lin0 + quad0 * abs(u)) * u - WB * sth
F1 = f1 + a2 * p - a0 * r - (lin1 + quad1 * abs(v)) * v + WB * cth * sphi
F2 = f2 + a0 * q - a1 * p - (lin2 + quad2 * abs(w)) * w + WB * cth * cphi
F3 = (f3 + a1 * w - a2 * v + b1 * r - b2 * q - (lin3 + quad3 * abs(p)) * p
      + gy * cth * cphi - gz * cth * sphi)
F4 = (f4 + a2 * u - a0 * w + b2 * p - b0 * r - (lin4 + quad4 * abs(q)) * q
      - gz * sth - gx * cth * cphi)
F5 = (f5 + a0 * v - a1 * u + b0 * q - b1 * p - (lin5 + quad5 * abs(r)) * r
      + gx * cth * sphi + gy * sth)
{payload}tth = sth / cth
dx = cpsi * cth * u + R01 * v + R02 * w{cx}
dy = spsi * cth * u + R11 * v + R12 * w{cy}
dz = R20 * u + R21 * v + R22 * w
dphi = p + sphi * tth * q + cphi * tth * r
dtheta = cphi * q - sphi * r
dpsi = (sphi * q + cphi * r) / cth
du = {M_inv0}; dv = {M_inv1}; dw = {M_inv2}; dp = {M_inv3}; dq = {M_inv4}; dr = {M_inv5}
"""

# the hanging payload pulls straight down at r: body force R^T (0, 0, T) and its moment
_PAYLOAD = """\
if z + R20 * rx + R21 * ry + R22 * rz + reach < floor:
    fx = R20 * tension; fy = R21 * tension; fz = R22 * tension
    F0 += fx; F1 += fy; F2 += fz
    F3 += ry * fz - rz * fy; F4 += rz * fx - rx * fz; F5 += rx * fy - ry * fx
"""


def sparse_products(A, names) -> list[str]:
    """The rows of A @ [names] as expressions with A's zero entries left out and its values inlined:
    a vehicle with planes of symmetry has about a third of its mass matrix's 36 entries nonzero."""
    rows = []
    for row in A:
        rows.append(" + ".join(f"{float(c)!r} * {n}" for c, n in zip(row, names) if c != 0.0) or "0.0")
    return rows


_DERIVATIVES_FUNCTION = """\
def derivatives(state, force):
    {x} = state
    {inputs} = force
{rhs}
    return [{dx}]
"""

# classical RK4: {k} is k1 + 2 k2 + 2 k3 + k4 summed left to right, {s} the state at the start of a step
_ADVANCE_FUNCTION = """\
def advance(state, force, n, h{thruster_args}):
    {x} = state
    {inputs} = force
    half = 0.5 * h
    sixth = h / 6.0
{before}    for step in range(n):
{forces}        {s} = {x}
{rhs}
        {k} = {dx}
        {x} = {s_half_dx}
{rhs}
        {k} = {k_2dx}
        {x} = {s_half_dx}
{rhs}
        {k} = {k_2dx}
        {x} = {s_h_dx}
{rhs}
        {x} = {s_final}
{after}    return [{x}]
"""

# With thrusters (plant/thrusters.py), ``tau`` is allocated and driven once, and each sub-step's force is
# the thrusters' mean over it plus ``force``'s w; ``applied`` gets the thrust's mean over the step.
_THRUSTERS = {
    "thruster_args": ", tau, tp, ts, t, applied",
    "before": f"""\
    command = [0.0] * {MAX_THRUSTERS}
    body = [0.0] * 6
    thrusters_command(tp, ts, tau, command)
    for j in range(6):
        applied[j] = 0.0
""",
    "forces": """\
        thrusters_substep(tp, ts, command, t + step * h, body)
        f0 = body[0] + w0; f1 = body[1] + w1; f2 = body[2] + w2; f3 = body[3] + w3; f4 = body[4] + w4
        f5 = body[5] + w5
        for j in range(6):
            applied[j] = applied[j] + body[j]
""",
    "after": """\
    thrusters_output(tp, ts)
    for j in range(6):
        applied[j] = applied[j] / n
""",
}
THRUSTER_FUNCTIONS = ("thrusters_command", "thrusters_substep", "thrusters_output")


# the constants the model's text names, in the order the native kernel reads them after M and M^-1
CONSTANTS = ("WB", "tension", "reach", "floor", "gx", "gy", "gz", "rx", "ry", "rz",
             *(f"lin{i}" for i in range(6)), *(f"quad{i}" for i in range(6)))


def model_constants(vehicle: Vehicle, B: float, scale, payload: Payload, tension: float) -> dict[str, float]:
    """The numbers the model's text names, for one vehicle and scenario."""
    numbers = {
        "WB": vehicle.W - B, "tension": tension, "reach": payload.L, "floor": payload.floor_z,
        "gx": vehicle.xG * vehicle.W - vehicle.xB * B, "gy": vehicle.yG * vehicle.W - vehicle.yB * B,
        "gz": vehicle.zG * vehicle.W - vehicle.zB * B, **dict(zip(("rx", "ry", "rz"), payload.r)),
    }
    for i, (lin, quad, s) in enumerate(zip(LINEAR_DAMPING, QUADRATIC_DAMPING, scale)):
        numbers[f"lin{i}"] = -getattr(vehicle, lin) * s
        numbers[f"quad{i}"] = -getattr(vehicle, quad) * s
    # Python floats: one numpy scalar (a caller's parameter) would make every state variable one
    return {name: float(numbers[name]) for name in CONSTANTS}


def model_source(products: dict[str, str], payload: bool, current: bool, thrusters: bool = False) -> str:
    """The text of ``derivatives`` and ``advance`` from _RHS: the one source of the plant's equations,
    run by the interpreter (compile_model) and translated to C (plant/ccode.py). ``products`` gives the
    expressions of M nu ({a0}..{b2}) and M^-1 F ({M_inv0}..{M_inv5}); with ``thrusters``, the advance
    drives the thrusters' functions (THRUSTER_FUNCTIONS) through each sub-step."""
    rhs = _RHS.format(payload=_PAYLOAD if payload else "", cx=" + vcx" if current else "",
                      cy=" + vcy" if current else "", **products)

    def names(fmt):
        return ", ".join(fmt.format(x=x, s=f"{x}_start", k=f"{x}_sum", dx=f"d{x}") for x in STATE)

    def indent(spaces):
        return "\n".join(" " * spaces + line for line in rhs.splitlines())

    flow = ", vcx, vcy" if current else ""
    forces = "f0, f1, f2, f3, f4, f5" + flow
    hooks = _THRUSTERS if thrusters else dict.fromkeys(_THRUSTERS, "")
    fields = {"inputs": "w0, w1, w2, w3, w4, w5" + flow if thrusters else forces, **hooks,
              "x": names("{x}"), "s": names("{s}"), "k": names("{k}"), "dx": names("{dx}"),
              "s_half_dx": names("{s} + half * {dx}"), "s_h_dx": names("{s} + h * {dx}"),
              "k_2dx": names("{k} + 2.0 * {dx}"), "s_final": names("{s} + sixth * ({k} + {dx})")}
    return (_DERIVATIVES_FUNCTION.format(rhs=indent(4), **{**fields, "inputs": forces})
            + _ADVANCE_FUNCTION.format(rhs=indent(8), **fields))


def compile_model(vehicle: Vehicle, B: float, scale, payload: Payload, tension: float, current: bool = False,
                  thrusters: bool = False):
    """(derivatives, advance) for one vehicle and scenario, compiled from _RHS with its constants bound.

    ``derivatives(x, force)`` is x_dot as a list. With ``current``, the velocities of x are relative to
    the water (plant/current.py) and ``force`` carries the current's earth-frame (v_cx, v_cy) after
    the six forces, added to the position's rate. ``advance(x, force, n, h)`` takes n RK4 steps of
    length h with the force held and returns the new state; its four evaluations per step are _RHS
    inlined over local scalars, which removes the calls and lists that cost as much as the physics. With
    ``thrusters``, ``advance(x, w, n, h, tau, tp, ts, t, applied)`` drives the thrusters of the arrays
    ``tp``, ``ts`` (ThrusterState's) with ``tau`` from time t, ``force`` being w (and the current).
    """
    M = mass_matrix_rows(vehicle)
    products = dict(zip(("a0", "a1", "a2", "b0", "b1", "b2"), sparse_products(M, NU)))
    F = [f"F{i}" for i in range(6)]
    products.update((f"M_inv{i}", e) for i, e in enumerate(sparse_products(inverse(M), F)))
    constants: dict = model_constants(vehicle, B, scale, payload, tension)
    constants.update(cos=math.cos, sin=math.sin, THETA_MAX=THETA_MAX, SingularAttitudeError=SingularAttitudeError,
                     **{name: getattr(_thrusters, name) for name in THRUSTER_FUNCTIONS})
    source = model_source(products, bool(tension), current, thrusters)
    exec(compile(source, "<plant model>", "exec"), constants)
    return constants["derivatives"], constants["advance"]


def plant_variant(payload: bool, current: bool, thrusters: bool = False) -> str:
    """The C name of the kernel's advance for the model text with (payload, current, thrusters)."""
    return f"auv_advance_p{int(payload)}c{int(current)}t{int(thrusters)}"


def native_advance(library: ctypes.PyDLL, vehicle: Vehicle, B: float, scale, payload: Payload, tension: float,
                   current: bool = False, thrusters: bool = False):
    """compile_model's ``advance`` as the compiled kernel (plant/ccode.py translates the same text), with
    the same arguments, result and errors, bit for bit."""
    M = mass_matrix_rows(vehicle)
    numbers = [float(c) for row in (*M, *inverse(M)) for c in row]
    numbers += model_constants(vehicle, B, scale, payload, tension).values()
    k = array("d", numbers)
    A = ADDRESS
    thruster_fields = dict(tau=A, tp=A, ts=A, t=ctypes.c_double, applied=A) if thrusters else {}
    kernel, frame = framed(library, plant_variant(bool(tension), current, thrusters), k=A, state=A, force=A,
                           n=ctypes.c_long, h=ctypes.c_double, **thruster_fields, out=A)
    sizes = len(STATE), 8 if current else 6
    out = array("d", [0.0] * len(STATE))
    frame.k, frame.out = address(k), address(out)

    def arrays(state, force):
        if (len(state), len(force)) != sizes:  # the kernel reads exactly these many
            raise ValueError(f"state and force of {len(state)} and {len(force)} numbers: the model takes {sizes}")
        x, f = array("d", state), array("d", force)
        frame.state, frame.force = x.buffer_info()[0], f.buffer_info()[0]
        return x, f

    if thrusters:
        def advance(state, force, n, h, tau, tp, ts, t, applied):
            x, f = arrays(state, force)
            u = array("d", tau)
            if len(u) != 6 or len(ts) != _thrusters.STATE_SIZE or len(applied) != 6:
                raise ValueError(f"tau, thruster state and applied force of {len(u)}, {len(ts)} and {len(applied)} "
                                 f"numbers: the model takes 6, {_thrusters.STATE_SIZE} and 6")
            frame.n, frame.h, frame.tau, frame.tp, frame.ts, frame.t, frame.applied = \
                n, h, address(u), address(tp), address(ts), t, address(applied)
            if kernel():
                raise SingularAttitudeError(frame.error_value)
            return out.tolist()
    else:
        def advance(state, force, n, h):
            x, f = arrays(state, force)  # alive until the kernel has read them
            frame.n, frame.h = n, h
            if kernel():
                raise SingularAttitudeError(frame.error_value)
            return out.tolist()

    advance.constants = k  # kept alive with the function that reads it

    return advance


class Auv:
    """One vehicle: integrates eta_dot = J(eta) nu, M nu_dot + C nu + D nu + g = tau + w + tau_payload."""

    def __init__(
        self,
        vehicle: Vehicle,
        physics: ScenarioPhysics | None = None,
        sensors: Sensors | None = None,
        eta0=(0.0,) * 6,
        nu0=(0.0,) * 6,
        h: float = 0.01,
    ):
        self.vehicle = vehicle.validate()
        self.physics = (physics or ScenarioPhysics()).validate()
        self.sensors = (sensors or Sensors(enabled=False)).validate()
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"parameter h = {h!r} (internal RK4 step) must be > 0")
        self.h = h
        self._substeps = (None, 0, 0.0)  # (dt, n, dt / n) of the last step
        self.x = [float(a) for a in (*eta0, *nu0)]
        _check_finite(dict(zip([f"eta0.{n}" for n in ETA] + [f"nu0.{n}" for n in NU], self.x)))
        if not abs(self.x[4]) < THETA_MAX:  # an initial pitch at the singularity
            raise SingularAttitudeError(self.x[4])
        self.B_total = vehicle.B + self.physics.floater_B + self.physics.trim_B
        self.limits = self.physics.tau_max
        self.rope_tension_wet = self.physics.payload.wet_weight(vehicle.g)
        self.thruster_state = ThrusterState(self.physics.thrusters) if self.physics.thrusters else None
        self._applied = array("d", [0.0] * 6)  # the thrusters' mean force over a step
        self._compile()
        self.measurement = Measurement(self.sensors)
        self.current = CurrentState(self.physics.current) if self.physics.current.active else None
        self.tether = self.physics.tether if self.physics.tether.acts else None  # decided once, not every step
        self.tau_applied = [0.0] * 6
        self.measured = DelayLine(self.physics.measurement_latency)
        self.commanded = DelayLine(self.physics.command_latency, initial=[0.0] * 6)  # the plant starts at rest

    def _model(self) -> tuple:
        return (self.vehicle, self.B_total, [1.0 + x for x in self.physics.extra_damping], self.physics.payload,
                self.rope_tension_wet)

    def _compile(self) -> None:
        """The advance: the compiled kernel where it loads (``kernel_notice`` says why not, or is empty), else
        the interpreted one; the interpreter's text is compiled only when it runs (it costs a fresh FMU more
        than loading the kernel)."""
        library, self.kernel_notice = load(Path(__file__).parent, "plant")
        variant = {"current": self.physics.current.active, "thrusters": self.thruster_state is not None}
        if library is not None:
            self.advance = native_advance(library, *self._model(), **variant)
        else:
            self._derivatives, self.advance = compile_model(*self._model(), **variant)

    @property
    def derivatives(self):
        """x_dot = derivatives(x, force), interpreted (compile_model)."""
        if "_derivatives" not in self.__dict__:
            self._derivatives, _ = compile_model(*self._model(), current=self.physics.current.active)
        return self._derivatives

    # pickling (FMU state): the compiled model is rebuilt from the parameters, not stored
    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("_derivatives", "advance")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._compile()

    def payload_depth(self, eta) -> float:
        """Depth the payload would have at the end of the taut rope."""
        rx, ry, rz = self.physics.payload.r
        down = down_row(eta[3], eta[4])
        return eta[2] + down[0] * rx + down[1] * ry + down[2] * rz + self.physics.payload.L

    def rope_tension(self, payload_depth: float) -> float:
        """Tension (N): the payload's wet weight while it hangs, zero once it rests on the floor."""
        return self.rope_tension_wet if payload_depth < self.physics.payload.floor_z else 0.0

    def step(self, dt: float, tau, w=(0.0,) * 6, t: float = 0.0) -> None:
        """Advance by ``dt`` from time ``t`` with tau and w held, in equal RK4 sub-steps no longer than h."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"communication step {dt!r} must be > 0")
        if not math.isfinite(sum(tau) + sum(w)):  # a NaN or an infinity carries into the sum (an overflow too)
            for names, values in ((_TAU, tau), (_W, w)):
                _check_finite(dict(zip(names, values)))
        # min(max(c, -m), m) without the calls (c is finite, m > 0)
        commanded = [-m if c < -m else m if c > m else float(c) for c, m in zip(self.commanded.push(tau), self.limits)]
        w = [float(d) for d in w]
        if self.tether is not None:
            w = [d + f for d, f in zip(w, self.tether.force(self.x))]
        if dt != self._substeps[0]:  # the sub-steps of a step of dt: a host's steps are mostly of one length
            ratio = dt / self.h
            if not ratio <= MAX_SUBSTEPS:
                raise ValueError(f"a step of {dt!r} s would need {ratio:.3g} RK4 sub-steps of h = {self.h!r} s; "
                                 f"at most {MAX_SUBSTEPS} are taken per step (raise h or shorten the step)")
            n = max(1, math.ceil(ratio - 1e-9))
            self._substeps = dt, n, dt / n
        _, n, h = self._substeps
        x, flow = self.x, []
        if self.current is not None:  # held over the step; integrated in the velocity relative to the water
            flow = list(self.current.velocity())
            x = _relative(x, flow, -1.0)
        if self.thruster_state is None:
            self.tau_applied = commanded
            x = self.advance(x, [c + d for c, d in zip(commanded, w)] + flow, n, h)
        else:  # each sub-step gets the thrusters' mean force over it
            thrusters = self.thruster_state
            thrusters.prepare(h)
            x = self.advance(x, w + flow, n, h, commanded, thrusters.params, thrusters.state, t, self._applied)
            self.tau_applied = self._applied.tolist()
            thrusters.settle()
        if self.current is not None:
            x = _relative(x, flow, 1.0)
            self.current.advance(dt)
        if not math.isfinite(sum(x)) and not all(math.isfinite(a) for a in x):
            raise FloatingPointError("the state became non-finite; the step diverged")
        if not abs(x[4]) < THETA_MAX:  # Assumption 1: report the singularity instead of integrating past it
            raise SingularAttitudeError(x[4])
        self.x = x

    def measure(self, dt: float | None = None, t: float = 0.0) -> list[float]:
        """Measured [eta, nu] of the present state at time ``t`` (plant/sensors.py), as late as the
        measurement latency makes it; ``dt`` since the last measurement."""
        return self.measured.push(self.measurement(self.x, dt, t))


def _relative(x, flow, sign: float) -> list[float]:
    """x with sign * nu_c added to its linear velocity, nu_c = R(eta)^T v_c the current in the body frame."""
    R = rotation_rows(x[3], x[4], x[5])
    vcx, vcy = flow
    body = [sign * (R[0][j] * vcx + R[1][j] * vcy) for j in range(3)]
    return x[:6] + [x[6] + body[0], x[7] + body[1], x[8] + body[2]] + x[9:]


def _check_all(checks) -> None:
    for name, value, ok, rule in checks:
        if not ok:  # NaN fails every comparison, so it lands here too
            raise ValueError(f"parameter {name} = {value!r} must be {rule}")


def _check_finite(values: dict) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise ValueError(f"{name} = {float(value)!r} is not a finite number")
