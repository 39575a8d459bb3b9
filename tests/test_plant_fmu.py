"""AuvPlant.fmu through FMI: standard conformance, physics invariants, integration accuracy, bad input."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.fmu import FmuError, FmuInstance
from plant.auv import Auv, Payload, ScenarioPhysics
from plant.dynamics import J, Rzyx, Tzyx, kinetic_energy, potential_energy
from plant.parameters import VEHICLE_PARAMETERS, Vehicle, load_vehicle
from plant.sensors import Sensors

from .conftest import simulate

ETA = [f"eta.{n}" for n in ("x", "y", "z", "phi", "theta", "psi")]
NU = [f"nu.{n}" for n in ("u", "v", "w", "p", "q", "r")]
QUIET = {"noise": False}


def neutral() -> dict:
    """Parameters for a neutrally buoyant Leonard (B = W) with no sensor noise."""
    return {**QUIET, "B": 28.0 * 9.81}


def vehicle_of(params: dict) -> Vehicle:
    return Vehicle(**{n: params[n] for n in VEHICLE_PARAMETERS})


def test_validate_fmu_reports_nothing(fmus):
    assert validate_fmu(str(fmus["AuvPlant"])) == []


def test_heave_terminal_velocity_is_the_damping_root_of_net_buoyancy(fmus):
    log = simulate(fmus["AuvPlant"], QUIET, steps=300, outputs=["nu.w", "eta.phi", "eta.theta"])
    p = log["parameters"]
    net = p["B"] - p["m"] * p["g"]  # > 0: the vehicle rises (w < 0 in NED)
    a, b = -p["Zww"], -p["Zw"]  # a w^2 + b w = net for the speed |w|
    speed = (-b + math.sqrt(b * b + 4 * a * net)) / (2 * a)
    print(f"terminal heave velocity {log['nu.w'][-1]:.9f} m/s, analytic {-speed:.9f} m/s")
    assert log["nu.w"][-1] == pytest.approx(-speed, rel=1e-9)
    assert np.max(np.abs(log["eta.phi"])) < 1e-12 and np.max(np.abs(log["eta.theta"])) < 1e-12


def test_yaw_rate_under_constant_moment_reaches_damping_balance(fmus):
    tau_n = 0.8
    log = simulate(fmus["AuvPlant"], neutral(), steps=600, inputs={"tau.N": tau_n}, outputs=["nu.r"])
    p = log["parameters"]
    a, b = -p["Nrr"], -p["Nr"]
    r = (-b + math.sqrt(b * b + 4 * a * tau_n)) / (2 * a)
    print(f"steady yaw rate {log['nu.r'][-1]:.9f} rad/s, analytic {r:.9f} rad/s")
    assert log["nu.r"][-1] == pytest.approx(r, rel=1e-6)


def test_roll_and_pitch_return_upright_with_damped_oscillation(fmus):
    params = {**neutral(), "eta0.phi": 0.3, "eta0.theta": -0.2}
    log = simulate(fmus["AuvPlant"], params, steps=800, outputs=["eta.phi", "eta.theta"])
    for angle in ("eta.phi", "eta.theta"):
        x = log[angle]
        assert abs(x[-1]) < 1e-3
        peaks = [abs(x[i]) for i in range(1, len(x) - 1) if abs(x[i]) >= abs(x[i - 1]) and abs(x[i]) > abs(x[i + 1])]
        assert len(peaks) >= 2 and all(b < a for a, b in zip(peaks, peaks[1:])), f"{angle} peaks {peaks[:6]}"
        print(f"{angle}: first peaks {np.round(peaks[:4], 4)} rad, final {x[-1]:.2e} rad")


def test_neutral_vehicle_at_rest_stays_at_rest(fmus):
    log = simulate(fmus["AuvPlant"], neutral(), steps=200, outputs=ETA + NU)
    worst = max(np.max(np.abs(log[n])) for n in ETA + NU)
    print(f"largest drift from rest after 10 s: {worst:.1e}")
    assert worst <= 1e-12


@settings(max_examples=12, deadline=None)
@given(
    nu0=st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6),
    angles=st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
)
def test_mechanical_energy_never_increases_without_input(fmus, nu0, angles):
    params = {**QUIET, **{f"nu0.{n}": x for n, x in zip("uvwpqr", nu0)},
              **{f"eta0.{n}": x for n, x in zip(("phi", "theta", "psi"), angles)}}
    log = simulate(fmus["AuvPlant"], params, steps=60, outputs=ETA + NU)
    v = vehicle_of(log["parameters"])
    eta = np.array([log[n] for n in ETA]).T
    nu = np.array([log[n] for n in NU]).T
    energy = np.array([kinetic_energy(v, n) + potential_energy(v, e) for e, n in zip(eta, nu)])
    increase = np.max(np.diff(energy))
    assert increase <= 1e-9 * max(1.0, abs(energy[0])), f"energy rose by {increase:.3e} J"


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.floats(-10.0, 10.0))
def test_rotation_round_trip_and_euler_rate_inverse(phi, theta, psi):
    R = Rzyx(phi, theta, psi)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    c, s = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    Ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    Rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-12)
    # Euler rates back to body rates: omega = T^-1 eta2_dot, with the closed form of T^-1.
    T_inv = np.array([[1, 0, -s(theta)], [0, c(phi), c(theta) * s(phi)], [0, -s(phi), c(theta) * c(phi)]])
    np.testing.assert_allclose(T_inv @ Tzyx(phi, theta), np.eye(3), atol=1e-9)
    eta = np.array([0, 0, 0, phi, theta, psi])
    np.testing.assert_allclose(J(eta)[:3, :3], R)


def test_surge_moves_along_the_heading_in_ned(fmus):
    psi = 0.7
    params = {**neutral(), "eta0.psi": psi, "nu0.u": 0.2}
    log = simulate(fmus["AuvPlant"], params, steps=4, outputs=["eta.x", "eta.y"])
    direction = np.array([log["eta.x"][-1], log["eta.y"][-1]])
    np.testing.assert_allclose(direction / np.linalg.norm(direction), [math.cos(psi), math.sin(psi)], atol=1e-9)


def test_payload_pulls_exactly_while_it_hangs_above_the_floor(fmus):
    params = {**neutral(), "payload.m": 0.335, "rope.L": 0.6, "floor.z": 2.0, "eta0.z": 1.0}
    # push down, then up: the payload lands, rests, and lifts off again
    with FmuInstance(fmus["AuvPlant"], "payload", params) as fmu:
        rows = []
        for k in range(600):
            fmu.set(["tau.Z"], [12.0 if k < 300 else -12.0])
            fmu.do_step(0.05)
            rows.append(fmu.get(["rope.T", "payload.depth", "eta.z"]))
    tension, depth, z = np.array(rows).T
    wet = 0.335 * 9.81 * (1 - 1000 / 7850)
    expected = np.where(depth < 2.0, wet, 0.0)
    np.testing.assert_array_equal(tension, expected)
    np.testing.assert_allclose(depth, z + 0.6)
    assert (tension == 0).any() and (tension > 0).any() and tension[-1] > 0, "it must land and lift off"
    print(f"rope tension {wet:.4f} N while hanging; rested on the floor for {np.sum(tension == 0) * 0.05:.2f} s")


def test_actuator_limits_saturate_the_applied_force(fmus):
    log = simulate(fmus["AuvPlant"], QUIET, steps=2, inputs={"tau.Z": 1e4, "tau.N": -1e4},
                   outputs=["tau_applied.Z", "tau_applied.N"])
    p = log["parameters"]
    assert log["tau_applied.Z"][-1] == p["tau_max.Z"] and log["tau_applied.N"][-1] == -p["tau_max.N"]


def test_rk4_converges_at_fourth_order(fmus):
    base = {**QUIET, "nu0.u": 0.3, "nu0.v": -0.1, "nu0.p": 0.2, "nu0.r": 0.3, "eta0.theta": 0.2}
    inputs = {"tau.X": 15.0, "tau.Y": 5.0, "tau.Z": -8.0, "tau.N": 1.0, "tau.K": 0.3}

    def final(h):
        log = simulate(fmus["AuvPlant"], {**base, "h": h}, steps=200, inputs=inputs, outputs=ETA + NU)
        return np.array([log[n][-1] for n in ETA + NU])

    hs = [0.05, 0.025, 0.0125]
    reference = final(0.05 / 16)
    errors = [np.max(np.abs(final(h) - reference)) for h in hs]
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    print(f"10 s trajectory, max state error at h = {hs}: {[f'{e:.2e}' for e in errors]}, orders {np.round(orders, 2)}")
    assert min(orders) > 3.5
    # the default h = 0.01 s against half of it: the stated tolerance
    diff = np.max(np.abs(final(0.01) - final(0.005)))
    print(f"halving the default 10 ms sub-step changes the 10 s state by {diff:.2e}")
    assert diff < 1e-6


def test_two_instances_do_not_share_state(fmus):
    alone = {k: simulate(fmus["AuvPlant"], QUIET, steps=40, inputs={"tau.Z": k}, outputs=["eta.z"])["eta.z"]
             for k in (0.0, 20.0)}
    with FmuInstance(fmus["AuvPlant"], "a", QUIET) as a, FmuInstance(fmus["AuvPlant"], "b", QUIET) as b:
        a.set(["tau.Z"], [0.0])
        b.set(["tau.Z"], [20.0])
        za, zb = [a.get(["eta.z"])[0]], [b.get(["eta.z"])[0]]
        for _ in range(40):
            a.do_step(0.05)
            b.do_step(0.05)
            za.append(a.get(["eta.z"])[0])
            zb.append(b.get(["eta.z"])[0])
    np.testing.assert_array_equal(za, alone[0.0])
    np.testing.assert_array_equal(zb, alone[20.0])


def test_sensor_noise_is_seeded_switchable_and_sized(fmus):
    outs = ["y.z", "eta.z", "y.psi", "eta.psi"]
    one = simulate(fmus["AuvPlant"], {"seed": 3}, steps=400, outputs=outs)
    again = simulate(fmus["AuvPlant"], {"seed": 3}, steps=400, outputs=outs)
    other = simulate(fmus["AuvPlant"], {"seed": 4}, steps=400, outputs=outs)
    off = simulate(fmus["AuvPlant"], {"noise": False}, steps=20, outputs=outs)
    np.testing.assert_array_equal(one["y.z"], again["y.z"])
    assert not np.array_equal(one["y.z"], other["y.z"])
    np.testing.assert_array_equal(off["y.z"], off["eta.z"])
    p = one["parameters"]
    for y, true, sigma in (("y.z", "eta.z", "sigma.z"), ("y.psi", "eta.psi", "sigma.psi")):
        measured = np.std(one[y] - one[true])
        assert measured == pytest.approx(p[sigma], rel=0.15), f"{y}: std {measured} against {p[sigma]}"


@pytest.mark.parametrize(
    "name, value",
    [("m", -1.0), ("Iz", 0.0), ("Zw", 3.0), ("Nrr", 0.5), ("h", 0.0), ("h", -0.01), ("B", math.nan),
     ("tau_max.Z", 0.0), ("extra_damping.N", -2.0), ("eta0.theta", math.pi / 2), ("payload.m", -0.3)],
)
def test_bad_parameters_fail_with_a_message_naming_them(fmus, name, value):
    with pytest.raises(FmuError) as err:
        FmuInstance(fmus["AuvPlant"], "bad", {name: value})
    text = str(err.value)
    assert "exitInitializationMode" in text
    assert name in text or "Euler singularity" in text, text
    print(text)


def test_non_positive_definite_mass_matrix_is_refused(fmus):
    with pytest.raises(FmuError, match="not positive definite"):
        FmuInstance(fmus["AuvPlant"], "bad", {"Ix": 0.01, "zG": 0.5})


@pytest.mark.parametrize("name", ["tau.Z", "w.N"])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_inputs_are_refused_and_the_instance_still_frees(fmus, name, value):
    fmu = FmuInstance(fmus["AuvPlant"], "nan", QUIET)
    fmu.set([name], [value])
    with pytest.raises(FmuError, match=name.replace(".", r"\.")):
        fmu.do_step(0.05)
    with pytest.raises(FmuError, match="refusing to step"):
        fmu.do_step(0.05)
    fmu.close()
    # the host process is unharmed: a new instance runs
    assert simulate(fmus["AuvPlant"], QUIET, steps=2)["eta.z"].shape == (3,)


def test_pitch_reaching_ninety_degrees_is_an_error_not_garbage(fmus):
    # CG above CB: the vehicle is unstable in pitch and tips over from a small tilt
    params = {**neutral(), "zG": -0.05, "zB": 0.05, "eta0.theta": 0.3}
    with pytest.raises(FmuError, match="Euler singularity") as err:
        simulate(fmus["AuvPlant"], params, steps=400, outputs=["eta.theta"])
    print(err.value)
    assert re.search(r"pitch theta = -?(89|90)\.\d{3} deg reached the Euler singularity at \+-90 deg \(Assumption "
                     r"1\); the attitude cannot be propagated", str(err.value)), str(err.value)


def test_the_integrated_state_stays_plain_floats():
    """One numpy scalar among the model's constants turns every state variable into one, and the
    plant then runs at numpy's per-operation speed (about 3x slower) with the same numbers."""
    from plant.auv import Auv, ScenarioPhysics
    from plant.parameters import load_vehicle

    auv = Auv(load_vehicle("leonard"), ScenarioPhysics(floater_B=9.0, extra_damping=(0.2,) * 6), nu0=(0.1,) * 6)
    auv.step(0.05, np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]), np.ones(6))
    assert {type(a) for a in auv.x + auv.tau_applied + auv.measure()} == {float}


