"""AuvPlant.fmu: the 6-DOF vehicle of ``plant/`` behind the public interface of SPEC.md."""

from __future__ import annotations

from fmus.table import TableSlave, Variable, vector
from plant.auv import DOF_FORCES, ETA, NU, Auv, Payload, ScenarioPhysics
from plant.current import Current
from plant.parameters import THRUSTER_AXES, VEHICLE_PARAMETERS, Vehicle, parameter_set
from plant.sensors import CHANNELS, SensorFault, Sensors
from plant.tether import Tether
from plant.thrusters import MAX_THRUSTERS, Thrusters

DEFAULTS = parameter_set("leonard")
FORCE_UNITS = ["N"] * 3 + ["N.m"] * 3
ETA_UNITS = ["m"] * 3 + ["rad"] * 3
NU_UNITS = ["m/s"] * 3 + ["rad/s"] * 3

# what a step reads and writes are tuples: the table finds a tuple's span once, a list it turns into one each time
TAU = tuple(f"tau.{d}" for d in DOF_FORCES)
W = tuple(f"w.{d}" for d in DOF_FORCES)
OUT_ETA = [f"eta.{n}" for n in ETA]
OUT_NU = [f"nu.{n}" for n in NU]
OUT_Y = tuple(f"y.{n}" for n in ETA + NU)
OUT_TAU = tuple(f"tau_applied.{d}" for d in DOF_FORCES)
OUT_STATE = tuple(OUT_ETA + OUT_NU)  # one span of the table: eta then nu
ETA0 = [f"eta0.{n}" for n in ETA]
NU0 = [f"nu0.{n}" for n in NU]
SIGMA = [f"sigma.{n}" for n in ETA + NU]
RESOLUTION = [f"resolution.{n}" for n in ETA + NU]
BIAS = [f"bias.{n}" for n in ETA + NU]
THRUSTER = ("thruster.forward", "thruster.reverse", "thruster.deadband", "thruster.tau")
CURVE = [f"thruster.curve.c{k}" for k in (1, 3, 5, 7, 9)]
LAG = ("thruster.lag.zero", "thruster.lag.wn", "thruster.lag.zeta")
LAYOUT = [[f"thruster{i}.{a}" for a in THRUSTER_AXES] for i in range(1, MAX_THRUSTERS + 1)]
LAYOUT_UNITS = ["m"] * 3 + [None] * 3
THRUST = [f"thruster{i}.thrust" for i in range(1, MAX_THRUSTERS + 1)]
OUT_THRUST = {n: tuple(THRUST[:n]) for n in range(1, MAX_THRUSTERS + 1)}  # the first n, made once (a step's cost)
OUT_VALID = tuple(f"y_valid.{c}" for c in CHANNELS)
FAULT_FIELDS = ("mode", "t", "duration", "bias", "drift")
FAULTS = [[f"fault.{c}.{f}" for f in FAULT_FIELDS] for c in CHANNELS]
CHANNEL_UNITS = ETA_UNITS + NU_UNITS
RATE_OF = {"m": "m/s", "rad": "rad/s", "m/s": "m/s2", "rad/s": "rad/s2"}
EFFICIENCY = [f"thruster{i}.efficiency" for i in range(1, MAX_THRUSTERS + 1)]
T_FAULT = [f"thruster{i}.t_fault" for i in range(1, MAX_THRUSTERS + 1)]
STUCK = [f"thruster{i}.stuck" for i in range(1, MAX_THRUSTERS + 1)]
STUCK_AT = [f"thruster{i}.stuck_at" for i in range(1, MAX_THRUSTERS + 1)]
TAU_MAX = [f"tau_max.{d}" for d in DOF_FORCES]
EXTRA_DAMPING = [f"extra_damping.{d}" for d in DOF_FORCES]
PAYLOAD_R = ["payload.x", "payload.y", "payload.z"]
TETHER_R = ["tether.x", "tether.y", "tether.z"]


