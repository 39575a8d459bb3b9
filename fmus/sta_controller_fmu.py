"""StaController.fmu: the STA observer and the five control laws of ``controller/``."""

from __future__ import annotations

from controller.laws import D_HAT, ERROR, INPUT_NAMES, K_HAT_OUT, LAWS, SIGMA_HAT, TAU, TAU_ETA, Controller, Gains
from controller.nominal import NominalModel
from controller.observer import DEFAULT_L, SCHEMES, StaObserver, resolve_gains
from fmus.table import TableSlave, Variable, vector

DOFS = ("x", "y", "z", "phi", "theta", "psi")
FORCES = ("X", "Y", "Z", "K", "M", "N")
POSE_UNITS = ["m"] * 3 + ["rad"] * 3
RATE_UNITS = ["m/s"] * 3 + ["rad/s"] * 3
ACC_UNITS = ["m/s2"] * 3 + ["rad/s2"] * 3
FORCE_UNITS = ["N"] * 3 + ["N.m"] * 3
NONE = [None] * 6
# Hosts keep time in floating point. A step within STEP_TOLERANCE of Ts (relative) is one sample of Ts;
# steps adding up to less than ROUND_OFF Ts since the last sample are what the host's clock is off by
# (1.8e-12 s remain after adding 0.05 s 1,400 times towards 70 s) and do nothing.
STEP_TOLERANCE = 1e-9
ROUND_OFF = 1e-6
# the gains' units (the laws act in the earth frame, per DOF x y z phi theta psi)
KP_UNITS = ["N/m"] * 3 + ["N.m/rad"] * 3
KD_UNITS = ["N.s/m"] * 3 + ["N.m.s/rad"] * 3
KI_UNITS = ["N/m.s"] * 3 + ["N.m/rad.s"] * 3
RATE = ["1/s"] * 6


def names(prefix, parts=DOFS):
    return [f"{prefix}.{p}" for p in parts]


DEFAULT_GAINS = Gains()
DEFAULT_NOMINAL = NominalModel()
DEFAULT_OBSERVER = Controller().observer
INPUTS = {key: names(key) for key in ("eta", "nu", "eta_d", "eta_d_dot", "eta_d_ddot")}
INPUTS["nu"] = names("nu", ("u", "v", "w", "p", "q", "r"))
OUTPUTS = {"tau": names("tau", FORCES), "tau_eta": names("tau_eta"), "d_hat": names("d_hat"), "e": names("e"),
           "sigma_hat": names("sigma_hat")}
# a sample's inputs and outputs in the order of the controller's arrays (controller.laws offsets), which is
# the table's: one span of it each way
INPUT_ROW = tuple(n for key in INPUT_NAMES for n in INPUTS[key])
OUTPUT_ROW = tuple(n for _, names_ in sorted([(TAU, OUTPUTS["tau"]), (TAU_ETA, OUTPUTS["tau_eta"]),
                                               (D_HAT, OUTPUTS["d_hat"]), (ERROR, OUTPUTS["e"]),
                                               (SIGMA_HAT, OUTPUTS["sigma_hat"]), (K_HAT_OUT, ["K_hat"])])
                   for n in names_)

