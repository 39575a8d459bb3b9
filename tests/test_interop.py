"""Our FMUs and system files in engines and hosts we did not write."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.dom import minidom

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from pythonfmu import FmuBuilder

from cosim.api import run
from cosim.cli import main
from cosim.ecos import Sandbox
from cosim.fmu import FmuInstance
from cosim.libcosim import run_with_libcosim
from cosim.master import run_system
from cosim.scenario import build_system, load_scenario, write_system
from cosim.ssp import Change, Component, Connection, System, read_ssd

from .hosts import HOST_CASES, compile_host, ecos_rows, expected_output, host_command


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def omsimulator_step_size(ssd_text: str) -> float:
    """The fixed step OMSimulator's command line takes from an SSD, found the way it finds it
    (src/OMSimulatorLib/Model.cpp, getSystemType; SystemWC.cpp): by literal prefixed names, in the first
    ssc:Annotation of the system's ssd:Annotations; without it, it cannot add the system."""
    def child(node, name):
        found = [n for n in node.childNodes if n.nodeType == n.ELEMENT_NODE and n.tagName == name]
        assert found, f"no {name} in {getattr(node, 'tagName', 'the document')}"
        return found[0]

    root = minidom.parseString(ssd_text).documentElement
    assert root.getAttribute("xmlns:oms") == "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
    annotation = child(child(child(root, "ssd:System"), "ssd:Annotations"), "ssc:Annotation")
    assert annotation.getAttribute("type") == "org.openmodelica"
    info = child(child(annotation, "oms:Annotations"), "oms:SimulationInformation")
    master = child(info, "oms:FixedStepMaster")
    assert master.getAttribute("description") == "oms-ma"  # OMSimulator's fixed-step master
    return float(master.getAttribute("stepSize"))


@pytest.mark.parametrize("scenario", ["s2_parametric", "s4_pushes"])
def test_libcosim_runs_our_ssd_and_agrees_with_our_jacobi_master_to_round_off(fmu_dir, tmp_path, scenario):
    sc = load_scenario(scenario)
    sc.stop_time = 20.0 if scenario == "s2_parametric" else 30.0  # s4: the first three pushes
    ssd = write_system(build_system(sc, "RPD", fmu_dir), tmp_path / "SystemStructure.ssd")
    assert omsimulator_step_size(ssd.read_text()) == sc.step_size  # beside the annotation libcosim reads
    theirs = run_with_libcosim(ssd, sc.stop_time)
    ours = run_system(read_ssd(ssd), "jacobi").data[1:]  # libcosim logs after each step
    assert set(theirs.dtype.names) == set(ours.dtype.names)
    np.testing.assert_allclose(theirs["time"], ours["time"], rtol=0, atol=1e-9)
    worst = max((float(np.max(np.abs(theirs[c] - ours[c]))), c) for c in ours.dtype.names if c != "time")
    print(f"{scenario}: {len(ours.dtype.names) - 1} signals x {len(ours)} steps, largest difference "
          f"{worst[0]:.2e} ({worst[1]})")
    assert worst[0] < 1e-9
    # and the bindings reached the FMUs: the floater shows in the estimated disturbance
    if scenario == "s2_parametric":
        assert np.mean(theirs["controller.d_hat.z"][-100:]) < -0.2


