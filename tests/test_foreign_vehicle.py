"""The controller on a vehicle we did not write (examples/foreign_vehicle), from the command line, and the
same system in libcosim and ecos."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from pythonfmu import FmuBuilder

from cosim.errors import CosimWarning
from cosim.libcosim import run_with_libcosim
from cosim.master import run_system
from cosim.results import read_csv
from cosim.scenario import ScenarioError, build_system, parse_scenario
from cosim.ssp import pack_ssp, read_ssd

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "foreign_vehicle"
NET_BUOYANCY, MASS, KP = 6.0, 12.0, 52.0  # the vehicle's B - m g, the nominal mass and Kp.z of the scenario
ECOS_SCRIPT = """
import json, sys
from ecospy import EcosLib, EcosSimulation
EcosLib.set_log_level("warn")
sim = EcosSimulation(ssp_path=sys.argv[1], step_size=0.05)
sim.init(parameter_set="default")
rows = []
for _ in range(int(sys.argv[2])):
    sim.step(1)
    rows.append([sim.get_real("plant::eta.z"), sim.get_real("plant::eta.psi"), sim.get_real("controller::d_hat.z")])
sim.terminate()
sim.free()
print(json.dumps(rows))
"""


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


@pytest.fixture(scope="module")
def example(tmp_path_factory) -> Path:
    """The example's folder as a user has it: its scenario beside the vehicle FMU built with stock pythonfmu."""
    folder = tmp_path_factory.mktemp("foreign_vehicle")
    FmuBuilder.build_FMU(EXAMPLE / "vehicle.py", dest=folder)
    shutil.copy(EXAMPLE / "scenario.toml", folder)
    return folder


def test_the_foreign_vehicle_runs_from_the_command_line_and_rpd_removes_what_pd_leaves(fmu_dir, example, tmp_path):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--scenario", str(example / "scenario.toml"),
                          "--fmus", str(fmu_dir), "--out", str(out), "--quiet"], capture_output=True, text=True)
    print(res.stdout, res.stderr)
    assert res.returncode == 0, res.stderr
    notices = [line for line in res.stderr.splitlines() if line.startswith("auv-cosim: warning:")]
    assert notices == [
        "auv-cosim: warning: plant (ForeignVehicle.fmu) has no measured y.*: the controller reads its true eta.x, "
        "eta.y, eta.z, eta.phi, eta.theta, eta.psi, nu.u, nu.v, nu.w, nu.p, nu.q, nu.r",
        "auv-cosim: warning: plant (ForeignVehicle.fmu) has no input w.X, w.Y, w.Z, w.K, w.M, w.N: the disturbance "
        "does not reach it",
        "auv-cosim: warning: plant (ForeignVehicle.fmu): outputs left unused: U"]
    held = slice(-200, None)  # the last 10 s, 45 s after the last move
    pd, rpd = (read_csv(out / "foreign_vehicle" / f"{law}.csv") for law in ("PD", "RPD"))
    pd_error = np.mean(pd["plant.eta.z"][held] - pd["trajectory.eta_d.z"][held])
    rpd_error = np.mean(rpd["plant.eta.z"][held] - rpd["trajectory.eta_d.z"][held])
    d_hat = np.mean(rpd["controller.d_hat.z"][held])
    print(f"PD steady depth error {pd_error * 1000:.2f} mm (F/Kp = {NET_BUOYANCY / KP * 1000:.2f}), RPD "
          f"{rpd_error * 1000:.4f} mm, d_hat.z {d_hat:.5f} m/s2 (F/m = {NET_BUOYANCY / MASS:.5f})")
    assert pd_error == pytest.approx(-NET_BUOYANCY / KP, rel=0.01)  # buoyancy lifts it: z above the reference
    assert d_hat == pytest.approx(-NET_BUOYANCY / MASS, rel=0.01)
    assert abs(rpd_error) < 0.01 * abs(pd_error)
    assert np.degrees(rpd["plant.eta.psi"][-1]) == pytest.approx(30.0, abs=0.1)


@pytest.fixture(scope="module")
def written(fmu_dir, example, tmp_path_factory) -> Path:
    """The example's RPD system as `auv-cosim run --algorithm jacobi` writes it (the controller told delay 1):
    the coupling libcosim and ecos run."""
    from cosim.api import run

    out = tmp_path_factory.mktemp("written")
    with pytest.warns(Warning):  # the notices of the test above
        run(example / "scenario.toml", laws=["RPD"], out=out, fmu_dir=fmu_dir, progress=False, algorithm="jacobi")
    return out / "foreign_vehicle" / "RPD.ssd"


