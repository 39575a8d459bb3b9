"""Physics pinned by first principles, not by recorded outputs: what a wrong constant cannot pass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.fmu import FmuInstance
from cosim.libcosim import run_with_libcosim
from cosim.master import run_system
from cosim.scenario import build_system, load_scenario, write_system
from cosim.ssp import read_ssd
from plant.kinematics import wrap_angle
from plant.parameters import parameter_set

from .conftest import simulate

LEONARD = parameter_set("leonard")
# no CG offset and no product of inertia: the mass matrix is diagonal, each DOF its own mass
DIAGONAL = {"noise": False, "B": 28.0 * 9.81, "xG": 0.0, "yG": 0.0, "zG": 0.0, "xB": 0.0, "yB": 0.0, "zB": 0.0,
            "Ixz": 0.0, **{f"tau_max.{f}": 1e3 for f in "XYZKMN"}}
DOFS = [("X", "u", "m", "Xudot", "Xu"), ("Y", "v", "m", "Yvdot", "Yv"), ("Z", "w", "m", "Zwdot", "Zw"),
        ("K", "p", "Ix", "Kpdot", "Kp"), ("M", "q", "Iy", "Mqdot", "Mq"), ("N", "r", "Iz", "Nrdot", "Nr")]


@pytest.mark.parametrize("force, velocity, rigid, added, damping", DOFS)
def test_the_first_acceleration_under_a_step_force_is_force_over_mass_with_added_mass(fmus, force, velocity, rigid,
                                                                                     added, damping):
    F, dt = 3.0, 1e-3
    log = simulate(fmus["AuvPlant"], {**DIAGONAL, "h": 1e-4}, steps=1, dt=dt, inputs={f"tau.{force}": F},
                   outputs=[f"nu.{velocity}"])
    mass = LEONARD[rigid] - LEONARD[added]  # eq. 41-42: M_RB + M_A, SNAME signs
    # from rest, linear damping bends v(t) = a t (1 - t / (2 tau)) with tau = mass / -damping
    expected = F / mass * dt * (1.0 - dt * -LEONARD[damping] / (2.0 * mass))
    print(f"{velocity}: {log[f'nu.{velocity}'][-1]:.9e} after {dt} s, F / (m - {added}) gives {expected:.9e}")
    assert log[f"nu.{velocity}"][-1] == pytest.approx(expected, rel=1e-5)


def test_the_restoring_moment_at_a_known_roll_rights_the_vehicle_by_the_metacentric_moment(fmus):
    """A CB 2 cm above the CG (zB = -0.02) and a roll of 0.3 rad: g_K = -zB B sin(phi) (Fossen 4.6)."""
    phi, zB, dt = 0.3, -0.02, 1e-3
    log = simulate(fmus["AuvPlant"], {**DIAGONAL, "zB": zB, "eta0.phi": phi, "h": 1e-4}, steps=1, dt=dt,
                   outputs=["nu.p"])
    moment = zB * LEONARD["m"] * 9.81 * math.sin(phi)  # -g_K: the buoyancy above the CG pulls upright
    inertia = LEONARD["Ix"] - LEONARD["Kpdot"]
    expected = moment / inertia * dt * (1.0 - dt * -LEONARD["Kp"] / (2.0 * inertia))  # as above, damped
    print(f"roll rate after {dt} s: {log['nu.p'][-1]:.6e} rad/s, expected {expected:.6e}")
    assert log["nu.p"][-1] == pytest.approx(expected, rel=1e-5) and expected < 0


@pytest.mark.parametrize("offset, hangs", [(-1e-9, True), (0.0, False), (1e-9, False)])
def test_the_rope_pulls_only_while_the_payload_is_above_the_floor(fmus, offset, hangs):
    floor, rope = 2.0, 0.6
    params = {"payload.m": 0.335, "payload.rho": 7850.0, "rope.L": rope, "floor.z": floor, "eta0.z": floor - rope
              + offset, "noise": False}
    with FmuInstance(fmus["AuvPlant"], "rope", params) as p:
        depth, tension = p.get(["payload.depth", "rope.T"])
    wet = 0.335 * 9.81 * (1.0 - 1000.0 / 7850.0)
    print(f"payload {depth - floor:+.1e} m from the floor: tension {tension:.6f} N")
    assert depth == pytest.approx(floor + offset, abs=1e-15)
    assert tension == (pytest.approx(wet, rel=1e-12) if hangs else 0.0)


def test_a_scaled_connection_is_applied_by_our_reader_master_and_libcosim(fmus, tmp_path):
    """controller.tau.Z -> plant.tau.Z with factor 2 and offset 0.5, through the SSD writer and reader."""
    fmu_dir = fmus["AuvPlant"].parent
    sc = load_scenario("s1_nominal")
    sc.stop_time = 5.0
    system = build_system(sc, "PD", fmu_dir, overrides={"plant": {"noise": False}})
    [con] = [c for c in system.connections if (c.end_element, c.end_connector) == ("plant", "tau.Z")]
    con.factor, con.offset = 2.0, 0.5
    ssd = write_system(system, tmp_path / "scaled.ssd")
    [back] = [c for c in read_ssd(ssd).connections if c.end_connector == "tau.Z"]
    assert (back.factor, back.offset) == (2.0, 0.5)
    ours = run_system(read_ssd(ssd), "jacobi").data
    theirs = run_with_libcosim(ssd, 5.0)
    for name, d in (("ours", ours), ("libcosim", theirs)):
        sent, applied = d["controller.tau.Z"][: len(d) - 1], d["plant.tau_applied.Z"][1:]
        assert np.array_equal(applied, 2.0 * sent + 0.5), name  # Jacobi: the command of the row before
    print(f"applied heave force = 2 x command + 0.5 N in both engines over {len(ours)} rows")


def test_a_wrapped_and_an_unwrapped_heading_give_the_same_controller_outputs(fmus):
    """The heading crosses +-pi: a plant that wraps it and one that does not must look the same."""
    names = [f"eta.{d}" for d in ("x", "y", "z", "phi", "theta", "psi")]
    outputs = [f"tau.{f}" for f in "XYZKMN"] + [f"d_hat.{d}" for d in ("z", "psi")] + ["sigma_hat.psi"]
    logs = []
    for wrap in (False, True):
        rows = []
        with FmuInstance(fmus["StaController"], f"seam_{wrap}", {"law": 2, "delay": 0}) as c:
            for k in range(120):
                psi = 3.0 + 0.004 * k  # passes pi at k = 35
                c.set(names + ["nu.r", "eta_d.psi"], [0, 0, 0.5, 0, 0, wrap_angle(psi) if wrap else psi, 0.08,
                                                        wrap_angle(3.1) if wrap else 3.1])
                c.do_step(0.05)
                rows.append(c.get(outputs))
        logs.append(np.array(rows))
    plain, wrapped = logs
    assert np.sign(plain[:, 7]).tolist() == np.sign(wrapped[:, 7]).tolist()  # d_hat.psi keeps its sign
    np.testing.assert_allclose(wrapped, plain, rtol=1e-9, atol=1e-9)
    print(f"largest difference across the seam: {np.max(np.abs(wrapped - plain)):.1e}")


# -- the parameter files as data -----------------------------------------------------------------------
def test_a_parameter_set_is_every_number_of_its_file_flat(tmp_path):
    import json

    from plant.parameters import VEHICLE_DIR, load_vehicle, parameter_set

    data = json.loads((VEHICLE_DIR / "leonard.json").read_text())
    groups = ("parameters", "sensors", "actuators", "sensor_chain", "thrusters")
    expected = {n: float(e["value"]) for g in groups for n, e in data[g].items()}
    layout = data["thruster_geometry"]  # flattened as thruster.count and thruster<i>.x .. .ez
    expected["thruster.count"] = len(layout["positions"])
    for i, (r, e) in enumerate(zip(layout["positions"], layout["directions"]), 1):
        expected.update(zip([f"thruster{i}.{a}" for a in ("x", "y", "z", "ex", "ey", "ez")], map(float, r + e)))
    assert parameter_set("leonard") == expected and len(expected) > 60 and expected["thruster6.ez"] == 1.0
    assert load_vehicle("leonard").with_values(m=30.0, B=280.0).as_dict() == \
        {**load_vehicle("leonard").as_dict(), "m": 30.0, "B": 280.0}
    # a file with only the vehicle: the other groups are simply absent
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({"parameters": data["parameters"]}))
    assert parameter_set(bare) == {n: float(e["value"]) for n, e in data["parameters"].items()}
    odd = tmp_path / "odd.json"
    odd.write_text(json.dumps({"parameters": {**data["parameters"], "fins": {"value": 2}}}))
    with pytest.raises(ValueError) as err:
        load_vehicle(odd)
    assert str(err.value) == f"{odd}: unknown parameters ['fins'], missing parameters []"
    short = dict(data["parameters"])
    del short["Nrr"]
    odd.write_text(json.dumps({"parameters": short}))
    with pytest.raises(ValueError) as err:
        load_vehicle(odd)
    assert str(err.value) == f"{odd}: unknown parameters [], missing parameters ['Nrr']"
    known = ", ".join(sorted(p.stem for p in VEHICLE_DIR.glob("*.json")))
    with pytest.raises(FileNotFoundError) as err:
        parameter_set("nautilus")
    assert str(err.value) == f"no vehicle parameter set 'nautilus' (known: {known})" and "leonard" in known


def test_the_matrix_forms_take_the_vehicles_buoyancy_unless_told_another():
    from plant.dynamics import potential_energy, restoring
    from plant.parameters import load_vehicle

    v = load_vehicle("leonard")
    eta = np.array([0.0, 0.0, 0.5, 0.2, -0.1, 0.3])
    np.testing.assert_array_equal(restoring(v, eta), restoring(v, eta, B=v.B))
    assert potential_energy(v, eta) == potential_energy(v, eta, B=v.B)
    assert not np.array_equal(restoring(v, eta, B=v.B + 10.0), restoring(v, eta))
    assert potential_energy(v, eta, B=v.B + 10.0) != potential_energy(v, eta)


def test_the_restoring_forces_are_the_gradient_of_the_potential_energy_at_any_attitude():
    """g(eta) = J(eta)^T dU/deta: Fossen's restoring forces and moments in the body frame are the gradient of
    the gravity and buoyancy potential, mapped by the kinematics; at a tumbling attitude, with the CG and
    CB off every axis, so no roll, pitch or yaw term can hide."""
    from plant.dynamics import J, potential_energy, restoring
    from plant.parameters import load_vehicle

    v = load_vehicle("leonard").with_values(xG=0.01, yG=-0.02, zG=0.03, xB=-0.015, yB=0.01, zB=-0.02, B=290.0)
    eta = np.array([0.3, -0.2, 0.8, 0.35, -0.25, 1.1])
    step = 1e-6
    gradient = np.array([(potential_energy(v, eta + step * e) - potential_energy(v, eta - step * e)) / (2 * step)
                         for e in np.eye(6)])
    np.testing.assert_allclose(J(eta).T @ gradient, restoring(v, eta), rtol=1e-6, atol=1e-6)


def test_the_payload_hangs_a_rope_length_below_its_attachment_point_at_any_attitude(fmus):
    """payload.depth = z + (R(phi, theta, psi) r)_z + L, read from the FMU at a tilted, turned start."""
    from plant.dynamics import Rzyx

    r, L = np.array([0.12, -0.07, 0.14]), 0.6
    eta0 = {"eta0.z": 0.4, "eta0.phi": 0.3, "eta0.theta": -0.2, "eta0.psi": 1.0}
    params = {**eta0, "payload.x": r[0], "payload.y": r[1], "payload.z": r[2], "rope.L": L, "noise": False}
    with FmuInstance(fmus["AuvPlant"], "hanging", params) as plant:
        depth = plant.get(["payload.depth"])[0]
    expected = 0.4 + (Rzyx(0.3, -0.2, 1.0) @ r)[2] + L
    print(f"payload depth {depth:.12f} m, expected {expected:.12f} m")
    assert depth == pytest.approx(expected, abs=1e-12)


def test_the_down_axis_is_the_rotations_third_row_to_the_bit():
    """The payload's depth reads J1's third row alone (plant.kinematics.down_row): the bits of the full rotation."""
    from plant.kinematics import down_row, rotation_rows

    rng = np.random.default_rng(7)
    for phi, theta, psi in rng.uniform(-4.0, 4.0, size=(500, 3)):
        assert [x.hex() for x in down_row(phi, theta)] == [x.hex() for x in rotation_rows(phi, theta, psi)[2]]
