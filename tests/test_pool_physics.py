"""What a real pool adds to the plant, pinned by first principles through the FMUs: a trim error in the
net buoyancy, a loop latency of whole samples, a tether; and the observer told the actuators' lag."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.master import run_system
from cosim.observer import analyse
from cosim.scenario import build_system, load_scenario
from plant.parameters import parameter_set

from .conftest import simulate

LEONARD = parameter_set("leonard")
NEUTRAL = {"noise": False, "B": 28.0 * 9.81, "xG": 0.0, "yG": 0.0, "zG": 0.0, "xB": 0.0, "yB": 0.0, "zB": 0.0,
           "Ixz": 0.0, **{f"tau_max.{f}": 1e3 for f in "XYZKMN"}}  # B = W, a diagonal mass matrix: rest is rest
HOLD = {"z.n": 1, "z.p1": 1.0, "psi.n": 1, "psi.p1": 0.0}  # the references held: a steady state to reach


def _run(fmus, scenario, law, plant=None, controller=None, trajectory=None, stop=30.0, algorithm="gauss-seidel"):
    scenario = load_scenario(scenario)
    scenario.stop_time = stop
    overrides = {"plant": plant or {}, "controller": controller or {}, "trajectory": trajectory or {}}
    system = build_system(scenario, law, fmus["AuvPlant"].parent, overrides=overrides, algorithm=algorithm)
    result = run_system(system)
    return analyse(result.data, system)


@pytest.mark.parametrize("dB", [-2.0, 1.5])
def test_a_net_buoyancy_error_leaves_pd_a_steady_depth_error_of_dB_over_Kp(fmus, dB):
    """The controller's nominal model knows the vehicle's B, not the trim error dB (at the CB, as a
    floater): at rest PD's -Kp e balances it, so e = -dB / Kp (more buoyant: shallower, NED z down)."""
    data = _run(fmus, "s1_nominal", "PD", plant={"noise": False, "eta0.z": 1.0, "trim.B": dB}, trajectory=HOLD)
    Kp = 120.0  # the controller's default Kp.z
    e = data["plant.eta.z"][-1] - 1.0
    print(f"trim.B = {dB:+} N: steady depth error {e * 1e3:+.4f} mm, -dB/Kp = {-dB / Kp * 1e3:+.4f} mm")
    assert e == pytest.approx(-dB / Kp, rel=1e-4)


@pytest.mark.parametrize("k", [1, 3])
def test_a_measurement_latency_of_k_samples_delays_every_measured_output_by_exactly_k_steps(fmus, k):
    outputs = ["y.z", "y.psi", "y.w", "y.r", "eta.z"]
    force = {"tau.Z": 4.0, "tau.N": 0.3}
    plain = simulate(fmus["AuvPlant"], {"seed": 5}, steps=40, inputs=force, outputs=outputs)
    late = simulate(fmus["AuvPlant"], {"seed": 5, "latency.measurement": k}, steps=40, inputs=force,
                    outputs=outputs)
    np.testing.assert_array_equal(late["eta.z"], plain["eta.z"])  # the vehicle itself is not delayed
    for name in outputs[:-1]:
        assert np.array_equal(late[name][k:], plain[name][:-k]), name  # noise and all, k steps late
        assert np.all(late[name][:k] == plain[name][0]), name  # before that, the first reading
        assert not np.array_equal(late[name], plain[name])
    print(f"latency {k}: every y.* of step n is step n-{k}'s")


def test_a_command_latency_of_k_samples_shifts_the_vehicles_whole_response_by_k_steps(fmus):
    """From rest with B = W nothing moves until the command arrives: the response is the undelayed one,
    k steps later, bit for bit; tau_applied shows the command arriving."""
    k, outputs = 2, ["eta.z", "nu.w", "eta.psi", "tau_applied.Z"]
    force = {"tau.Z": 4.0, "tau.N": 0.3}
    plain = simulate(fmus["AuvPlant"], NEUTRAL, steps=30, inputs=force, outputs=outputs)
    late = simulate(fmus["AuvPlant"], {**NEUTRAL, "latency.command": k}, steps=30, inputs=force, outputs=outputs)
    for name in outputs:
        assert np.array_equal(late[name][k:], plain[name][:-k]), name
    assert late["tau_applied.Z"][1:k + 1].tolist() == [0.0] * k and late["tau_applied.Z"][k + 1] == 4.0