VARIABLES = tuple(
    vector(INPUTS["eta"], "input", POSE_UNITS, "measured NED pose")
    + vector(INPUTS["nu"], "input", RATE_UNITS, "measured body velocity")
    + vector(INPUTS["eta_d"], "input", POSE_UNITS, "reference pose")
    + vector(INPUTS["eta_d_dot"], "input", RATE_UNITS, "reference velocity")
    + vector(INPUTS["eta_d_ddot"], "input", ACC_UNITS, "reference acceleration")
    + vector(OUTPUTS["tau"], "output", FORCE_UNITS, "body-frame generalised force command (saturated)")
    + vector(OUTPUTS["tau_eta"], "output", FORCE_UNITS, "earth-frame control law output tau_eta")
    + vector(OUTPUTS["d_hat"], "output", ACC_UNITS, "estimated lumped disturbance (earth frame)")
    + vector(OUTPUTS["e"], "output", POSE_UNITS, "tracking error eta - eta_d (angles wrapped)")
    + vector(OUTPUTS["sigma_hat"], "output", RATE_UNITS, "observer state sigma_hat")
    + [Variable("K_hat", "output", 0.0, None, "adaptive gain K_hat of RPD (30) / RBS (40): one scalar on every "
                "controlled DOF, so no single unit: N on translations and N.m on rotations for RPD, m/s2 and "
                "rad/s2 for RBS")]
    + [
        Variable("law", "parameter", 2, None, "0=PD, 1=PID, 2=RPD, 3=BS, 4=RBS"),
        Variable("Ts", "parameter", 0.05, "s", f"sample time; must equal the communication step (to "
                 f"{STEP_TOLERANCE:g} relative; steps adding up to less than {ROUND_OFF:g} Ts do nothing)", min=0.0),
    ]
    + [Variable(f"controlled.{d}", "parameter", d in ("z", "psi"), None, f"control DOF {d}") for d in DOFS]
    + vector(names("Kp"), "parameter", KP_UNITS, "PD/PID proportional gain (earth frame, force per error)",
             DEFAULT_GAINS.Kp, tunable=True)
    + vector(names("Kd"), "parameter", KD_UNITS, "PD/PID derivative gain (earth frame, force per error rate)",
             DEFAULT_GAINS.Kd, tunable=True)
    + vector(names("Ki"), "parameter", KI_UNITS, "PID integral gain (earth frame)", DEFAULT_GAINS.Ki, tunable=True)
    + vector(names("Lambda"), "parameter", RATE, "BS gain Lambda (e2 = e1_dot + Lambda e1; scaled by the nominal "
             "mass)", DEFAULT_GAINS.Lambda, tunable=True)
    + vector(names("Upsilon"), "parameter", RATE, "BS gain Upsilon (scaled by the nominal mass)",
             DEFAULT_GAINS.Upsilon, tunable=True)
    + [
        Variable("beta", "parameter", DEFAULT_GAINS.beta, None, "RPD adaptive rate: K_hat_dot = beta ||e_dot|| "
                 "(N per m/s per s on translations; K_hat has no single unit)", tunable=True),
        Variable("beta_BS", "parameter", DEFAULT_GAINS.beta_BS, None, "RBS adaptive rate: K_hat_dot = beta_BS "
                 "||e2|| (1/s2 on translations; K_hat has no single unit)", tunable=True),
        Variable("K_hat0", "parameter", DEFAULT_GAINS.K_hat0, None, "initial adaptive gain (unit of K_hat)"),
    ]
    + vector(names("L"), "parameter", ["m/s3"] * 3 + ["rad/s3"] * 3,
             "declared bound on the disturbance's rate |d'|, from which K1 and K2 default", DEFAULT_L)
    + vector(names("K1"), "parameter", NONE, "STA observer gain K1, in m^(1/2)/s^(3/2) (rad^(1/2)/s^(3/2) on "
             "rotations; FMI has no fractional unit) (0: sqrt(12 L), Levant 1998)", [0.0] * 6)
    + vector(names("K2"), "parameter", ["m/s3"] * 3 + ["rad/s3"] * 3, "STA observer gain K2 (0: 4 L, Levant 1998)",
             [0.0] * 6)
    + vector(names("Gamma"), "parameter", ["1/s"] * 6, "observer sigma = z2 + Gamma z1", DEFAULT_OBSERVER.Gamma)
    + [
        Variable("observer.scheme", "parameter", 0, None, "STA discretisation: 0=implicit, 1=explicit"),
        Variable("observer.substeps", "parameter", 1, None, "explicit scheme: Euler sub-steps per sample"),
        Variable("delay", "parameter", 1, None, "samples between a command and its acting, as the host couples: "
                 "1 = Jacobi (libcosim, ecos, most masters), 0 = Gauss-Seidel with the controller first"),
        Variable("actuator.tau", "parameter", 0.0, "s", "time constant of the actuators' first-order lag, which "
                 "the observer's drift model then includes (0: no lag)", min=0.0),
        Variable("nominal.m", "parameter", DEFAULT_NOMINAL.m, "kg", "nominal mass (50): the rigid-body mass, as the "
                 "paper's; add the added mass -Zwdot to model it instead of leaving it to the observer"),
        Variable("nominal.Ix", "parameter", DEFAULT_NOMINAL.Ix, "kg.m2", "nominal inertia (50)"),
        Variable("nominal.Iy", "parameter", DEFAULT_NOMINAL.Iy, "kg.m2", "nominal inertia (50)"),
        Variable("nominal.Iz", "parameter", DEFAULT_NOMINAL.Iz, "kg.m2", "nominal inertia (50)"),
    ]
    + vector(names("nominal.d", FORCES), "parameter", ["N.s/m"] * 3 + ["N.m.s/rad"] * 3,
             "nominal body-frame linear damping (51)", DEFAULT_NOMINAL.d)
    + [
        Variable("nominal.W", "parameter", DEFAULT_NOMINAL.W, "N", "nominal weight (52)"),
        Variable("nominal.B", "parameter", DEFAULT_NOMINAL.B, "N", "nominal buoyancy (52)"),
        Variable("nominal.zB", "parameter", DEFAULT_NOMINAL.zB, "m", "nominal z of the centre of buoyancy from the CG, "
                 "body axes, z down (52): negative = CB above the CG (righting moment -zB B sin(phi))"),
    ]
    + vector(names("tau_max", FORCES), "parameter", FORCE_UNITS, "actuator limit |tau| <=",
             Controller().tau_max)
)


