"""Trajectory.fmu: C2 minimum-jerk references eta_d, eta_d_dot, eta_d_ddot from waypoint parameters."""

from __future__ import annotations

from controller.trajectory import DEFAULT_WAYPOINTS, DOFS, SLOTS, Reference
from fmus.table import TableSlave, Variable, vector

POSE_UNITS = dict(zip(DOFS, ["m"] * 3 + ["rad"] * 3))
OUT = {"eta_d": "", "eta_d_dot": "/s", "eta_d_ddot": "/s2"}


def _waypoint_rows():
    rows = []
    for d in DOFS:
        points = DEFAULT_WAYPOINTS.get(d, [(0.0, 0.0)])
        rows.append(Variable(f"{d}.n", "parameter", len(points), None, f"number of {d} waypoints used (1..{SLOTS})"))
        for i in range(SLOTS):
            t, p = points[i] if i < len(points) else (0.0, 0.0)
            rows.append(Variable(f"{d}.t{i + 1}", "parameter", float(t), "s", f"{d} waypoint {i + 1} time"))
            rows.append(Variable(f"{d}.p{i + 1}", "parameter", float(p), POSE_UNITS[d], f"{d} waypoint {i + 1} value"))
    return rows


# the outputs first, in the reference's order: the table's first 18 doubles are where it writes
VARIABLES = tuple(
    [row for key, suffix in OUT.items()
     for row in vector([f"{key}.{d}" for d in DOFS], "output", [POSE_UNITS[d] + suffix for d in DOFS], key)]
    + _waypoint_rows()
)


class Trajectory(TableSlave):
    """Waypoint references for the six DOF; values are held before the first and after the last waypoint."""

    VARIABLES = VARIABLES
    STATE = ("reference", "start_time")
    DESCRIPTION = "Minimum-jerk (C2) waypoint references for eta_d, eta_d_dot, eta_d_ddot"
    DOCUMENTATION = """
<p>The reference trajectories of <!--paper--> (by default its depth and yaw profiles of section 6.1), as a
source for the controller's <code>eta_d.*</code>, <code>eta_d_dot.*</code> and <code>eta_d_ddot.*</code>
inputs (earth frame: m, m/s, m/s<sup>2</sup> on x y z; rad, rad/s, rad/s<sup>2</sup> on phi theta psi). Per DOF,
<code>&lt;dof&gt;.n</code> waypoints (t<sub>i</sub>, p<sub>i</sub>) = (<code>&lt;dof&gt;.t&lt;i&gt;</code>,
<code>&lt;dof&gt;.p&lt;i&gt;</code>), times increasing by 1 us at least, joined by minimum-jerk segments:</p>
<pre>
eta_d(t) = p_i + (p_i+1 - p_i) s(tau),   s = 10 tau^3 - 15 tau^4 + 6 tau^5,   tau = (t - t_i) / (t_i+1 - t_i)
</pre>
<p>with its first and second derivatives, so velocity and acceleration are zero at every waypoint and the
reference is twice continuously differentiable. Before the first waypoint and after the last the value is
held. The outputs at the end of each step are the values at that time.</p>
"""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.reference: Reference | None = None

    def initialize(self):
        waypoints = {}
        for d in DOFS:
            n = int(self.v[f"{d}.n"])
            if not 1 <= n <= SLOTS:
                raise ValueError(f"parameter {d}.n = {n} must be 1..{SLOTS}")
            waypoints[d] = [(self.v[f"{d}.t{i}"], self.v[f"{d}.p{i}"]) for i in range(1, n + 1)]
        self.reference = Reference(waypoints, out=self.v.doubles)
        self.report_kernel(self.reference.kernel_notice)
        self.reference.sample(self.start_time)

    def step(self, t, h):
        self.reference.sample(t + h)

    def restored(self):
        if self.reference is not None:
            self.reference.rebind(self.v.doubles)
