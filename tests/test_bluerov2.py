"""The BlueROV2 Heavy as a whole vehicle through the plant FMU: its eight-thruster allocation and its
terminal heave velocity, each against numbers derived by hand from its data file's sources."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.parameters import parameter_set

from .conftest import simulate

ROV = parameter_set("bluerov2_heavy")
A = math.sqrt(0.5)
THRUST = [f"thruster{i}.thrust" for i in range(1, 9)]
APPLIED = [f"tau_applied.{d}" for d in "XYZKMN"]


def t200(u):
    """von Benzon et al. (2022) eq. (18), the thrust curve the vehicle file cites, N."""
    return -140.3 * u**9 + 389.9 * u**7 - 404.1 * u**5 + 176.0 * u**3 + 8.9 * u


def nearest_level(f):
    """The thrust of the ESC command level (1 us of 400 per direction) nearest to f on the curve."""
    levels = t200(np.arange(401) / 400)
    levels = levels[: np.argmax(levels) + 1]
    return math.copysign(levels[np.argmin(np.abs(levels - abs(f)))], f)


# Hand allocation, from the layout alone: horizontal T1..T4 push along (a, -a), (a, a), (-a, -a), (-a, a)
# at (+-0.156, +-0.111, 0.085) m, vertical T5..T8 push up at (+-0.12, +-0.218, 0) m.
# Surge X: each horizontal carries X / (4 cos 45 deg); their 0.085 m below the origin makes a pitch
# moment 0.085 X that the front verticals (x = +0.12) and the rear ones cancel with -+0.085 X / (4 * 0.12).
# Heave Z (down): the verticals push down, -Z / 4 each along their upward direction.
# Yaw N: horizontals on the lever (0.156 + 0.111) cos 45 deg, -+N / (4 * 0.189) in the pattern (-, +, +, -).
POSITIONS = [(x, y, 0.085) for x in (0.156, -0.156) for y in (0.111, -0.111)]
POSITIONS += [(x, y, 0.0) for x in (0.12, -0.12) for y in (0.218, -0.218)]
DIRECTIONS = [(A, -A, 0), (A, A, 0), (-A, -A, 0), (-A, A, 0)] + [(0, 0, -1)] * 4
B = np.array([np.r_[e, np.cross(r, e)] for r, e in zip(POSITIONS, DIRECTIONS)]).T  # the body force of unit thrusts
SURGE, HEAVE, YAW = 20.0, 20.0, 2.0
LEVER = (0.156 + 0.111) * A
CASES = {
    "surge": ({"tau.X": SURGE}, [SURGE / (4 * A)] * 2 + [-SURGE / (4 * A)] * 2
              + [-0.085 * SURGE / 0.48] * 2 + [0.085 * SURGE / 0.48] * 2),
    "heave": ({"tau.Z": HEAVE}, [0.0] * 4 + [-HEAVE / 4] * 4),
    "yaw": ({"tau.N": YAW}, [-YAW / (4 * LEVER), YAW / (4 * LEVER), YAW / (4 * LEVER), -YAW / (4 * LEVER)]
            + [0.0] * 4),
}


@pytest.mark.parametrize("case", CASES)
def test_the_eight_thrusters_share_a_command_as_the_layout_demands(fmus, case):
    inputs, by_hand = CASES[case]
    log = simulate(fmus["AuvPlant"], {**ROV, "thrusters": 1, "noise": False}, steps=20, inputs=inputs,
                   outputs=THRUST + APPLIED)
    got = [log[n][-1] for n in THRUST]  # after 1 s the lag (slowest pole 13.2 rad/s) has settled to 2e-6
    print(case, "thrusts (N):", np.round(got, 4).tolist())
    # each thrust is the ESC level nearest to the hand allocation; the dead band (0.6 N) gives zero
    expected = [nearest_level(f) if abs(f) >= 0.6 else 0.0 for f in by_hand]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-4)
    # the body force is the sum of those thrusts along their directions and their moments r x e
    applied = np.array([log[n][-1] for n in APPLIED])
    np.testing.assert_allclose(applied, B @ expected, rtol=0, atol=1e-4)
    commanded = np.zeros(6)
    for name, value in inputs.items():
        commanded["XYZKMN".index(name[-1])] = value
    np.testing.assert_allclose(applied, commanded, rtol=0, atol=0.2)  # within the ESC levels' steps


def test_a_thrust_lags_its_command_as_the_measured_transfer_function():
    """The lag's step response against K(s) = (6136 s + 108700) / (s^3 + 89 s^2 + 9258 s + 108700)."""
    from scipy import signal

    from plant.parameters import thruster_geometry
    from plant.thrusters import BINV, Thrusters, ThrusterState, thrusters_command, thrusters_output, thrusters_substep

    t = ThrusterState(Thrusters(*thruster_geometry("bluerov2_heavy"), tau=ROV["thruster.tau"],
                                lag_zero=ROV["thruster.lag.zero"], lag_wn=ROV["thruster.lag.wn"],
                                lag_zeta=ROV["thruster.lag.zeta"], deadband=0.0, levels=1000))
    for i in range(8 * 6):  # thruster 1 gets tau.X
        t.params[BINV + i] = 1.0 if i == 0 else 0.0
    t.prepare(0.01)
    times = np.arange(1, 21) * 0.01
    response = []
    for _ in times:
        driven = [0.0] * 8
        thrusters_command(t.params, t.state, [10.0, 0, 0, 0, 0, 0], driven)
        thrusters_substep(t.params, t.state, driven, 0.0, [0.0] * 6)
        thrusters_output(t.params, t.state)
        response.append(t.thrust[0])
    _, y = signal.step(signal.TransferFunction([6136, 108700], [1, 89, 9258, 108700]), T=np.r_[0, times])
    np.testing.assert_allclose(response, 10.0 * y[1:], rtol=0, atol=2e-3)  # the factored form's rounding


def test_the_vehicle_sinks_at_the_terminal_velocity_its_damping_and_net_weight_give(fmus):
    """W - B = 13.5 * 9.82 - 1000 * 9.82 * 0.0134 = 0.98 N down against (33 + 190 |w|) w: w = 25.9 mm/s,
    reached with the time constant (m - Z_wdot) / (33 + 2 * 190 w) = 0.75 s (20 s is 27 of them)."""
    net = 13.5 * 9.82 - 1000.0 * 9.82 * 0.0134
    Zw, Zww = 33.0, 190.0
    w_terminal = (-Zw + math.sqrt(Zw**2 + 4 * Zww * net)) / (2 * Zww)
    for thrusters in (0, 1):  # with its thrusters on and no command: nothing leaks through the dead band
        log = simulate(fmus["AuvPlant"], {**ROV, "thrusters": thrusters, "noise": False}, steps=400,
                       outputs=["nu.w", "nu.u", "eta.theta"])
        print(f"thrusters = {thrusters}: w after 20 s {log['nu.w'][-1] * 1e3:.4f} mm/s, by hand "
              f"{w_terminal * 1e3:.4f} mm/s")
        assert log["nu.w"][-1] == pytest.approx(w_terminal, rel=1e-6)
        assert abs(log["nu.u"][-1]) < 1e-12 and abs(log["eta.theta"][-1]) < 1e-12