def test_libcosim_runs_the_foreign_vehicles_system_with_our_numbers(written):
    ours = run_system(read_ssd(written)).data[1:]
    theirs = run_with_libcosim(written, 60.0)
    worst = max(float(np.max(np.abs(theirs[c] - ours[c]))) for c in ours.dtype.names if c != "time")
    print(f"libcosim against our master, foreign vehicle, 60 s of RPD: largest difference {worst:.2e}")
    assert worst < 1e-9


def test_ecos_runs_the_foreign_vehicles_system_with_our_numbers(written, tmp_path):
    if importlib.util.find_spec("ecospy") is None:
        pytest.skip("ecospy is not installed")
    ssp = pack_ssp(written, tmp_path / "foreign.ssp")
    env = {**os.environ, "LD_LIBRARY_PATH": str(Path(sys.prefix) / "lib")}  # ecospy needs the tbb wheel's lib
    res = subprocess.run([sys.executable, "-c", ECOS_SCRIPT, str(ssp), "1200"], capture_output=True, text=True,
                         env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    theirs = np.array(json.loads(res.stdout.strip().splitlines()[-1]))
    ours = run_system(read_ssd(written)).data[1:]
    worst = max(float(np.max(np.abs(theirs[:, i] - ours[c])))
                for i, c in enumerate(("plant.eta.z", "plant.eta.psi", "controller.d_hat.z")))
    print(f"ecos against our master, foreign vehicle, 60 s of RPD: largest difference {worst:.2e}")
    assert worst < 1e-9


def test_a_plant_without_our_interface_is_refused_naming_each_input_of_a_controlled_dof_only(fmu_dir, tmp_path):
    shutil.copy(fmu_dir / "Disturbance.fmu", tmp_path / "NotAVehicle.fmu")  # outputs w.*, no eta, nu or tau
    scenario = parse_scenario('name = "wrong"\n[fmus]\nplant = "NotAVehicle.fmu"\n', tmp_path / "wrong.toml")
    with pytest.raises(ScenarioError) as err:
        build_system(scenario, "PD", fmu_dir)
    message = str(err.value)
    print(message)
    assert message == f"{tmp_path / 'wrong.toml'}: " + "; ".join(
        [f"plant (NotAVehicle.fmu) has no output y.{v} or {n}.{v} for the controller's input {n}.{v}"
         for n, v in (("eta", "z"), ("eta", "psi"), ("nu", "w"), ("nu", "r"))]
        + [f"plant (NotAVehicle.fmu) has no input tau.{f} for the controller's output tau.{f}" for f in "ZN"]) \
        + " (controlled DOF: z, psi; docs/vehicle.md)"
    missing = parse_scenario('name = "gone"\n[fmus]\nplant = "Gone.fmu"\n', tmp_path / "gone.toml")
    with pytest.raises(ScenarioError, match=r"gone.toml: fmus.plant = 'Gone.fmu': no such file .*/Gone.fmu"):
        build_system(missing, "PD", fmu_dir)


def test_a_plant_of_another_mass_with_the_nominal_model_left_at_leonards_is_warned_of(fmu_dir, example):
    forgot = parse_scenario('name = "forgot"\n[fmus]\nplant = "ForeignVehicle.fmu"\n', example / "forgot.toml")
    with pytest.warns(CosimWarning, match=r"forgot.toml: the plant has m = 12 kg and net buoyancy B - m g = 6 N, "
                      r"but every nominal.\* of the controller is left at its defaults, Leonard's \(nominal.m = 28 kg, "
                      r"nominal.B - nominal.W = 9 N\)"):
        build_system(forgot, "RPD", fmu_dir)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CosimWarning)
        build_system(parse_scenario('name = "leonard"\n', "leonard.toml"), "RPD", fmu_dir)  # our plant: no word
        told = parse_scenario('name = "told"\n[parameters.controller]\n"nominal.m" = 28.0\n'
                              '[parameters.plant]\nm = 30.0\n', "told.toml")
        build_system(told, "RPD", fmu_dir)  # a nominal.* set on purpose is the user's belief: no word


def test_plot_draws_a_foreign_vehicles_results_from_the_controllers_command(fmu_dir, example, tmp_path):
    """The foreign vehicle logs no plant.tau_applied.*: the force panels draw controller.tau.* instead."""
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--scenario", str(example / "scenario.toml"),
                          "--fmus", str(fmu_dir), "--out", str(out), "--quiet", "--stop", "5"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "plot", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    drawn = sorted(Path(line).name for line in res.stdout.split())
    assert drawn == ["disturbance_estimates.png", "foreign_vehicle_tracking.png"], drawn
    assert all((out / "figures" / name).stat().st_size > 10_000 for name in drawn)