@settings(max_examples=150, deadline=None)
@given(
    state=st.lists(st.floats(-1.0, 1.0), min_size=12, max_size=12),
    force=st.lists(st.floats(-50.0, 50.0), min_size=6, max_size=6),
    offsets=st.lists(st.floats(-0.03, 0.03), min_size=6, max_size=6),
    hanging=st.booleans(),
)
def test_the_fast_scalar_rhs_equals_the_matrix_model(state, force, offsets, hanging):
    """plant/auv.py integrates a scalar form of plant/dynamics.py's matrices; they must agree."""
    from plant.auv import Payload, compile_model
    from plant.dynamics import damping, m2c, mass_matrix, restoring
    from plant.parameters import load_vehicle

    v = load_vehicle("leonard").with_values(
        **dict(zip(("xG", "yG", "zG", "xB", "yB", "zB"), offsets)), Ixy=0.01, Iyz=-0.005)
    scale = np.array([1.0, 1.3, 1.2, 1.0, 1.0, 1.9])
    payload = Payload(m=0.335, r=(0.05, -0.02, 0.1), floor_z=10.0 if hanging else -10.0)
    tension = payload.wet_weight(v.g)
    B = v.B + 9.0
    x = np.array(state)
    eta, nu = x[:6], x[6:]
    derivatives, advance = compile_model(v, B, scale, payload, tension)
    fast = derivatives(list(x), list(force))
    R = Rzyx(*eta[3:])
    f_pay = R.T @ np.array([0.0, 0.0, tension]) if hanging else np.zeros(3)
    tau_pay = np.concatenate([f_pay, np.cross(payload.r, f_pay)])
    M = mass_matrix(v)
    rhs = np.array(force) + tau_pay - m2c(M, nu) @ nu - damping(v, nu, scale) @ nu - restoring(v, eta, B)
    reference = np.concatenate([J(eta) @ nu, np.linalg.solve(M, rhs)])
    np.testing.assert_allclose(fast, reference, rtol=1e-10, atol=1e-10)

    # the inlined integrator is the textbook RK4 on those derivatives, to the last bit
    h, state = 0.01, list(x)
    for _ in range(3):
        k1 = derivatives(state, force)
        k2 = derivatives([a + 0.5 * h * b for a, b in zip(state, k1)], force)
        k3 = derivatives([a + 0.5 * h * b for a, b in zip(state, k2)], force)
        k4 = derivatives([a + h * b for a, b in zip(state, k3)], force)
        state = [a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(state, k1, k2, k3, k4)]
    assert advance(list(x), force, 3, h) == state


