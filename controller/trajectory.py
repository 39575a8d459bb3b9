"""Reference trajectories: minimum-jerk (quintic) segments between waypoints, C2 everywhere.

Between waypoints (t_i, p_i) and (t_i+1, p_i+1) the profile is p_i + (p_i+1 - p_i) s(tau) with
s = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = (t - t_i) / (t_i+1 - t_i): velocity and acceleration are zero
at every waypoint, so consecutive segments join with continuous position, velocity and acceleration.
Before the first waypoint and after the last the value is held.
"""

from __future__ import annotations

import bisect
import math

DOFS = ("x", "y", "z", "phi", "theta", "psi")

# SPEC.md's default references: depth (m) and yaw (rad); the other DOF are held at 0.
DEFAULT_WAYPOINTS = {
    "z": [(0.0, 0.2), (5.0, 0.2), (28.0, 1.6), (35.0, 1.6), (55.0, 0.5)],
    "psi": [(0.0, 0.0), (5.0, 0.0), (20.0, math.radians(60.0)), (35.0, math.radians(60.0)),
            (50.0, math.radians(-30.0))],
}


class WaypointProfile:
    """One DOF's C2 reference from a list of (time, value) waypoints."""

    def __init__(self, waypoints, name: str = "profile"):
        points = [(float(t), float(p)) for t, p in waypoints]
        if not points:
            raise ValueError(f"{name}: at least one waypoint is needed")
        for t, p in points:
            if not (math.isfinite(t) and math.isfinite(p)):
                raise ValueError(f"{name}: waypoint ({t!r}, {p!r}) is not finite")
        for (t0, _), (t1, _) in zip(points, points[1:]):
            if not t1 > t0:
                raise ValueError(f"{name}: waypoint times must increase, got {t0!r} then {t1!r}")
        self.t = [t for t, _ in points]
        self.p = [p for _, p in points]

    def __call__(self, t: float) -> tuple[float, float, float]:
        """Position, velocity and acceleration at time t."""
        i = bisect.bisect_right(self.t, t) - 1
        if i < 0 or i >= len(self.t) - 1:
            return (self.p[0] if i < 0 else self.p[-1], 0.0, 0.0)
        T = self.t[i + 1] - self.t[i]
        tau = (t - self.t[i]) / T
        dp = self.p[i + 1] - self.p[i]
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / T
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
        return (self.p[i] + dp * s, dp * ds, dp * dds)


class Reference:
    """Six waypoint profiles: eta_d, eta_d_dot, eta_d_ddot at time t."""

    def __init__(self, waypoints: dict | None = None):
        waypoints = DEFAULT_WAYPOINTS if waypoints is None else waypoints
        unknown = set(waypoints) - set(DOFS)
        if unknown:
            raise ValueError(f"unknown DOF {sorted(unknown)} in waypoints; DOF are {DOFS}")
        self.profiles = [WaypointProfile(waypoints.get(d, [(0.0, 0.0)]), d) for d in DOFS]
        # a DOF of one waypoint is held all along: its value is taken once, and only the others are evaluated
        self._held = [p.p[0] for p in self.profiles]
        self._moving = [(i, p) for i, p in enumerate(self.profiles) if len(p.t) > 1]

    def __call__(self, t: float) -> tuple[list, list, list]:
        """eta_d, eta_d_dot, eta_d_ddot at time t (six floats each)."""
        eta_d, eta_d_dot, eta_d_ddot = list(self._held), [0.0] * 6, [0.0] * 6
        for i, profile in self._moving:
            eta_d[i], eta_d_dot[i], eta_d_ddot[i] = profile(t)
        return eta_d, eta_d_dot, eta_d_ddot