def test_a_tether_hanging_L_metres_pulls_the_vehicle_down_by_its_weight_w_L(fmus):
    """At rest with B = W, attached at the origin at depth L: the first heave acceleration is
    w L / (m - Z_wdot) (the damping's bend of v(t) as in test_first_principles)."""
    w, L, dt = 0.2, 1.5, 1e-3
    log = simulate(fmus["AuvPlant"], {**NEUTRAL, "h": 1e-4, "eta0.z": L, "tether.w": w}, steps=1, dt=dt,
                   outputs=["nu.w"])
    mass = LEONARD["m"] - LEONARD["Zwdot"]
    expected = w * L / mass * dt * (1.0 - dt * -LEONARD["Zw"] / (2.0 * mass))
    print(f"heave velocity after {dt} s: {log['nu.w'][-1]:.9e} m/s, w L / (m - Zwdot) gives {expected:.9e}")
    assert log["nu.w"][-1] == pytest.approx(expected, rel=1e-6)


def test_a_tether_drags_the_vehicle_by_half_rho_Cd_d_L_v_squared_over_three(fmus):
    """Moving at u, the hanging part's speed grows linearly from the still top: 0.5 rho Cd d L u^2 / 3;
    the difference of the first surge decelerations with and without the tether is that over m - X_udot.
    Attached above the origin, the aft drag also pitches the nose up (r x F: M = r_z F_x > 0)."""
    u, L, d, Cd, dt = 0.1, 1.2, 0.008, 1.2, 1e-3
    base = {**NEUTRAL, "h": 1e-4, "eta0.z": L, "nu0.u": u}
    free = simulate(fmus["AuvPlant"], base, steps=1, dt=dt, outputs=["nu.u", "nu.q"])
    tethered = simulate(fmus["AuvPlant"], {**base, "tether.d": d, "tether.Cd": Cd, "tether.z": -0.2,
                                           "eta0.z": L + 0.2}, steps=1, dt=dt, outputs=["nu.u", "nu.q"])
    drag = 0.5 * 1000.0 * Cd * d * L * u * u / 3.0
    expected = -drag / (LEONARD["m"] - LEONARD["Xudot"]) * dt
    got = tethered["nu.u"][-1] - free["nu.u"][-1]
    print(f"drag {drag * 1e3:.3f} mN: surge velocity change {got:.6e} m/s, expected {expected:.6e}")
    assert got == pytest.approx(expected, rel=1e-3)
    assert tethered["nu.q"][-1] > 0.0 == free["nu.q"][-1]


def test_a_tether_pulling_sideways_from_behind_the_yaw_axis_sways_and_turns_the_vehicle(fmus):
    """At rest, heading 0, attached at x = -0.35 m on the yaw axis' level, a pull P towards +y (bearing pi/2):
    body force (0, P, 0) and moment r x F = (0, 0, x P), so the first sway acceleration is P / (m - Y_vdot) and
    the first yaw acceleration x P / (Iz - N_rdot) < 0 (the tail goes to +y, the nose turns to -y)."""
    P, x, dt = 0.4, -0.35, 1e-3
    log = simulate(fmus["AuvPlant"], {**NEUTRAL, "h": 1e-4, "eta0.z": 1.0, "tether.pull": P, "tether.bearing":
                                      np.pi / 2, "tether.x": x}, steps=1, dt=dt, outputs=["nu.v", "nu.r", "nu.u"])
    sway, yaw = LEONARD["m"] - LEONARD["Yvdot"], LEONARD["Iz"] - LEONARD["Nrdot"]
    print(f"after {dt} s: v {log['nu.v'][-1]:.6e} m/s (P dt / (m - Yvdot) {P * dt / sway:.6e}), r "
          f"{log['nu.r'][-1]:.6e} rad/s (x P dt / (Iz - Nrdot) {x * P * dt / yaw:.6e})")
    assert log["nu.v"][-1] == pytest.approx(P / sway * dt, rel=2e-3)
    assert log["nu.r"][-1] == pytest.approx(x * P / yaw * dt, rel=2e-2)
    assert abs(log["nu.u"][-1]) < 1e-3 * abs(log["nu.v"][-1])  # nothing along the body: the pull is across it


angles = st.floats(-3.0, 3.0)
small = st.floats(-0.5, 0.5)


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.floats(-0.5, 3.0), angles, st.floats(-1.2, 1.2), angles), st.tuples(*[small] * 6),
       st.tuples(*[small] * 3), st.floats(-0.3, 0.3), st.floats(0.0, 0.02), st.floats(0.0, 1.0), angles)