HEAVE_ONLY = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

globals().setdefault("_namespace_references", []).append(globals())  # see examples/foreign_vehicle/vehicle.py


class HeaveOnly(Fmi2Slave):
    """A vehicle that only heaves: (m - Zwdot) w' = tau.Z + Zw w + F, z' = w (z down, F = m g - B)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = {"m": 20.0, "Zwdot": -5.0, "Zw": -40.0, "F": -7.5, "eta.z": 0.4, "nu.w": 0.0, "tau.Z": 0.0}
        for name in ("m", "Zwdot", "Zw", "F"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        getter=lambda n=name: self.v[n],
                                        setter=lambda x, n=name: self.v.__setitem__(n, x)))
        for name in ("eta.z", "nu.w"):
            self.register_variable(Real(name, causality=Fmi2Causality.output, getter=lambda n=name: self.v[n]))
        self.register_variable(Real("tau.Z", causality=Fmi2Causality.input, getter=lambda: self.v["tau.Z"],
                                    setter=lambda x: self.v.__setitem__("tau.Z", x)))

    def do_step(self, current_time, step_size):
        v, n = self.v, 50
        for _ in range(n):  # explicit Euler in 1 ms sub-steps: the test reads a steady state only
            accel = (v["tau.Z"] + v["Zw"] * v["nu.w"] + v["F"]) / (v["m"] - v["Zwdot"])
            v["eta.z"] += step_size / n * v["nu.w"]
            v["nu.w"] += step_size / n * accel
        return True
'''
HEAVE_SCENARIO = '''name = "heave_only"
laws = ["PD", "RPD"]
stop_time = 40.0
[fmus]
plant = "HeaveOnly.fmu"
[parameters.trajectory]
"z.n" = 2
"z.t1" = 5.0
"z.p1" = 0.4
"z.t2" = 15.0
"z.p2" = 1.0
[parameters.controller]
"controlled.psi" = false
"nominal.m" = 20.0
"nominal.d.Z" = 40.0
"nominal.W" = 196.2
"nominal.B" = 196.2
"Kp.z" = 100.0
"Kd.z" = 60.0
'''


def test_a_heave_only_plant_of_our_own_runs_from_the_command_line_and_pd_keeps_f_over_kp(fmu_dir, tmp_path):
    """Only eta.z, nu.w and tau.Z: the inputs of the DOF the controller does not control are held at 0, named in
    one notice; PD holds the unmodelled 7.5 N (buoyancy, upwards) at e = F / Kp, and RPD removes it."""
    (tmp_path / "heave_only.py").write_text(HEAVE_ONLY)
    FmuBuilder.build_FMU(tmp_path / "heave_only.py", dest=tmp_path)
    (tmp_path / "heave.toml").write_text(HEAVE_SCENARIO)
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--scenario", str(tmp_path / "heave.toml"),
                          "--fmus", str(fmu_dir), "--out", str(out), "--quiet"], capture_output=True, text=True)
    print(res.stdout, res.stderr)
    assert res.returncode == 0, res.stderr
    held = [line for line in res.stderr.splitlines() if "held at 0" in line]
    assert held == ["auv-cosim: warning: plant (HeaveOnly.fmu) is left unconnected in the DOF the controller does "
                    "not control (x, y, phi, theta, psi): the controller's inputs eta.x, eta.y, eta.phi, eta.theta, "
                    "eta.psi, nu.u, nu.v, nu.p, nu.q, nu.r are held at 0; its commands tau.X, tau.Y, tau.K, tau.M, "
                    "tau.N are not taken"], res.stderr
    assert all(len(line) < 400 for line in res.stderr.splitlines())
    pd, rpd = (read_csv(out / "heave_only" / f"{law}.csv") for law in ("PD", "RPD"))
    last = slice(-100, None)  # the last 5 s, 25 s after the last move
    pd_error = np.mean(pd["plant.eta.z"][last] - pd["trajectory.eta_d.z"][last])
    print(f"PD's steady depth error {pd_error * 1000:.3f} mm (F/Kp = {-7.5 / 100 * 1000:.3f} mm)")
    assert pd_error == pytest.approx(-7.5 / 100.0, rel=1e-3)
    assert np.mean(rpd["controller.d_hat.z"][last]) == pytest.approx(-7.5 / 20.0, rel=0.01)  # F / nominal.m
    assert abs(np.mean(rpd["plant.eta.z"][last] - rpd["trajectory.eta_d.z"][last])) < 1e-3 * abs(pd_error)