VARIABLES = tuple(
    vector(TAU, "input", FORCE_UNITS, "commanded body-frame generalised force")
    + vector(W, "input", FORCE_UNITS, "external body-frame disturbance")
    + vector(OUT_ETA, "output", ETA_UNITS, "true NED pose (psi never wrapped)")
    + vector(OUT_NU, "output", NU_UNITS, "true body velocity")
    + vector(OUT_Y, "output", ETA_UNITS + NU_UNITS, "measured (noisy)")
    + vector(OUT_TAU, "output", FORCE_UNITS, "saturated force actually applied")
    + [Variable(n, "output", 0.0, "N", f"thrust of thruster {i} along its direction (thrusters = 1; else 0)")
       for i, n in enumerate(THRUST, 1)]
    + [Variable(n, "output", 1.0, "1", f"1 = y.{c} is a fresh measurement, 0 = a dropout (y.{c} holds its "
                "last value)") for n, c in zip(OUT_VALID, CHANNELS)]
    + [
        v
        for c, (mode, t0, duration, bias, drift), unit in zip(CHANNELS, FAULTS, CHANNEL_UNITS)
        for v in (
            Variable(mode, "parameter", 0, None, f"sensor fault of y.{c}: 0 none, 1 freeze (y.{c} holds its last "
                     f"value, y_valid.{c} stays 1), 2 dropout (holds it, y_valid.{c} = 0), for fault.{c}.duration"),
            Variable(t0, "parameter", 0.0, "s", f"time the fault of y.{c} starts"),
            Variable(duration, "parameter", 0.0, "s", f"how long a freeze or dropout of y.{c} lasts", min=0.0),
            Variable(bias, "parameter", 0.0, unit, f"bias step added to y.{c} from fault.{c}.t"),
            Variable(drift, "parameter", 0.0, RATE_OF[unit], f"drift rate added to y.{c} from fault.{c}.t"),
        )
    ]
    + [
        Variable("thrusters.rank", "output", 6.0, "1", "rank of the thrusters' allocation with their faults: "
                 "below 6 a DOF is lost (logged as a warning when it happens)"),
        Variable("thrusters.saturated", "output", 0.0, "1", "number of thrusters the last command asked beyond "
                 "their limit"),
    ]
    + [Variable(n, "parameter", 1.0, None, f"thruster {i}'s share of its thrust from thruster{i}.t_fault on "
                "(1 = healthy, 0.5 = half, 0 = dead)", min=0.0, max=1.0) for i, n in enumerate(EFFICIENCY, 1)]
    + [Variable(n, "parameter", 0.0, "s", f"time from which thruster{i}.efficiency (or .stuck) applies")
       for i, n in enumerate(T_FAULT, 1)]
    + [Variable(n, "parameter", False, None, f"thruster {i} stuck from thruster{i}.t_fault on: it gives "
                f"thruster{i}.stuck_at whatever it is told") for i, n in enumerate(STUCK, 1)]
    + [Variable(n, "parameter", 0.0, "N", f"the thrust thruster {i} is stuck at (with thruster{i}.stuck)")
       for i, n in enumerate(STUCK_AT, 1)]
    + [
        Variable("current.vx", "output", 0.0, "m/s", "ocean current now, earth frame x (north)"),
        Variable("current.vy", "output", 0.0, "m/s", "ocean current now, earth frame y (east)"),
        Variable("current.speed", "parameter", 0.0, "m/s", "ocean current speed (its mean if current.model = 1)"),
        Variable("current.direction", "parameter", 0.0, "rad", "ocean current direction, earth frame: 0 = flowing "
                 "along +x, pi/2 = along +y (its mean if current.model = 1)"),
        Variable("current.model", "parameter", 0, None, "0 = constant current, 1 = first-order Gauss-Markov "
                 "speed and direction (stationary std current.sigma, current.direction.sigma)"),
        Variable("current.mu", "parameter", 0.1, "1/s", "Gauss-Markov rate of the speed", min=0.0),
        Variable("current.sigma", "parameter", 0.0, "m/s", "Gauss-Markov stationary std of the speed", min=0.0),
        Variable("current.direction.mu", "parameter", 0.1, "1/s", "Gauss-Markov rate of the direction", min=0.0),
        Variable("current.direction.sigma", "parameter", 0.0, "rad", "Gauss-Markov stationary std of the "
                 "direction", min=0.0),
        Variable("current.seed", "parameter", 0, None, "Gauss-Markov current seed"),
    ]
    + [
        Variable("rope.T", "output", 0.0, "N", "rope tension of the payload (0 while it rests on the floor)"),
        Variable("payload.depth", "output", 0.0, "m", "depth of the payload at the end of the taut rope"),
    ]
    + [
        Variable(n, "parameter", DEFAULTS[n], u, d, min=0.0 if n in ("m", "Ix", "Iy", "Iz", "g") else None)
        for n, (u, d) in VEHICLE_PARAMETERS.items()
    ]
    + vector(ETA0, "parameter", ETA_UNITS, "initial NED pose")
    + vector(NU0, "parameter", NU_UNITS, "initial body velocity")
    + vector(TAU_MAX, "parameter", FORCE_UNITS, "actuator limit |tau| <=", [DEFAULTS[n] for n in TAU_MAX])
    + vector(SIGMA, "parameter", ETA_UNITS + NU_UNITS, "sensor noise std", [DEFAULTS[n] for n in SIGMA])
    + vector(RESOLUTION, "parameter", ETA_UNITS + NU_UNITS, "sensor chain: output step (0: none)",
             [DEFAULTS[n] for n in RESOLUTION])
    + vector(BIAS, "parameter", ETA_UNITS + NU_UNITS, "sensor chain: constant bias", [DEFAULTS[n] for n in BIAS])
    + [
        Variable("noise", "parameter", True, None, "add sensor noise to y.* (false: y.* = true state)"),
        Variable("seed", "parameter", 0, None, "sensor noise seed"),
        Variable("h", "parameter", 0.01, "s", "internal RK4 step (equal sub-steps no longer than h)", min=0.0),
        Variable("sensors", "parameter", 0, None, "0 = ideal (white noise sigma.* on every channel), 1 = Leonard's "
                 "chain: no x, y, u, v (no DVL), quantised depth, heave from its filtered difference, "
                 "attitude and rates with noise, bias and quantisation"),
        Variable("heave.tau", "parameter", DEFAULTS["heave.tau"], "s", "sensor chain: heave filter time constant"),
        Variable("thrusters", "parameter", 0, None, "0 = the command applied as given within tau_max.*, 1 = "
                 "the vehicle's thrusters (thruster.*; Leonard's six BTD150 by default): allocation, dead band, "
                 "quantisation, thrust curve, limits, lag"),
        Variable("thruster.forward", "parameter", DEFAULTS["thruster.forward"], "N", "thruster forward limit"),
        Variable("thruster.reverse", "parameter", DEFAULTS["thruster.reverse"], "N", "thruster reverse limit"),
        Variable("thruster.deadband", "parameter", DEFAULTS["thruster.deadband"], "N", "thruster dead band"),
        Variable("thruster.tau", "parameter", DEFAULTS["thruster.tau"], "s", "thruster time constant"),
        Variable("thruster.levels", "parameter", int(DEFAULTS["thruster.levels"]), None,
                 "driver command levels per direction"),
        Variable("thruster.count", "parameter", int(DEFAULTS["thruster.count"]), None,
                 f"number of thrusters (1 to {MAX_THRUSTERS}; thruster1 .. thruster<count> are used)"),
    ]
    + vector(CURVE, "parameter", [None] * 5, "thrust curve: coefficient of u^k in the thrust against the normalised "
             "command u (scaled to the limits)", [DEFAULTS[n] for n in CURVE])
    + [
        Variable("thruster.lag.zero", "parameter", DEFAULTS["thruster.lag.zero"], "s",
                 "thruster lag: time constant T of a zero (T s + 1) (0: none; needs thruster.lag.wn)"),
        Variable("thruster.lag.wn", "parameter", DEFAULTS["thruster.lag.wn"], "rad/s",
                 "thruster lag: natural frequency of a second-order pair after thruster.tau (0: none)"),
        Variable("thruster.lag.zeta", "parameter", DEFAULTS["thruster.lag.zeta"], None,
                 "thruster lag: damping ratio of the second-order pair"),
    ]
    + [
        v
        for i, names in enumerate(LAYOUT, 1)
        for v in vector(names, "parameter", LAYOUT_UNITS, f"thruster {i}: position (m, body frame) and unit "
                        "direction of its thrust", [DEFAULTS.get(n, 0.0) for n in names])
    ]
    + [
        Variable("floater.B", "parameter", 0.0, "N", "extra net buoyancy of a floater, at the CB"),
    ]
    + vector(EXTRA_DAMPING, "parameter", [None] * 6, "relative damping increase (0.9 = +90 %)")
    + [
        Variable("payload.m", "parameter", 0.0, "kg", "payload mass on the rope (0: no payload)", min=0.0),
        Variable("payload.rho", "parameter", 7850.0, "kg/m3", "payload density (for its weight in water)"),
        Variable("rope.L", "parameter", 0.6, "m", "rope length", min=0.0),
        Variable("floor.z", "parameter", 2.0, "m", "floor depth (the payload rests there)"),
        Variable("rho_water", "parameter", 1000.0, "kg/m3", "water density"),
    ]
    + vector(PAYLOAD_R, "parameter", ["m"] * 3, "rope attachment point, body frame")
    # what a real pool adds (plant/auv.py, plant/latency.py, plant/tether.py)
    + [
        Variable("trim.B", "parameter", 0.0, "N", "net-buoyancy error of the trim against B, at the CB "
                 "(+ = more buoyant)"),
        Variable("latency.measurement", "parameter", 0, None, "samples by which y.* come late (0: none)"),
        Variable("latency.command", "parameter", 0, None, "samples by which tau.* is applied late (0: none)"),
        Variable("tether.w", "parameter", 0.0, "N/m", "tether weight in water per metre, hanging from the surface "
                 "to its attachment (+ sinks)"),
        Variable("tether.d", "parameter", 0.0, "m", "tether diameter, for its cross-flow drag (0: none)", min=0.0),
        Variable("tether.Cd", "parameter", 1.2, None, "tether cross-flow drag coefficient", min=0.0),
        Variable("tether.pull", "parameter", 0.0, "N", "horizontal pull of a tether whose top is off to the side "
                 "(the pool's edge), at its attachment", min=0.0),
        Variable("tether.bearing", "parameter", 0.0, "rad", "direction of that pull, earth frame (0 = +x)"),
    ]
    + vector(TETHER_R, "parameter", ["m"] * 3, "tether attachment point, body frame")
)