@settings(max_examples=200, deadline=None)
@given(entries=st.lists(st.floats(-3.0, 3.0).map(lambda x: round(x * 2) / 2), min_size=16, max_size=16))
def test_the_plain_python_inverse_and_definiteness_check_agree_with_numpy(entries):
    """plant/inertia.py inverts the mass matrix and checks it in plain Python; numpy is the reference.
    Entries on a grid of halves give exact ones, zeros and pivots that need row swaps."""
    from plant.inertia import cholesky_failure, inverse

    A = np.array(entries).reshape(4, 4)
    if abs(np.linalg.det(A)) > 1e-6:
        np.testing.assert_allclose(inverse(A.tolist()), np.linalg.inv(A), rtol=1e-9, atol=1e-9)
    for S in (A @ A.T + np.diag([0.0, 0.5, 0.0, 1.0]), A + A.T):  # definite or not, symmetric
        smallest = np.linalg.eigvalsh(S).min()
        if abs(smallest) > 1e-9:  # clear of the boundary, where round-off decides
            assert (cholesky_failure(S.tolist()) is None) == (smallest > 0)


def test_the_definiteness_check_and_the_inverse_name_what_fails():
    from plant.inertia import cholesky_failure, inverse

    assert cholesky_failure([[0.0, 0.0], [0.0, 1.0]]) == (0, 0.0)  # a zero pivot is not definite
    assert cholesky_failure([[1.0, 2.0], [2.0, 1.0]]) == (1, -3.0)
    with pytest.raises(ZeroDivisionError, match="^the matrix is singular$"):
        inverse([[1.0, 2.0], [2.0, 4.0]])