DOCUMENTATION = """
<p>The controller of <!--paper-->, as one FMU: the super-twisting (STA) disturbance observer and five
control laws, sampled once per communication step <code>Ts</code>. Each <code>doStep</code> from t<sub>k</sub>
reads the inputs set before it, computes, and holds the outputs over the step: there is no direct
feedthrough. Equation numbers are the paper's.</p>

<h2>Notation and frames</h2>
<pre>
z1 = eta = [x y z phi theta psi]        NED pose, z down, radians (psi unwrapped here, so the plant may wrap it)
z2 = eta_dot = J(eta) nu                 earth-frame velocity from the body velocity nu = [u v w p q r]
e  = eta - eta_d   (angles wrapped to (-pi, pi]),    e_dot = eta_dot - eta_d_dot
tau = sat( J(eta)^T tau_eta )            body-frame command, |tau_i| &lt;= tau_max.i, what the plant receives
</pre>
<p>Every law computes the earth-frame <code>tau_eta</code> per DOF; only the DOF with
<code>controlled.&lt;dof&gt; = true</code> (default z and psi) get a command, the others 0.</p>

<h2>The nominal model (50)-(53): the controller's belief about the vehicle</h2>
<pre>
Mn = diag(nominal.m, nominal.m, nominal.m, nominal.Ix, nominal.Iy, nominal.Iz)                        (50)
Dn = diag(nominal.d.X ... nominal.d.N)            linear damping, positive                               (51)
gn = [ (W-B) sin(theta), -(W-B) cos(theta) sin(phi), -(W-B) cos(theta) cos(phi),
       -zB B cos(theta) sin(phi), -zB B sin(theta), 0 ]     W = nominal.W, B = nominal.B, zB = nominal.zB  (52)
</pre>
<p>carried into the earth frame through eq. (4) with the simplified J of (53), which rotates in yaw only:
M_eta = J<sup>-T</sup> Mn J<sup>-1</sup> (= Mn),
C_eta = J<sup>-T</sup>(Cn(nu) - Mn J<sup>-1</sup> J_dot) J<sup>-1</sup> with Cn the rigid-body Coriolis matrix of
Mn, D_eta = J<sup>-T</sup> Dn J<sup>-1</sup>, g_eta = J<sup>-T</sup> gn. Then</p>
<pre>
F(z) = -Mn^-1 ( C_eta z2 + D_eta z2 + g_eta )                                                            (8)
</pre>
<p><b>nominal.zB</b> is the z coordinate of the centre of buoyancy from the centre of gravity in body axes
(z down): <b>negative when the centre of buoyancy is above the CG</b> (a stable vehicle: the default -0.02 m),
so that the roll row gives the righting moment -zB B sin(phi). <b>nominal.m</b> is the rigid-body mass, without
added mass, as in the paper's (50); see "Your vehicle" below for the alternative.</p>

<h2>The STA disturbance observer (10)-(16)</h2>
<pre>
sigma = z2 + Gamma z1                                                                                   (10)
sigma_hat_dot = f - K1 phi1(sigma_tilde) + d_hat,    d_hat_dot = -K2 phi2(sigma_tilde)                   (13)
phi1(s) = |s|^(1/2) sgn(s),   phi2(s) = sgn(s) / 2,   sigma_tilde = sigma_hat - sigma                    (14), (15)
f = F(z) + Gamma z2 + Mn^-1 tau_eta,acting                                                               (11)
</pre>
<p>per DOF, with diagonal gains <code>K1.*</code>, <code>K2.*</code>, <code>Gamma.*</code>. <code>d_hat</code>
estimates the lumped disturbance d of (8) (m/s<sup>2</sup>, rad/s<sup>2</sup>): everything the nominal model
misses, divided by the nominal inertia. <code>tau_eta,acting</code> is the command acting on the plant over the
past sample: this sample's (parameter <code>delay = 0</code>: a Gauss-Seidel host stepping the controller before
the plant) or the previous sample's command carried into the earth frame (<code>delay = 1</code>, the default:
Jacobi hosts such as libcosim, ecos and most FMI masters, where a command acts one step after it is computed).
A wrong delay leaves the observer one sample off. Actuators that lag their command by a first-order time
constant T (thrusters spinning up) are told by <code>actuator.tau</code> = T (s, 0 = none): the acting force is
then the mean, over the sample, of the command passed through that lag, tau + (f - tau) T/Ts (1 - e<sup>-Ts/T</sup>),
f the lag's output at the sample's start, which then moves to tau + (f - tau) e<sup>-Ts/T</sup> (body frame, carried
into the earth frame as above). Untold, the observer reads the force still to come as a disturbance and feeds it
back: an oscillation.</p>
<p><b>Discretisation</b> (<code>observer.scheme</code>). 0 = implicit Euler (default, after Acary and
Brogliato 2010), exact for the set-valued sgn, no chattering: with h = Ts, k2 = K2/2 and
r = sigma_hat<sub>k-1</sub> + h (f<sub>k-1</sub> + d_hat<sub>k-1</sub>) - sigma<sub>k</sub>,</p>
<pre>
|r| &lt;= h^2 k2:  sigma_hat_k = sigma_k,                     d_hat_k = d_hat_k-1 - r / h
otherwise:      sigma_hat_k = sigma_k + sgn(r) xi^2,        d_hat_k = d_hat_k-1 - h k2 sgn(r),
                xi &gt; 0 the root of xi^2 + h K1 xi = |r| - h^2 k2
</pre>
<p>1 = explicit Euler on the error of the previous sample, in <code>observer.substeps</code> sub-steps with the
measurement interpolated. At the first sample sigma_hat = sigma and d_hat = 0.</p>
<p><b>Gains from a bound.</b> K1, K2 &gt; 0 (the paper's Theorem 2) do not suffice for the STA. Its error dynamics
are Levant's robust differentiator (Levant 1998, Automatica 34(3)) with lambda = K1, alpha = K2/2, which
converges in finite time when |d'| &lt;= L and</p>
<pre>
K2/2 &gt; L   and   K1^2 &gt;= 4 L (K2/2 + L) / (K2/2 - L).
</pre>
<p>Declare <code>L.*</code> (m/s<sup>3</sup>, rad/s<sup>3</sup>) and leave <code>K1.*</code>, <code>K2.*</code>
at 0: the FMU takes K2 = 4 L and K1 = sqrt(12 L), the least K1 the condition allows for that K2. Gains set
explicitly that miss the condition are accepted with a logged warning saying by how much.</p>

<h2>The laws (parameter <code>law</code>)</h2>
<pre>
0  PD   (28)  tau_eta = Mn eta_d_ddot + (C_eta + D_eta) eta_d_dot + g_eta - Kp e - Kd e_dot
1  PID        PD - Ki integral(e dt)    (the integral is frozen on a DOF while the command saturates)
2  RPD  (29)  PD - Mn d_hat - K_hat SGN(e_dot),               K_hat_dot = beta ||e_dot||               (30)
3  BS   (38)  tau_eta = Mn [ eta_d_ddot - e1 - F + Lambda (Lambda e1 - e2) - Upsilon e2 ]
              backstepping, with e1 = e, e2 = e_dot + Lambda e1
4  RBS  (39)  BS with  - d_hat - K_hat SGN(e2)  inside the bracket,  K_hat_dot = beta_BS ||e2||        (40)
</pre>
<p>C_eta is evaluated at the measured state and applied to the reference velocity; SGN and the norms run over
the controlled DOF only; K_hat starts at <code>K_hat0</code> and does not grow while the command saturates.
R stands for robust: the law plus the observer's compensation. The paper writes the BS gain Lambda as a second
Gamma; here it is its own parameter.</p>

<h2>Units of the gains</h2>
<table><tr><th>gain</th><th>translations x y z</th><th>rotations phi theta psi</th><th>acts as</th></tr>
<tr><td>Kp</td><td>N/m</td><td>N m/rad</td><td>force per error, earth frame</td></tr>
<tr><td>Kd</td><td>N s/m</td><td>N m s/rad</td><td>force per error rate, earth frame</td></tr>
<tr><td>Ki</td><td>N/(m s)</td><td>N m/(rad s)</td><td>force per integrated error</td></tr>
<tr><td>Lambda, Upsilon</td><td>1/s</td><td>1/s</td><td>rates, multiplied by the nominal mass Mn</td></tr>
<tr><td>K_hat (output), K_hat0</td><td>RPD: N; RBS: m/s<sup>2</sup></td>
<td>RPD: N m; RBS: rad/s<sup>2</sup></td><td>one scalar on every controlled DOF, so no single unit</td></tr>
<tr><td>beta, beta_BS</td><td colspan="2">unit of K_hat per unit of ||e_dot|| (||e2||) per second</td>
<td>adaptive rates</td></tr>
<tr><td>K1</td><td>m<sup>1/2</sup>/s<sup>3/2</sup></td><td>rad<sup>1/2</sup>/s<sup>3/2</sup></td>
<td>observer (FMI cannot declare this unit)</td></tr>
<tr><td>K2, L</td><td>m/s<sup>3</sup></td><td>rad/s<sup>3</sup></td><td>observer</td></tr>
<tr><td>Gamma</td><td>1/s</td><td>1/s</td><td>observer, sigma = z2 + Gamma z1</td></tr>
</table>
<p>A PD holds a constant unmodelled force F at the steady error F / Kp; RPD estimates it as d_hat = F / nominal.m
and removes it. The law gains and <code>beta</code>, <code>beta_BS</code> are <b>tunable</b>: a host may set them
between steps, and they act from the next <code>doStep</code> on, the observer, the integral and K_hat keeping
their state. All other parameters are fixed after initialisation.</p>

<h2>Your vehicle</h2>
<!--wiring-->
<ul>
<li><b>nominal.*</b>: mass and inertia, the diagonal linear damping (the vehicle's linear plus quadratic damping
at the speeds the references ask for), weight and buoyancy. With the rigid-body mass only (the paper's
choice) the observer estimates the added-mass force with the rest, d_hat is per rigid mass, and Kp, Kd act on
the lighter mass. With the added mass in (nominal.m = m - Z_wdot for depth; one mass serves x, y and z) the
model predicts accelerations better, d_hat is per total mass, and the same Kd damps more.</li>
<li><b>L.*</b>: the fastest rate of change of the lumped disturbance you need to follow. A force step or push of
F over T seconds on mass m changes d by about F / (m T) per second. Larger L converges faster and lets more
sensor noise into d_hat: take what you must follow, not more.</li>
<li><b>Ts</b> must equal the communication step, to <!--step-tolerance--> of Ts (relative): such a step is
taken as one sample of exactly Ts. A step shorter than that is accepted only while the steps since the last
sample add up to less than <!--round-off--> Ts, which is what a host's clock is off by after adding Ts
thousands of times (1.8e-12 s of a 70 s run in steps of 0.05 s): it does nothing; the outputs, the observer
and the law keep the values of the last sample, and the next sample is computed as if the short step had not
been taken. Any other step fails that <code>doStep</code> with an error that names it and Ts. The defaults
are tuned for 50 ms.</li>
<li><b>delay</b>: 1 for a Jacobi host (the default), 0 for a Gauss-Seidel host that steps this FMU before the
plant.</li>
</ul>
"""
DOCUMENTATION = DOCUMENTATION.replace("<!--step-tolerance-->", f"{STEP_TOLERANCE:g}").replace(
    "<!--round-off-->", f"{ROUND_OFF:g}")