DOCUMENTATION = """
<p>The vehicle of <!--paper-->: Fossen's six-DOF model of Appendix A, with Leonard's parameters by default
(every coefficient is a parameter, under its SNAME name with the paper's signs: hydrodynamic derivatives
negative). Each <code>doStep</code> holds its inputs over the step and integrates with RK4 in equal sub-steps
no longer than <code>h</code>.</p>
<h2>Equations (1)-(2)</h2>
<pre>
M nu_dot + C(nu) nu + D(nu) nu + g(eta) = tau + w + tau_payload                  (1)
eta_dot = J(eta) nu                                                              (2)
M = M_RB + M_A,   M_A = -diag(Xudot, Yvdot, Zwdot, Kpdot, Mqdot, Nrdot)          (41)-(42)
C = C_RB(nu) + C_A(nu)                                                           (43)-(47)
D(nu) = -diag(Xu, Yv, Zw, Kp, Mq, Nr) - diag(Xuu |u|, Yvv |v|, Zww |w|, Kpp |p|, Mqq |q|, Nrr |r|)
g(eta) = [ (W-B) sin(theta), -(W-B) cos(theta) sin(phi), -(W-B) cos(theta) cos(phi),
           -(yG W - yB B) cos(theta) cos(phi) + (zG W - zB B) cos(theta) sin(phi),
           (zG W - zB B) sin(theta) + (xG W - xB B) cos(theta) cos(phi),
           -(xG W - xB B) cos(theta) sin(phi) - (yG W - yB B) sin(theta) ]       (Fossen 2011, eq. 4.6)
</pre>
<p>W = m g; B is the buoyancy force; (xG, yG, zG) and (xB, yB, zB) are the centres of gravity and buoyancy
in body axes (z down), so zB &lt; zG means the centre of buoyancy is above the CG. eta = [x y z phi theta psi]
is the NED pose (z down; psi is never wrapped), nu = [u v w p q r] the body velocity. The paper's typos in
(48), (49) and (52) are not copied. A pitch reaching 90 degrees (the Euler singularity) fails the step.</p>
<h2>Scenario physics</h2>
<ul>
<li><code>floater.B</code>: extra buoyancy at the centre of buoyancy (N).</li>
<li><code>extra_damping.*</code>: each DOF's damping multiplied by 1 + extra (0.9 = +90 %).</li>
<li>A payload of <code>payload.m</code> on a rope of <code>rope.L</code> tied at (payload.x, payload.y,
payload.z): its weight in water pulls straight down while it hangs above <code>floor.z</code>, and not while it
rests on the floor (<code>rope.T</code>, <code>payload.depth</code>).</li>
<li>What a pool adds: <code>trim.B</code>, a net-buoyancy error of the trim against <code>B</code> (N, at the
centre of buoyancy, + = more buoyant); <code>latency.measurement</code> and <code>latency.command</code>, whole
communication steps by which <code>y.*</code> reach the outputs and <code>tau.*</code> acts (a value comes out
k steps after it went in; before that the first measurement, and no force); a tether hanging from the surface
to (tether.x, tether.y, tether.z): its hanging length L is that point's depth, its weight in water
<code>tether.w</code> L pulls down (N/m, + sinks), and its drag 0.5 rho <code>tether.Cd</code>
<code>tether.d</code> L |v| v / 3 opposes the point's horizontal velocity v (the speed grows linearly from
the still top); a top off to the side adds <code>tether.pull</code> N horizontally towards
<code>tether.bearing</code> (earth frame, 0 = +x), so a pull off the yaw axis turns the vehicle; all held over
each step as the <code>w.*</code> inputs are.</li>
<li>An ocean current of <code>current.speed</code> along <code>current.direction</code> (earth frame, 0 =
towards +x), constant or a seeded first-order Gauss-Markov process (<code>current.model = 1</code>): the
hydrodynamic terms (damping, added-mass Coriolis) take the velocity relative to the water, eta_dot = J nu_r +
v_c (Fossen 2011, ch. 10); <code>current.vx</code>, <code>current.vy</code> give it.</li>
<li>Sensor faults per measured channel c: <code>fault.c.mode</code> 1 freeze or 2 dropout (the last value
before it held; a dropout sets <code>y_valid.c</code> to 0) for <code>fault.c.duration</code> from
<code>fault.c.t</code>, and a bias step <code>fault.c.bias</code> and drift <code>fault.c.drift</code> from then
on.</li>
</ul>
<h2>Sensors and actuators</h2>
<p><code>y.*</code> is the measured pose and velocity: the true state plus white Gaussian noise of standard
deviation <code>sigma.*</code> when <code>noise</code> is true (seeded by <code>seed</code>), or with
<code>sensors = 1</code> Leonard's sensor chain (no x, y, u, v; quantised depth, heave velocity from its
filtered difference, attitude and rates with noise, bias and quantisation). The command <code>tau.*</code> is
limited to <code>tau_max.*</code>, or with <code>thrusters = 1</code> allocated to the vehicle's thrusters
(Leonard's six by default) with their dead band, quantisation, limits and lag; <code>tau_applied.*</code> is
what acts. A thruster may be given a fault from <code>thruster&lt;i&gt;.t_fault</code> on: an
<code>efficiency</code> (0 = dead), or <code>stuck</code> at <code>stuck_at</code> N whatever it is told.</p>
<h2>Connecting it</h2>
<!--wiring-->
"""