@pytest.mark.parametrize("make, message", [
    (lambda: Payload(m=-1.0).validate(), "parameter payload.m = -1.0 must be >= 0"),
    (lambda: Payload(m=1.0, rho=0.0).validate(), "parameter payload.rho = 0.0 must be > 0"),
    (lambda: Payload(L=-0.1).validate(), "parameter rope.L = -0.1 must be >= 0"),
    (lambda: Payload(rho_water=0.0).validate(), "parameter rho_water = 0.0 must be > 0"),
    (lambda: Payload(floor_z=math.inf).validate(), "floor.z = inf is not a finite number"),
    (lambda: Payload(r=(math.nan, 0.0, 0.0)).validate(), "payload.x = nan is not a finite number"),
    (lambda: Payload(r=(0.0, math.nan, 0.0)).validate(), "payload.y = nan is not a finite number"),
    (lambda: Payload(r=(0.0, 0.0, -math.inf)).validate(), "payload.z = -inf is not a finite number"),
    (lambda: ScenarioPhysics(floater_B=math.nan).validate(), "floater.B = nan is not a finite number"),
    (lambda: ScenarioPhysics(extra_damping=(0, 0, 0, -1.0, 0, 0)).validate(),
     "parameter extra_damping.K = -1.0 must be > -1 (damping may not turn negative)"),
    (lambda: ScenarioPhysics(tau_max=(1, 1, 1, 1, 0.0, 1)).validate(), "parameter tau_max.M = 0.0 must be > 0"),
    (lambda: Sensors(sigma=(0.0,) * 11 + (-0.1,)).validate(), "parameter sigma.r = -0.1 must be >= 0"),
    (lambda: Sensors(resolution=(0.0,) * 5 + (math.inf,) + (0.0,) * 6).validate(),
     "parameter resolution.psi = inf must be >= 0"),
    (lambda: Sensors(heave_tau=-0.1).validate(), "parameter heave.tau = -0.1 must be >= 0"),
    (lambda: Auv(load_vehicle("leonard")).step(0.0, [0.0] * 6, [0.0] * 6), "communication step 0.0 must be > 0"),
    (lambda: Auv(load_vehicle("leonard")).step(math.inf, [0.0] * 6, [0.0] * 6), "communication step inf must be > 0"),
])
def test_the_plants_scenario_and_sensor_parameters_are_refused_with_their_value(make, message):
    with pytest.raises(ValueError) as err:
        make()
    assert str(err.value) == message


def test_the_plants_parameters_just_inside_their_bounds_are_accepted():
    assert Payload(m=0.0, L=0.0, rho=1e-9, rho_water=1e-9).validate()
    assert ScenarioPhysics(extra_damping=(-0.99,) * 6, tau_max=(1e-9,) * 6).validate()
    assert Sensors(sigma=(0.0,) * 12, resolution=(0.0,) * 12, heave_tau=0.0).validate()