class StaController(TableSlave):
    """STA disturbance observer + PD/PID/RPD/BS/RBS, sampled once per communication step."""

    VARIABLES = VARIABLES
    STATE = ("controller", "unsampled")
    DESCRIPTION = "Super-twisting disturbance observer with PD, PID, RPD, BS and RBS laws (earth frame)"
    DOCUMENTATION = DOCUMENTATION

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.controller: Controller | None = None
        self.unsampled = 0.0  # time stepped since the last sample, all of it host round-off

    def initialize(self):
        v = self.v
        law, scheme = int(v["law"]), int(v["observer.scheme"])
        if not 0 <= law < len(LAWS):
            raise ValueError(f"parameter law = {law} is not a law (0=PD, 1=PID, 2=RPD, 3=BS, 4=RBS)")
        if not 0 <= scheme < len(SCHEMES):
            raise ValueError(f"parameter observer.scheme = {scheme} must be 0 (implicit) or 1 (explicit)")
        Ts = float(v["Ts"])
        gains = self.gains()
        nominal = NominalModel(m=v["nominal.m"], Ix=v["nominal.Ix"], Iy=v["nominal.Iy"], Iz=v["nominal.Iz"],
                               d=tuple(self.get(names("nominal.d", FORCES))), W=v["nominal.W"],
                               B=v["nominal.B"], zB=v["nominal.zB"])
        controlled = tuple(bool(v[f"controlled.{d}"]) for d in DOFS)
        K1s, K2s, shortfalls = resolve_gains(DOFS, self.get(names("L")), self.get(names("K1")),
                                             self.get(names("K2")), controlled)
        for text in shortfalls:
            self.report(text, "warning")
        observer = StaObserver(K1s, K2s, self.get(names("Gamma")), h=Ts,
                               scheme=SCHEMES[scheme], substeps=int(v["observer.substeps"]))
        self.controller = Controller(
            law=LAWS[law], gains=gains, nominal=nominal, observer=observer,
            controlled=controlled, tau_max=tuple(self.get(names("tau_max", FORCES))), Ts=Ts, delay=int(v["delay"]),
            actuator_tau=float(v["actuator.tau"]),
        )
        self._attach()
        self.report_kernel(self.controller.kernel_notice)

    def _attach(self) -> None:
        """The controller samples straight from and into this instance's table: both rows are spans of it."""
        spans = [self.v.span(row) for row in (INPUT_ROW, OUTPUT_ROW)]
        (first_in, _), (first_out, end_out) = spans
        self.controller.attach(self.v.doubles, first_in, first_out, end_out - first_out)

    def restored(self):
        if self.controller is not None:
            self._attach()

    def gains(self) -> Gains:
        v = self.v
        return Gains(**{k: tuple(self.get(names(k))) for k in ("Kp", "Kd", "Ki", "Lambda", "Upsilon")},
                     beta=v["beta"], beta_BS=v["beta_BS"], K_hat0=v["K_hat0"])

    def step(self, t, h):
        if self.retuned:  # gains set between steps act from this sample on
            self.retuned = set()
            self.controller.retune(self.gains())
        Ts = self.controller.Ts
        if self.unsampled + h < ROUND_OFF * Ts:
            self.unsampled += h
            return
        if abs(h - Ts) > STEP_TOLERANCE * Ts:
            raise ValueError(f"communication step {h!r} s does not match the sample time Ts = {Ts!r} s")
        self.unsampled = 0.0
        self.controller.sample_attached()
