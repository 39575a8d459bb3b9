"""Reference trajectories: minimum-jerk (quintic) segments between waypoints, C2 everywhere.

Between waypoints (t_i, p_i) and (t_i+1, p_i+1) the profile is p_i + (p_i+1 - p_i) s(tau) with
s = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = (t - t_i) / (t_i+1 - t_i): velocity and acceleration are zero
at every waypoint, so consecutive segments join with continuous position, velocity and acceleration.
Before the first waypoint and after the last the value is held.

The arithmetic of a sample is :func:`reference_sample`, in the subset of Python that plant/ccode.py
translates to C: the controller's kernel runs it where it loads, the interpreter where it does not.
"""

from __future__ import annotations

import math
from array import array
from pathlib import Path

from plant.native import ADDRESS, Sampled, load

DOFS = ("x", "y", "z", "phi", "theta", "psi")
SLOTS = 8  # waypoints per DOF at most
# the waypoints' array, per DOF: the count n, SLOTS times, SLOTS values (the unused ones 0)
WAYPOINT_ROW = 1 + 2 * SLOTS
REFERENCE_OUTPUTS = 18  # eta_d, eta_d_dot, eta_d_ddot
# the closest two waypoints may be (s): the segment's second derivative divides by the square of its length
MIN_SPACING = 1e-6

# SPEC.md's default references: depth (m) and yaw (rad); the other DOF are held at 0.
DEFAULT_WAYPOINTS = {
    "z": [(0.0, 0.2), (5.0, 0.2), (28.0, 1.6), (35.0, 1.6), (55.0, 0.5)],
    "psi": [(0.0, 0.0), (5.0, 0.0), (20.0, math.radians(60.0)), (35.0, math.radians(60.0)),
            (50.0, math.radians(-30.0))],
}


def checked_waypoints(waypoints, name: str = "profile") -> list[tuple[float, float]]:
    """One DOF's (time, value) waypoints as floats: finite, times increasing by MIN_SPACING at least, 1 to SLOTS
    of them."""
    points = [(float(t), float(p)) for t, p in waypoints]
    if not points:
        raise ValueError(f"{name}: at least one waypoint is needed")
    if len(points) > SLOTS:
        raise ValueError(f"{name}: {len(points)} waypoints, at most {SLOTS} are taken")
    for t, p in points:
        if not (math.isfinite(t) and math.isfinite(p)):
            raise ValueError(f"{name}: waypoint ({t!r}, {p!r}) is not finite")
    for (t0, _), (t1, _) in zip(points, points[1:]):
        if not t1 - t0 >= MIN_SPACING:
            raise ValueError(f"{name}: waypoint times must increase by at least {MIN_SPACING:g} s, got {t0!r} then "
                             f"{t1!r}")
    return points


def reference_sample(wp, t, out) -> None:
    """eta_d, eta_d_dot, eta_d_ddot at time ``t`` into out[0:6], out[6:12], out[12:18], from the waypoints'
    array ``wp`` (WAYPOINT_ROW numbers per DOF)."""
    for d in range(6):
        base = d * WAYPOINT_ROW
        n = int(wp[base])
        lo = 0
        hi = n
        while lo < hi:  # bisect.bisect_right over the times
            mid = (lo + hi) // 2
            if t < wp[base + 1 + mid]:
                hi = mid
            else:
                lo = mid + 1
        i = lo - 1
        if i < 0 or i >= n - 1:
            out[d] = wp[base + 1 + SLOTS] if i < 0 else wp[base + SLOTS + n]
            out[6 + d] = 0.0
            out[12 + d] = 0.0
        else:
            t0 = wp[base + 1 + i]
            p0 = wp[base + 1 + SLOTS + i]
            T = wp[base + 2 + i] - t0
            tau = (t - t0) / T
            dp = wp[base + 2 + SLOTS + i] - p0
            s = tau**3 * (10 - 15 * tau + 6 * tau**2)
            ds = 30 * tau**2 * (1 - tau) ** 2 / T
            dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
            out[d] = p0 + dp * s
            out[6 + d] = dp * ds
            out[12 + d] = dp * dds


class Reference(Sampled):
    """Six waypoint profiles: eta_d, eta_d_dot, eta_d_ddot at time t.

    ``out``, a writable buffer of at least 18 doubles (an FMU's variable table), is where :meth:`sample`
    writes; the kernel is bound to its address once."""

    SIZE, KERNEL = REFERENCE_OUTPUTS, "reference_sample"

    def __init__(self, waypoints: dict | None = None, out=None):
        waypoints = DEFAULT_WAYPOINTS if waypoints is None else waypoints
        unknown = set(waypoints) - set(DOFS)
        if unknown:
            raise ValueError(f"unknown DOF {sorted(unknown)} in waypoints; DOF are {DOFS}")
        row = []
        for d in DOFS:
            points = checked_waypoints(waypoints.get(d, [(0.0, 0.0)]), d)
            pad = [0.0] * (SLOTS - len(points))
            row += [float(len(points)), *(t for t, _ in points), *pad, *(p for _, p in points), *pad]
        self.waypoints = array("d", row)
        self._start(out)

    def load(self):
        return load(Path(__file__).parent, "controller")

    def fields(self) -> dict:
        return {"wp": (ADDRESS, self.waypoints.buffer_info()[0])}

    def interpreted(self, t: float) -> None:
        reference_sample(self.waypoints, t, self.out)

    def __call__(self, t: float) -> tuple[list, list, list]:
        """eta_d, eta_d_dot, eta_d_ddot at time t (six floats each)."""
        self.sample(t)
        values = list(self.out[:REFERENCE_OUTPUTS])
        return values[:6], values[6:12], values[12:18]