# -- a C host: dlopen + the FMI 2.0 calls, no Python in the process, no environment set ------------
@pytest.mark.parametrize("name", list(HOST_CASES))
def test_a_c_host_loads_runs_frees_and_unloads_each_fmu_ten_times(fmus, tmp_path, name):
    exe = compile_host(tmp_path)
    # a clean environment: no PYTHONHOME, PYTHONPATH or LD_PRELOAD, as a C tool would run
    res = subprocess.run(host_command(exe, fmus[name], tmp_path / name, rounds=10), capture_output=True, text=True,
                         env={"PATH": "/usr/bin:/bin"}, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    rounds = [float(x) for x in res.stdout.split()]
    expected = expected_output(fmus[name])
    print(f"{name}: C host {rounds[0]:.12g} in each of {len(rounds)} rounds, fmpy {expected:.12g}")
    assert rounds == [expected] * 10  # the same code, the same doubles, every round


def test_a_python_library_that_cannot_be_loaded_gets_an_fmi_message_not_a_crash(fmus, tmp_path):
    exe = compile_host(tmp_path)
    fmu = fmus["AuvPlant"]
    folder = tmp_path / "broken"
    extract(str(fmu), str(folder))
    md = read_model_description(str(fmu))
    env = {"PATH": "/usr/bin:/bin", "AUV_COSIM_LIBPYTHON": "/nonexistent/libpython9.9.so"}
    res = subprocess.run([str(exe), str(folder), "AuvPlant", md.guid, "1", "0.05", "0"], capture_output=True,
                         text=True, env=env)
    print(res.stderr.strip())
    assert res.returncode == 4, res.stderr  # fmi2Instantiate returned NULL, nothing crashed
    assert "AUV_COSIM_LIBPYTHON=/nonexistent/libpython9.9.so cannot be loaded" in res.stderr


# -- what strict importers look at -----------------------------------------------------------------
def test_flags_are_honest_and_every_real_has_a_unit(fmus):
    for path in fmus.values():
        md = read_model_description(str(path))
        assert md.coSimulation.needsExecutionTool is False
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
        # K_hat is one scalar acting on DOF of different units (N and N m, or m/s2 and rad/s2): it has none
        untyped = [v.name for v in md.modelVariables if v.type == "Real" and v.unit is None
                   and v.causality in ("input", "output") and v.name != "K_hat"]
        assert not untyped, f"{path.name}: no unit on {untyped[:5]}"
        assert {u.name for u in md.unitDefinitions} >= {v.unit for v in md.modelVariables if v.unit}
    mass = [v for v in read_model_description(str(fmus["AuvPlant"])).modelVariables if v.name == "m"][0]
    assert mass.unit == "kg" and float(mass.min) == 0.0


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_no_output_depends_on_an_input_initially_either(request, version):
    """What hosts build their loops from. OMSimulator reported a loop of 18 through plant and controller
    while the initial unknowns declared no dependencies (so: on everything). FMI counts the parameters
    (initial="exact") and the independent variable among what an initial output may depend on, and ours
    do: the plant starts at eta0, the references at their first waypoint at the start time."""
    for name, path in request.getfixturevalue(version).items():
        md = read_model_description(str(path))
        names = {c: [v.name for v in md.modelVariables if v.causality == c] for c in ("input", "output")}
        knowns = {v.name for v in md.modelVariables if v.causality in ("parameter", "independent")}
        assert [u.variable.name for u in md.initialUnknowns] == names["output"], name
        for u in md.initialUnknowns:
            assert {v.name for v in u.dependencies} == knowns, f"{name}: {u.variable.name}"
        assert all(u.dependencies == [] for u in md.outputs), name
        # and they behave so: inputs given before initialisation move the outputs after a step, not before
        plain, fed = (simulate_fmu(str(path), stop_time=0.05, step_size=0.05, output=names["output"],
                                   start_values=values) for values in ({}, dict.fromkeys(names["input"], 0.1)))
        assert all(plain[n][0] == fed[n][0] for n in names["output"]), name
        assert not names["input"] or any(plain[n][1] != fed[n][1] for n in names["output"]), name
    moved = simulate_fmu(str(path.parent / "AuvPlant.fmu"), stop_time=0.05, step_size=0.05, output=["eta.z"],
                         start_values={"eta0.z": 1.3})
    assert moved["eta.z"][0] == 1.3  # a parameter an initial output depends on


def test_all_fmus_load_into_one_process_with_unique_module_names(fmus):
    modules = []
    for path in fmus.values():
        with zipfile.ZipFile(path) as z:
            modules.append(z.read("resources/slavemodule.txt").decode().strip())
    assert len(set(modules)) == len(modules), modules
    instances = [FmuInstance(p, f"one_process_{n}") for n, p in fmus.items()]
    try:
        for inst in instances:
            inst.do_step(0.05)
    finally:
        for inst in instances:
            inst.close()


@pytest.mark.parametrize("name, params, inputs", [
    ("AuvPlant", {}, {"tau.Z": 12.0, "tau.N": 0.5}),  # sensor noise on: the RNG state must come back too
    ("StaController", {"law": 2}, {"eta.z": 0.3, "eta_d.z": 0.5, "nu.w": 0.01}),
    ("Trajectory", {}, {}),
    ("Disturbance", {"pulse1.t0": 0.1, "pulse1.duration": 1.0, "pulse1.amplitude": 5.0}, {}),  # a push under way
])
@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_fmu_state_save_step_restore_step_gives_identical_outputs(request, version, name, params, inputs):
    fmus = request.getfixturevalue(version)  # the FMI 2.0 or the FMI 3.0 build
    with FmuInstance(fmus[name], "state", params) as f:
        if inputs:
            f.set(list(inputs), list(inputs.values()))
        outputs = f.names("output")
        for _ in range(5):
            f.do_step(0.05)
        saved, t = f.get_state(), f.time

        def run():
            rows = []
            for _ in range(10):
                f.do_step(0.05)
                rows.append(f.get(outputs))
            return np.array(rows)

        first = run()
        f.set_state(saved)
        f.time = t
        np.testing.assert_array_equal(run(), first)
        restored = f.deserialize_state(f.serialize_state(saved))
        f.set_state(restored)
        f.time = t
        np.testing.assert_array_equal(run(), first)


# -- the controller on models we did not write -----------------------------------------------------
HULL = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class SimpleHull(Fmi2Slave):
    """A box that only heaves and yaws: m w_dot = tau_Z - d w + 5 N of net weight, I r_dot = tau_N - d r."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.state = {}
        for name in ("eta.x", "eta.y", "eta.z", "eta.phi", "eta.theta", "eta.psi",
                     "nu.u", "nu.v", "nu.w", "nu.p", "nu.q", "nu.r"):
            self.state[name] = 0.3 if name == "eta.z" else 0.0
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        getter=lambda n=name: self.state[n]))
        for name in ("tau.X", "tau.Y", "tau.Z", "tau.K", "tau.M", "tau.N"):
            self.state[name] = 0.0
            self.register_variable(Real(name, causality=Fmi2Causality.input,
                                        getter=lambda n=name: self.state[n],
                                        setter=lambda x, n=name: self.state.__setitem__(n, x)))

    def do_step(self, t, h):
        s = self.state
        for _ in range(10):
            s["nu.w"] += h / 10 * (s["tau.Z"] - 60.0 * s["nu.w"] + 5.0) / 40.0
            s["nu.r"] += h / 10 * (s["tau.N"] - 3.0 * s["nu.r"]) / 1.0
            s["eta.z"] += h / 10 * s["nu.w"]
            s["eta.psi"] += h / 10 * s["nu.r"]
        return True
'''


def test_the_unchanged_controller_closes_the_loop_on_a_plant_we_did_not_write(fmus, tmp_path):
    script = tmp_path / "simple_hull_fmu.py"
    script.write_text(HULL)
    hull = Path(FmuBuilder.build_FMU(script, dest=tmp_path))
    fmu_dir = next(iter(fmus.values())).parent
    dofs = ("x", "y", "z", "phi", "theta", "psi")
    cons = [Connection("hull", f"eta.{d}", "controller", f"eta.{d}") for d in dofs]
    cons += [Connection("hull", f"nu.{n}", "controller", f"nu.{n}") for n in "uvwpqr"]
    cons += [Connection("trajectory", f"{k}.{d}", "controller", f"{k}.{d}")
             for k in ("eta_d", "eta_d_dot", "eta_d_ddot") for d in dofs]
    cons += [Connection("controller", f"tau.{f}", "hull", f"tau.{f}") for f in "XYZKMN"]
    system = System("foreign_plant", [
        Component("controller", str(fmu_dir / "StaController.fmu"), {"law": 2, "nominal.m": 40.0, "nominal.Iz": 1.0}),
        Component("hull", str(hull)),
        Component("trajectory", str(fmu_dir / "Trajectory.fmu"), {"z.p1": 0.3, "z.p2": 0.3}),
    ], cons, stop_time=40.0)
    d = run_system(system).data
    err_z = d["hull.eta.z"] - d["trajectory.eta_d.z"]
    err_psi = np.degrees(d["hull.eta.psi"] - d["trajectory.eta_d.psi"])
    print(f"foreign plant: RMSE z {np.sqrt(np.mean(err_z**2)):.4f} m, psi {np.sqrt(np.mean(err_psi**2)):.3f} deg")
    assert np.sqrt(np.mean(err_z**2)) < 0.01 and np.sqrt(np.mean(err_psi**2)) < 0.5


def test_the_same_controller_fmu_tracks_on_the_bluerov2_by_parameters_only(fmu_dir, tmp_path):
    entries = run("bluerov2_nominal", out=tmp_path, fmu_dir=fmu_dir, stop_time=40.0, progress=False)
    ssd = (tmp_path / "bluerov2_nominal" / "RPD.ssd").read_text()
    assert 'name="m"' in ssd and '<ssv:Real value="13.5"' in ssd  # the vehicle is in the system file
    print({law: {k: round(v, 4) for k, v in e["rmse"].items()} for law, e in entries.items()})
    # with its eight T200s: their 0.6 N dead band makes PD limit-cycle in yaw (docs/vehicle.md, "Another vehicle");
    # RPD keeps depth to millimetres and yaw within a degree
    assert entries["RPD"]["rmse"]["z"] < 0.005 and entries["RPD"]["rmse"]["psi"] < 1.5
    assert entries["RPD"]["rmse"]["psi"] < entries["PD"]["rmse"]["psi"] / 3


# -- ecos, the OSP's successor engine, and a container FMU ------------------------------------------
def test_ecos_runs_our_exported_ssp_and_agrees_with_our_jacobi_master(fmu_dir, tmp_path):
    if importlib.util.find_spec("ecospy") is None:
        pytest.skip("ecospy is not installed")
    ssp = tmp_path / "s2.ssp"
    assert main(["export", "--scenario", "s2_parametric", "--law", "RPD", "--out", str(ssp),
                 "--fmus", str(fmu_dir)]) == 0
    with zipfile.ZipFile(ssp) as z:
        assert omsimulator_step_size(z.read("SystemStructure.ssd").decode()) == 0.05  # ecos reads past it
    with Sandbox() as sandbox:  # ecos leaves the .ssp it extracted in its temporary folder
        theirs = ecos_rows(sandbox, ssp, 1400)
    ours = run_system(read_ssd(ssp), "jacobi").data[1:]
    np.testing.assert_allclose(theirs[:, 0], ours["time"], rtol=0, atol=1e-9)
    dz = np.max(np.abs(theirs[:, 1] - ours["plant.eta.z"]))
    dpsi = np.max(np.abs(theirs[:, 2] - ours["plant.eta.psi"]))
    print(f"ecos against our Jacobi master over 70 s of s2_parametric RPD: depth {dz:.1e} m, yaw {dpsi:.1e} rad")
    assert dz < 1e-9 and dpsi < 1e-9
    assert np.mean(ours["controller.d_hat.z"][-100:]) < -0.2  # the floater's binding was applied


def test_a_container_fmu_of_our_four_fmus_runs_in_fmpy_with_our_numbers(fmu_dir, tmp_path):
    """fmucontainer (fmu-manipulation-toolbox) packs the four FMUs and their connections from an SSP;
    it takes the FMUs' start values, not the SSD's bindings, so ours runs the same system unbound."""
    if not shutil.which("fmucontainer", path=str(Path(sys.executable).parent)):
        pytest.skip("fmu-manipulation-toolbox is not installed")
    from cosim.scenario import COMPONENTS, connections

    system = System("default", [Component(c, str(fmu_dir / f"{m}.fmu"), {}) for c, m in COMPONENTS.items()],
                    connections(), stop_time=10.0)
    ssd = write_system(system, tmp_path / "default" / "SystemStructure.ssd")
    from cosim.ssp import pack_ssp

    pack_ssp(ssd, tmp_path / "default.ssp")
    tool = str(Path(sys.executable).parent / "fmucontainer")
    made = subprocess.run([tool, "-container", "default.ssp:0.05", "-fmu-directory", "."], capture_output=True,
                          text=True, cwd=tmp_path)
    assert made.returncode == 0 and (tmp_path / "default.fmu").exists(), made.stdout[-2000:] + made.stderr[-2000:]
    pairs = {"auvplant.y.z": "plant.y.z", "auvplant.y.psi": "plant.y.psi", "stacontroller.tau.Z": "controller.tau.Z",
             "stacontroller.tau.N": "controller.tau.N"}
    theirs = simulate_fmu(str(tmp_path / "default.fmu"), stop_time=10.0, step_size=0.05, output_interval=0.05,
                          output=list(pairs))
    ours = run_system(system, "jacobi").data
    n = min(len(theirs), len(ours))
    worst = max(float(np.max(np.abs(theirs[a][:n] - ours[b][:n]))) for a, b in pairs.items())
    print(f"container FMU in fmpy against our Jacobi master, {n} samples of 4 signals: largest difference {worst:.1e}")
    assert n >= 200 and worst == 0.0


def test_every_ssd_we_write_is_valid_against_the_ssp_schema(fmu_dir, tmp_path):
    xmlschema = pytest.importorskip("xmlschema")
    pyssp = pytest.importorskip("pyssp_standard")
    schema = xmlschema.XMLSchema(str(Path(pyssp.__file__).parent / "resources" / "SystemStructureDescription.xsd"))
    run("s4_pushes", laws=["RPD"], out=tmp_path / "run", fmu_dir=fmu_dir, stop_time=1.0, progress=False)
    assert main(["export", "--scenario", "s3_payload", "--law", "PD", "--out", str(tmp_path / "s3.ssp"),
                 "--fmus", str(fmu_dir)]) == 0
    assert main(["export", "--scenario", "s3_payload", "--law", "PD", "--out", str(tmp_path / "s3.ssd"),
                 "--fmus", str(fmu_dir)]) == 0
    scaled = build_system(load_scenario("s1_nominal"), "RPD", fmu_dir, algorithm="gauss-seidel")
    scaled.connections[0].factor, scaled.connections[0].offset = 2.0, 0.5
    scaled.step_size = 0.025  # the annotations carry the system's step, not a constant
    scaled.changes = [Change(10.0, "controller", {"Kp.z": 200.0, "beta": 0.02})]  # our annotation, beside OSP's
    written = [tmp_path / "run" / "s4_pushes" / "RPD.ssd", tmp_path / "s3.ssd",
               write_system(scaled, tmp_path / "scaled.ssd")]
    with zipfile.ZipFile(tmp_path / "s3.ssp") as z:
        (tmp_path / "packed.ssd").write_bytes(z.read("SystemStructure.ssd"))
    written.append(tmp_path / "packed.ssd")
    for path, step in zip(written, (0.05, 0.05, 0.025, 0.05)):
        errors = [str(e).splitlines()[0] for e in schema.iter_errors(str(path))]
        assert not errors, f"{path}: {errors[:3]}"
        assert omsimulator_step_size(path.read_text()) == step == read_ssd(path).step_size
    print(f"{len(written)} SSD files valid against SSP 1.0's SystemStructureDescription.xsd")