class AuvPlant(TableSlave):
    """Fossen 6-DOF underwater vehicle (Leonard by default), RK4 inside each communication step."""

    VARIABLES = VARIABLES
    STATE = ("auv",)
    DESCRIPTION = "6-DOF underwater vehicle: Fossen rigid body + hydrodynamics, sensors, scenario physics"
    DOCUMENTATION = DOCUMENTATION

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.auv: Auv | None = None
        self._spans = [slice(*self.v.span(names)) for names in (OUT_STATE, OUT_Y, OUT_TAU)]  # a step's writes

    def initialize(self):
        v = self.v
        vehicle = Vehicle(**{n: float(v[n]) for n in VEHICLE_PARAMETERS})
        physics = ScenarioPhysics(
            floater_B=v["floater.B"],
            trim_B=v["trim.B"],
            extra_damping=tuple(self.get(EXTRA_DAMPING)),
            payload=Payload(
                m=v["payload.m"], rho=v["payload.rho"], r=tuple(self.get(PAYLOAD_R)),
                L=v["rope.L"], floor_z=v["floor.z"], rho_water=v["rho_water"],
            ),
            tether=Tether(w=v["tether.w"], d=v["tether.d"], Cd=v["tether.Cd"], r=tuple(self.get(TETHER_R)),
                          rho_water=v["rho_water"], pull=v["tether.pull"], bearing=v["tether.bearing"]),
            tau_max=tuple(self.get(TAU_MAX)),
            thrusters=self._thrusters(),
            measurement_latency=int(v["latency.measurement"]),
            command_latency=int(v["latency.command"]),
            current=Current(speed=v["current.speed"], direction=v["current.direction"], model=v["current.model"],
                            mu=v["current.mu"], sigma=v["current.sigma"], direction_mu=v["current.direction.mu"],
                            direction_sigma=v["current.direction.sigma"], seed=int(v["current.seed"])),
        )
        chain = _choice(v, "sensors")
        noise = bool(v["noise"])
        sensors = Sensors(sigma=tuple(self.get(SIGMA)) if noise else (0.0,) * 12, enabled=noise or chain,
                          seed=int(v["seed"]),
                          chain=chain, resolution=tuple(self.get(RESOLUTION)), bias=tuple(self.get(BIAS)),
                          heave_tau=float(v["heave.tau"]),
                          faults=tuple(SensorFault(int(v[m]), *map(float, self.get(rest)))
                                       for m, *rest in FAULTS))
        self.auv = Auv(vehicle, physics, sensors, self.get(ETA0), self.get(NU0), h=float(v["h"]))
        self.report_kernel(self.auv.kernel_notice)
        self._publish(None, self.start_time)

    def _thrusters(self) -> Thrusters | None:
        if not _choice(self.v, "thrusters"):
            return None
        forward, reverse, deadband, tau = self.get(THRUSTER)
        count = self.v["thruster.count"]
        if count not in range(1, MAX_THRUSTERS + 1):
            raise ValueError(f"parameter thruster.count = {count!r} must be 1 to {MAX_THRUSTERS}")
        layout = [self.get(names) for names in LAYOUT[:count]]
        zero, wn, zeta = self.get(LAG)
        return Thrusters(tuple(tuple(r[:3]) for r in layout), tuple(tuple(r[3:]) for r in layout),
                         forward=forward, reverse=reverse, deadband=deadband, tau=tau,
                         levels=int(self.v["thruster.levels"]), curve=tuple(self.get(CURVE)),
                         lag_zero=zero, lag_wn=wn, lag_zeta=zeta, efficiency=tuple(self.get(EFFICIENCY[:count])),
                         t_fault=tuple(self.get(T_FAULT[:count])),
                         stuck=tuple(f if on else None
                                     for on, f in zip(self.get(STUCK[:count]), self.get(STUCK_AT[:count]))))

    def step(self, t, h):
        thrusters = self.auv.thruster_state
        rank = thrusters.rank if thrusters else 6
        self.auv.step(h, self.get(TAU), self.get(W), t)
        if thrusters and thrusters.rank < rank:
            lost = [i for i, g in enumerate(thrusters.gain, 1) if g == 0.0]
            self.report(f"at t = {t:.6g} s the thrusters' faults leave an allocation of rank {thrusters.rank}: "
                        f"{6 - thrusters.rank} DOF can no longer be actuated (dead or stuck: thruster "
                        f"{', '.join(map(str, lost)) or 'none'})", "warning")
        self._publish(h, t + h)

    def _publish(self, dt, t):
        auv, table = self.auv, self.v.array
        state, y, tau = self._spans
        table[state] = auv.x
        table[y] = auv.measure(dt, t)
        if auv.measurement.faults:
            self.put(OUT_VALID, auv.measurement.valid)
        table[tau] = auv.tau_applied
        if auv.thruster_state is not None:
            thrust = auv.thruster_state.thrust
            self.put(OUT_THRUST[len(thrust)], thrust)
            self.v["thrusters.rank"] = auv.thruster_state.rank
            self.v["thrusters.saturated"] = auv.thruster_state.saturated
        if auv.current is not None:
            self.put(("current.vx", "current.vy"), auv.current.velocity())
        depth = auv.payload_depth(auv.x[:6])
        self.v["payload.depth"] = depth
        self.v["rope.T"] = auv.rope_tension(depth)


def _choice(values: dict, name: str) -> bool:
    """An Integer option that is 0 or 1."""
    if values[name] not in (0, 1):
        raise ValueError(f"parameter {name} = {values[name]!r} must be 0 or 1")
    return values[name] == 1
