"""Leonard's sensor chain and thrusters, each model on its own, through the plant FMU where it can be."""

from __future__ import annotations

import math
import random
from array import array

import numpy as np
import pytest

from plant.parameters import parameter_set, thruster_geometry
from plant.thrusters import (
    BINV,
    MAX_THRUSTERS,
    Thrusters,
    ThrusterState,
    thrusters_command,
    thrusters_output,
    thrusters_substep,
)

from .conftest import simulate

LEONARD = parameter_set("leonard")
NEUTRAL = {"B": 28.0 * 9.81}  # neither rising nor sinking
Y = [f"y.{n}" for n in ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")]


def test_the_chain_reports_depth_in_steps_of_its_resolution_and_nothing_it_cannot_measure(fmus):
    log = simulate(fmus["AuvPlant"], {**NEUTRAL, "sensors": 1, "eta0.z": 1.0, "eta0.x": 2.0, "eta0.y": -1.0,
                                      "nu0.u": 0.1, "nu0.v": -0.05}, steps=40, outputs=Y + ["eta.z"])
    step = LEONARD["resolution.z"]
    levels = log["y.z"] / step
    print(f"depth {log['eta.z'][-1]:.6f} m reported as {log['y.z'][-1]:.6f} m ({levels[-1]:.3f} steps of {step} m)")
    assert np.allclose(levels, np.round(levels), atol=1e-6)
    for name in ("y.x", "y.y", "y.u", "y.v"):
        assert np.all(log[name] == 0.0), name  # no DVL, no positioning


def test_each_channels_noise_is_the_next_draw_of_the_seeded_generator_in_channel_order(fmus):
    """The noise stream is part of the results: sample k's channel i is sigma_i times draw 12 k + i of
    random.Random(seed).gauss(0, 1), whichever models run."""
    sigma = [0.001 * (i + 1) for i in range(12)]
    true = [f"eta.{n[2:]}" for n in Y[:6]] + [f"nu.{n[2:]}" for n in Y[6:]]
    log = simulate(fmus["AuvPlant"], {**NEUTRAL, "seed": 11, "nu0.u": 0.1, "nu0.r": 0.02,
                                      **{f"sigma.{n[2:]}": s for n, s in zip(Y, sigma)}},
                   steps=3, outputs=Y + true)
    rng = random.Random(11)
    for k in range(4):
        draws = [rng.gauss(0.0, 1.0) for _ in Y]
        assert [log[n][k] for n in Y] == [log[x][k] + s * g for x, s, g in zip(true, sigma, draws)], k


def test_the_chains_noise_has_the_datasheet_statistics_and_the_declared_bias(fmus):
    bias = 0.002
    log = simulate(fmus["AuvPlant"], {**NEUTRAL, "sensors": 1, "bias.r": bias, "seed": 3}, steps=4000,
                   outputs=["y.r", "nu.r", "y.psi", "eta.psi"])
    error = log["y.r"] - log["nu.r"]
    sigma = LEONARD["sigma.r"]
    print(f"gyro error: mean {error.mean():.3e} rad/s (bias {bias}), std {error.std():.3e} (sigma {sigma:.3e}, "
          f"plus the quantisation step {LEONARD['resolution.r']:.2e} / sqrt(12))")
    expected = math.sqrt(sigma**2 + LEONARD["resolution.r"] ** 2 / 12)
    assert error.mean() == pytest.approx(bias, abs=3 * sigma / math.sqrt(len(error)) + 1e-6)
    assert error.std() == pytest.approx(expected, rel=0.06)


def test_heave_is_the_filtered_depth_rate_with_its_time_constant(fmus):
    """No noise: the vehicle sinks at a constant 5 cm/s (released at that speed under the matching
    force); the chain's heave settles at it with the first-order filter's time constant."""
    tau_f = LEONARD["heave.tau"]
    w0 = 0.05
    force = -(LEONARD["Zw"] * w0 + LEONARD["Zww"] * w0 * abs(w0))  # the damping at 5 cm/s, held
    log = simulate(fmus["AuvPlant"], {**NEUTRAL, "sensors": 1, "noise": False, "nu0.w": w0, "eta0.z": 0.5},
                   steps=60, inputs={"tau.Z": force}, outputs=["y.w", "nu.w"])
    assert np.allclose(log["nu.w"], w0, atol=1e-9)
    h = 0.05
    k = 6  # 0.3 s after the first measurement
    expected = w0 * (1.0 - (tau_f / (tau_f + h)) ** (k - 1))
    print(f"heave after {k * h:.2f} s: {log['y.w'][k]:.5f} m/s, first-order filter {expected:.5f}; at 3 s "
          f"{log['y.w'][-1]:.5f} (true {w0})")
    assert log["y.w"][k] == pytest.approx(expected, abs=2 * LEONARD["resolution.z"] / h)
    assert log["y.w"][-1] == pytest.approx(w0, abs=LEONARD["resolution.z"] / h)


def thrusters(**kw) -> ThrusterState:
    return ThrusterState(Thrusters(*thruster_geometry("leonard"), **kw))


def command(state: ThrusterState, tau, B_inv=None) -> list[float]:
    """The thrusts the drivers produce for tau, allocated by the state's B^+ or by ``B_inv``."""
    for i, row in enumerate(B_inv or ()):
        state.params[BINV + 6 * i:BINV + 6 * i + 6] = array("d", row)
    out = [0.0] * MAX_THRUSTERS
    thrusters_command(state.params, state.state, tau, out)
    return out[:len(state.B[0])]


def step(state: ThrusterState, tau, h: float) -> list[float]:
    """One sub-step of length h from t = 0 with tau commanded: the mean body force over it."""
    state.prepare(h)
    driven, body = [0.0] * MAX_THRUSTERS, [0.0] * 6
    thrusters_command(state.params, state.state, tau, driven)
    thrusters_substep(state.params, state.state, driven, 0.0, body)
    thrusters_output(state.params, state.state)
    return body


def test_the_allocation_round_trips_and_is_full_rank():
    state = thrusters()
    product = np.array(state.B) @ np.array(state.B_inv)
    assert np.allclose(product, np.eye(6), atol=1e-12)


def test_each_column_of_the_allocation_is_the_direction_and_the_moment_r_cross_e():
    """A geometry off every axis and tilted in every plane: each moment component has both its terms."""
    positions = [(0.3, -0.2, 0.1), (-0.25, 0.15, -0.05), (0.1, 0.35, 0.2), (-0.4, -0.1, 0.15),
                 (0.2, 0.05, -0.3), (-0.05, -0.3, 0.25)]
    raw = [(1.0, 0.2, -0.1), (0.3, 1.0, 0.2), (-0.2, 0.1, 1.0), (0.5, -0.5, 0.4), (0.1, 0.6, -0.7), (0.7, 0.2, 0.6)]
    directions = [tuple(np.array(e) / np.linalg.norm(e)) for e in raw]
    B = np.array(Thrusters(tuple(positions), tuple(directions)).allocation())
    expected = np.array([np.r_[e, np.cross(r, e)] for r, e in zip(positions, directions)]).T
    np.testing.assert_allclose(B, expected, rtol=0, atol=1e-15)


def test_dead_band_quantisation_limits_and_lag_of_the_thrusters():
    t = thrusters()
    f_max, f_rev, levels = 21.6, 14.0, 127
    # three vertical thrusters share tau_Z: 0.9 N is 0.3 N each, inside the 0.4 N dead band
    assert command(t, [0, 0, 0.9, 0, 0, 0]) == [0.0] * 6
    # 10 N of surge is 5 N per surge thruster: level round(5 / 21.6 * 127) = 29
    cmd = command(t, [10.0, 0, 0, 0, 0, 0])
    assert cmd[0] == pytest.approx(29 / levels * f_max) and cmd[1] == cmd[0]
    # limits, forward and reverse
    assert command(t, [0, 0, 1e3, 0, 0, 0])[3:] == [f_max] * 3
    assert command(t, [0, 0, -1e3, 0, 0, 0])[3:] == [-f_rev] * 3
    # first-order lag: the mean thrust over the first 50 ms of a step, and the state after it
    tau, dt = 0.1, 0.05
    mean = 3 * f_max * (1 - tau / dt * (1 - math.exp(-dt / tau)))
    assert step(t, [0, 0, 1e3, 0, 0, 0], dt)[2] == pytest.approx(mean, rel=1e-12)
    assert t.thrust[3] == pytest.approx(f_max * (1 - math.exp(-dt / tau)), rel=1e-12)


def test_the_plant_applies_the_thrusters_force(fmus):
    log = simulate(fmus["AuvPlant"], {**NEUTRAL, "thrusters": 1, "noise": False}, steps=40,
                   inputs={"tau.Z": 30.0, "tau.N": 0.05}, outputs=["tau_applied.Z", "tau_applied.N"])
    q = 21.6 / 127
    print(f"after 2 s: Z {log['tau_applied.Z'][-1]:.4f} N for 30 N, N {log['tau_applied.N'][-1]:.4f} N m for "
          "0.05 (inside the dead band)")
    assert abs(log["tau_applied.Z"][-1] - 30.0) <= 3 * q / 2 + 1e-6  # within the quantisation
    assert log["tau_applied.Z"][1] < 0.4 * 30.0  # the lag: well short after 50 ms
    assert log["tau_applied.N"][-1] == 0.0


@pytest.mark.parametrize("values, message", [
    ({"forward": 0.0}, "parameter thruster.forward = 0.0 must be > 0"),
    ({"reverse": math.inf}, "parameter thruster.reverse = inf must be > 0"),
    ({"tau": -0.1}, "parameter thruster.tau = -0.1 must be > 0"),
    ({"deadband": -0.01}, "parameter thruster.deadband = -0.01 must be >= 0 and below the limits"),
    ({"deadband": 14.0}, "parameter thruster.deadband = 14.0 must be >= 0 and below the limits"),  # = reverse
    ({"levels": 0}, "parameter thruster.levels = 0 must be a whole number >= 1"),
    ({"levels": 2.5}, "parameter thruster.levels = 2.5 must be a whole number >= 1"),
])
def test_thruster_parameters_are_refused_at_their_bounds_with_the_value(values, message):
    with pytest.raises(ValueError) as refused:
        thrusters(**values)
    assert str(refused.value) == message


@pytest.mark.parametrize("values", [{"deadband": 0.0}, {"deadband": 13.99}, {"levels": 1}, {"tau": 1e-6}])
def test_thruster_parameters_just_inside_their_bounds_are_accepted(values):
    assert thrusters(**values).thrusters.validate() is not None


def test_a_command_at_the_dead_band_passes_and_each_direction_quantises_on_its_own_limit():
    """Identity allocation: the dead band 0.4 N lets 0.4 N through; 0.5 N forward is quantised on the
    forward limit (21.6 N / 127 levels), -0.5 N on the reverse one (14 N / 127)."""
    state = thrusters()
    identity = [[1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]
    got = command(state, [0.4, 0.39, 0.5, -0.5, 0.0, -0.4], identity)
    forward, reverse = 21.6 / 127, 14.0 / 127
    assert got == pytest.approx([round(0.4 / forward) * forward, 0.0, round(0.5 / forward) * forward,
                                 -round(0.5 / reverse) * reverse, 0.0, -round(0.4 / reverse) * reverse], rel=1e-12)