def test_the_tethers_force_is_its_weight_and_drag_at_the_attachment_carried_into_the_body_frame(pose, nu, r, w, d,
                                                                                               pull, bearing):
    """Against the matrix form at any attitude, attachment and velocity: hanging length L = the
    attachment's depth (0 above the surface); earth force (P cos b - k v_x, P sin b - k v_y, w L) with
    k = 0.5 rho Cd d L |v_h| / 3 from the attachment's earth velocity R (v + omega x r) and the pull P towards
    bearing b; body force R^T F; moment r x (R^T F)."""
    from plant.dynamics import Rzyx
    from plant.tether import Tether

    z, phi, theta, psi = pose
    R = Rzyx(phi, theta, psi)
    r = np.array(r)
    L = max(0.0, z + (R @ r)[2])
    v = R @ (np.array(nu[:3]) + np.cross(nu[3:], r))
    k = 0.5 * 1000.0 * 1.2 * d * L / 3.0 * np.hypot(v[0], v[1])
    body = R.T @ np.array([pull * np.cos(bearing) - k * v[0], pull * np.sin(bearing) - k * v[1], w * L])
    expected = np.concatenate([body, np.cross(r, body)])
    got = Tether(w=w, d=d, Cd=1.2, r=tuple(r), pull=pull, bearing=bearing).force([0.0, 0.0, z, phi, theta, psi, *nu])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("bad, message", [
    ({"tether.d": -0.01}, "parameter tether.d = -0.01 must be >= 0"),
    ({"latency.command": -1}, "parameter latency.command = -1 must be a whole number of samples from 0 to 1000"),
    ({"latency.measurement": 1e9},
     "parameter latency.measurement = 1000000000 must be a whole number of samples from 0"),
    ({"trim.B": float("nan")}, "trim.B = nan is not a finite number"),
    ({"tether.w": float("nan")}, "parameter tether.w = nan is not a finite number"),
    ({"tether.Cd": -1.0}, "parameter tether.Cd = -1.0 must be >= 0"),
    ({"tether.pull": -0.2}, "parameter tether.pull = -0.2 must be >= 0"),
    ({"tether.bearing": float("inf")}, "parameter tether.bearing = inf is not a finite number"),
    *[({f"tether.{a}": float("inf")}, f"parameter tether.{a} = inf is not a finite number") for a in "xyz"],
])
def test_bad_pool_parameters_are_refused_by_name(fmus, bad, message):
    from cosim.fmu import FmuError, FmuInstance

    with pytest.raises(FmuError) as err:
        FmuInstance(fmus["AuvPlant"], "bad", bad).close()
    assert message in str(err.value)


def _lagging_thrusters(told: float) -> tuple[dict, dict]:
    plant = {"noise": False, "thrusters": 1, "thruster.deadband": 0.0, "thruster.levels": 1_000_000,
             "thruster.tau": 0.1, "trim.B": 5.0}
    return plant, {"actuator.tau": told}


def test_the_observer_told_the_actuators_lag_estimates_a_constant_disturbance_behind_it_within_its_band(fmus):
    """Thrusters with a 0.1 s lag (no dead band, fine levels) and an unknown 5 N of buoyancy, the paper's
    references: told the lag, the observer's error after its first second stays within one sample's
    sliding band h K2/2 and well below the error of the observer that is not told."""
    errors = {}
    for told in (0.1, 0.0):
        plant, controller = _lagging_thrusters(told)
        data = _run(fmus, "s1_nominal", "RPD", plant=plant, controller=controller, stop=40.0)
        after = data["time"] > 1.0
        errors[told] = np.abs(data["observer.error.z"][after])
        errors[told] = errors[told][np.isfinite(errors[told])]
    band = 0.05 * 4.0 / 2.0  # h K2/2 with the default K2.z = 4 L, L = 1
    print(f"max |d_hat - d| in depth: told {errors[0.1].max():.4f}, not told {errors[0.0].max():.4f} m/s2; "
          f"RMS {np.sqrt(np.mean(errors[0.1] ** 2)):.4f} against {np.sqrt(np.mean(errors[0.0] ** 2)):.4f}")
    assert errors[0.1].max() <= band
    assert np.sqrt(np.mean(errors[0.1] ** 2)) < 0.2 * np.sqrt(np.mean(errors[0.0] ** 2))


def test_an_actuator_lag_the_controller_is_told_must_be_a_time(fmus):
    from cosim.fmu import FmuError, FmuInstance

    with pytest.raises(FmuError) as err:
        FmuInstance(fmus["StaController"], "bad", {"actuator.tau": -0.1}).close()
    assert "parameter actuator.tau = -0.1 must be >= 0 s (0: no lag)" in str(err.value)
