"""The master on the built FMUs: coupling schemes, exchange, metrics, scenarios, reference results, faults."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from cosim.api import run
from cosim.master import DEFAULT_ALGORITHM, CosimError, run_system
from cosim.metrics import summarize
from cosim.results import read_csv, read_summary, write_csv
from cosim.scenario import Scenario, ScenarioError, build_system, dump_scenario, load_scenario, write_system
from cosim.ssp import NS, Connection, SspError, read_ssd

SSD, SSC, SSV = (f"{{{NS[p]}}}" for p in ("ssd", "ssc", "ssv"))  # ElementTree's tag prefixes

REFERENCE = Path(__file__).parent / "reference"
REFERENCE_COLUMNS = ["time", "plant.eta.z", "plant.eta.psi", "plant.tau_applied.Z", "plant.tau_applied.N",
                     "controller.d_hat.z", "controller.d_hat.psi"]


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def system_for(fmu_dir, scenario="s1_nominal", law="RPD", stop=20.0, step=None, plant=None, tmp=None,
               algorithm="jacobi"):
    """The scenario's system, its controller told the command delay of ``algorithm``."""
    sc = load_scenario(scenario)
    sc.stop_time = stop
    if step:
        sc.step_size = step
    return build_system(sc, law, fmu_dir, overrides={"plant": plant or {}}, algorithm=algorithm)


# -- coupling -------------------------------------------------------------------------------------
def test_jacobi_and_gauss_seidel_differ_by_the_one_step_delay_and_converge(fmu_dir):
    diffs = {}
    for h in (0.05, 0.01):
        runs = {alg: run_system(system_for(fmu_dir, step=h, plant={"noise": False}, algorithm=alg), alg).data
                for alg in ("jacobi", "gauss-seidel")}
        diffs[h] = float(np.max(np.abs(runs["jacobi"]["plant.eta.z"] - runs["gauss-seidel"]["plant.eta.z"])))
        w_max = float(np.max(np.abs(runs["jacobi"]["plant.nu.w"])))
        # a command applied one step late moves the vehicle by at most about h * max|w| more
        print(f"h = {h} s: max |z_jacobi - z_gauss_seidel| = {diffs[h] * 1000:.3f} mm "
              f"(bound h * max|w| = {h * w_max * 1000:.3f} mm)")
        assert diffs[h] < h * w_max
    assert diffs[0.01] < diffs[0.05] / 3


def test_under_jacobi_the_order_of_the_components_changes_nothing_and_the_result_says_what_ran(fmu_dir):
    system = system_for(fmu_dir, stop=1.0, step=0.1)
    seen = []
    result = run_system(system, progress=lambda t, end: seen.append((t, end)))
    assert seen == [(0.1 * k, 1.0) for k in range(1, 11)] and len(result.data) == 11
    assert (result.system_name, result.algorithm, result.step_size, result.complete) == (system.name, "jacobi",
                                                                                          0.1, True)
    assert result.columns == list(result.data.dtype.names[1:])
    system.components.reverse()  # the sources (trajectory, disturbance) first
    again = run_system(system)
    assert result.columns != again.columns and sorted(result.columns) == sorted(again.columns)
    for column in result.data.dtype.names:
        np.testing.assert_array_equal(again.data[column], result.data[column], err_msg=column)


def test_timing_a_call_adds_up_every_call():
    from cosim.master import _timed

    timings = {}
    nap = _timed(lambda s: time.sleep(s), "nap", timings)
    for _ in range(3):
        nap(0.01)
    assert 0.03 <= timings["nap"] < 1.0


@pytest.mark.parametrize("algorithm, lag", [("jacobi", 0), ("gauss-seidel", 1)])
def test_logged_tau_is_what_the_plant_received(fmu_dir, algorithm, lag):
    d = run_system(system_for(fmu_dir, stop=10.0, algorithm=algorithm), algorithm).data
    for f in "XYZKMN":
        sent = d[f"controller.tau.{f}"][lag:len(d) - 1 + lag]
        np.testing.assert_array_equal(d[f"plant.tau_applied.{f}"][1:], sent)


def test_rmse_and_int_match_numpy_on_the_logged_arrays(fmu_dir):
    d = run_system(system_for(fmu_dir, stop=20.0)).data
    got = summarize(d, ("z", "psi"))
    t = d["time"]
    e_z = d["plant.eta.z"] - d["trajectory.eta_d.z"]
    e_psi = np.degrees(np.angle(np.exp(1j * (d["plant.eta.psi"] - d["trajectory.eta_d.psi"]))))
    trap = getattr(np, "trapezoid", None) or np.trapz
    assert got["rmse"]["z"] == pytest.approx(np.sqrt(trap(e_z**2, t) / 20.0), rel=1e-12)
    assert got["rmse"]["psi"] == pytest.approx(np.sqrt(trap(e_psi**2, t) / 20.0), rel=1e-9)
    assert got["int"]["z"] == pytest.approx(trap(np.abs(d["plant.tau_applied.Z"]), t), rel=1e-12)
    assert got["int"]["psi"] == pytest.approx(trap(np.abs(d["plant.tau_applied.N"]), t), rel=1e-12)


# -- files ----------------------------------------------------------------------------------------
def test_scenario_file_round_trips(tmp_path):
    for name in ("s1_nominal", "s2_parametric", "s3_payload", "s4_pushes"):
        sc = load_scenario(name)
        path = tmp_path / f"{name}.toml"
        path.write_text(dump_scenario(sc))
        again = load_scenario(path)
        assert (again.name, again.laws, again.stop_time, again.step_size, again.parameters) == \
               (sc.name, sc.laws, sc.stop_time, sc.step_size, sc.parameters)
    # what the paper's files do not hold: a vehicle, a title that needs escaping, both booleans
    sc = load_scenario("s1_nominal")
    sc.title, sc.vehicle = 'the "tank" at C:\\AUV', "bluerov2"
    sc.parameters.setdefault("plant", {}).update(noise=False)
    sc.parameters.setdefault("controller", {}).update({"controlled.x": True})
    text = dump_scenario(sc)
    assert 'title = "the \\"tank\\" at C:\\\\AUV"' in text and 'vehicle = "bluerov2"' in text
    assert '"noise" = false' in text and '"controlled.x" = true' in text
    (tmp_path / "more.toml").write_text(text)
    again = load_scenario(tmp_path / "more.toml")
    assert (again.title, again.vehicle, again.parameters) == (sc.title, sc.vehicle, sc.parameters)


def test_a_scenarios_vehicle_is_a_named_set_or_a_file_beside_the_scenario_and_its_own_values_win(tmp_path,
                                                                                                   monkeypatch):
    from plant.parameters import VEHICLE_DIR, parameter_set

    monkeypatch.chdir(tmp_path)  # relative files are found beside the scenario, not where it is run
    heavy = json.loads((VEHICLE_DIR / "bluerov2_heavy.json").read_text())
    heavy["parameters"]["m"]["value"] = 12.5
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.json").write_text(json.dumps(heavy))
    sc = load_scenario("s1_nominal")
    sc.vehicle, sc.parameters["plant"] = "bluerov2_heavy", {"noise": False}
    assert sc.plant_values() == {**parameter_set("bluerov2_heavy"), "noise": False}
    sc.vehicle = "mine.json"
    (tmp_path / "sub" / "s.toml").write_text(dump_scenario(sc))
    beside = load_scenario(tmp_path / "sub" / "s.toml")
    assert beside.plant_values() == {**parameter_set(tmp_path / "sub" / "mine.json"), "noise": False}
    assert beside.plant_values()["m"] == 12.5
    heavy["parameters"]["m"]["value"] = 7.0
    (tmp_path / "mine.json").write_text(json.dumps(heavy))
    assert dataclasses.replace(sc, source="<memory>").plant_values()["m"] == 7.0  # made in memory: from here
    (tmp_path / "sub" / "mine.json").unlink()
    with pytest.raises(ScenarioError) as err:
        beside.plant_values()
    assert str(err.value) == f"{tmp_path / 'sub' / 's.toml'}: vehicle: no vehicle parameter set " \
                             f"'{tmp_path / 'sub' / 'mine.json'}' (known: bluerov2_heavy, leonard)"


def test_build_system_takes_the_vehicle_types_the_values_and_names_the_fmus_beside_their_base(fmu_dir, tmp_path):
    from plant.parameters import parameter_set

    sc = load_scenario("s1_nominal")
    sc.vehicle, sc.parameters["plant"] = "bluerov2_heavy", {"seed": 3}
    sc.parameters["controller"] = {"Kp.z": 4}
    system = build_system(sc, "PD", fmu_dir)
    plant, controller = system.component("plant").parameters, system.component("controller").parameters
    assert plant == {**parameter_set("bluerov2_heavy"), "seed": 3}
    assert controller["Kp.z"] == 4.0 and type(controller["Kp.z"]) is float  # a Real, whatever was written
    assert (controller["law"], controller["Ts"]) == (0, 0.05)
    assert [c.source for c in system.components] == [f"{m}.fmu" for m in
                                                     ("StaController", "AuvPlant", "Trajectory", "Disturbance")]
    for value in (True, "heavy"):
        sc.parameters["controller"] = {"Kp.z": value}
        with pytest.raises(ScenarioError) as err:
            build_system(sc, "PD", fmu_dir)
        assert str(err.value) == f"{sc.source}: parameters.controller.Kp.z = {value!r} must be Real"
    with pytest.raises(ScenarioError) as err:
        build_system(sc, "LQR", fmu_dir)
    assert str(err.value) == "unknown law 'LQR'; known laws: PD, PID, RPD, BS, RBS"
    with pytest.raises(ScenarioError) as err:
        build_system(sc, "PD", tmp_path)
    assert str(err.value) == f"FMU for 'controller' not found at {tmp_path / 'StaController.fmu'}; run " \
                             "'auv-cosim build' first"


SCENARIO_FAULTS = {
    'name = ': "not valid TOML (Invalid value (at end of document))",
    'name = "x"\nspeed = 3': "unknown field ['speed']; fields are ['changes', 'fmus', 'laws', 'name', "
                              "'parameters', 'step_size', 'stop_time', 'title', 'vehicle']",
    'title = "no name"': "the field 'name' is missing",
    'name = "a/b"': "name = 'a/b' must be a plain file name (letters, digits, '_', '.', '+', '-'; no '/' or '..')",
    'name = "x"\nstop_time = -1': "stop_time = -1 must be a positive number",
    'name = "x"\nstop_time = 10.0\nstep_size = 0.3':
        "step_size = 0.3 does not divide stop_time = 10.0 (33.3333 steps): use stop_time = 9.9 or 10.2, or "
        "step_size = 0.294118 or 0.285714",  # 33 x 0.3 and 34 x 0.3; 10 / 34 and 10 / 35
    'name = "x"\nstop_time = 0.05\nstep_size = 0.1':
        "step_size = 0.1 does not divide stop_time = 0.05 (0.5 steps): use stop_time = 0.1, or step_size = 0.05 or "
        "0.025",  # no stop time of zero steps is offered
    'name = "x"\nlaws = "PD"': "laws = 'PD' must be a list of law names",
    'name = "x"\nlaws = ["PD", 3]': "laws = ['PD', 3] must be a list of law names",
    'name = "x"\nlaws = ["LQR"]': "laws: unknown law 'LQR'; known laws: PD, PID, RPD, BS, RBS",
    'name = "x"\nlaws = []': "laws: at least one law is needed",
    'name = "x"\nvehicle = 3': "vehicle = 3 must be a parameter set's name or JSON file",
    'name = "x"\nparameters = 3': "'parameters' must be tables [parameters.<component>]",
    'name = "x"\n[parameters]\nm = 3': "'parameters' must be tables [parameters.<component>]",
    'name = "x"\n[parameters.rudder]\nangle = 3': "parameters: unknown component ['rudder']; components are "
                                                   "controller, plant, trajectory, disturbance",
}


@pytest.mark.parametrize("text", SCENARIO_FAULTS)
def test_each_fault_of_a_scenario_file_is_named_with_the_file(text, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value) == f"{path}: {SCENARIO_FAULTS[text]}"


def test_a_scenario_takes_its_defaults_and_its_given_values_and_text_is_named_as_text():
    from cosim.scenario import parse_scenario

    bare = parse_scenario('name = "x"')
    assert (bare.title, bare.vehicle, bare.laws, bare.stop_time, bare.step_size, bare.parameters, bare.source) == \
        ("", None, ["PD", "PID", "RPD"], 70.0, 0.05, {}, "<text>")
    given = parse_scenario('name = "x"\ntitle = "t"\nlaws = ["BS"]\nstop_time = 2.0\nstep_size = 0.1\n'
                           '[parameters.plant]\nm = 30.0', "here.toml")
    assert (given.title, given.laws, given.stop_time, given.step_size, given.parameters, given.source) == \
        ("t", ["BS"], 2.0, 0.1, {"plant": {"m": 30.0}}, "here.toml")
    with pytest.raises(ScenarioError, match=r"^<text>: laws: at least one law is needed$"):
        parse_scenario('name = "x"\nlaws = []')
    with pytest.raises(ScenarioError) as err:
        load_scenario("s9_unknown")
    assert str(err.value) == "no scenario 's9_unknown': not a file, nor one of bluerov2_nominal, current_45deg, " \
                             "depth_sensor_freeze, fault_vertical_thruster, s1_nominal, s2_parametric, s3_payload, " \
                             "s4_pushes"


def test_a_horizon_names_the_value_that_is_not_a_positive_number():
    from cosim.scenario import check_horizon

    for stop, step, key, value in ((-1.0, 0.05, "stop_time", "-1.0"), (10.0, True, "step_size", "True"),
                                   (0, 0.05, "stop_time", "0"), (10.0, 0.0, "step_size", "0.0"),
                                   (math.nan, 0.05, "stop_time", "nan"), (10.0, "0.05", "step_size", "'0.05'")):
        with pytest.raises(ScenarioError) as err:
            check_horizon(stop, step)
        assert str(err.value) == f"{key} = {value} must be a positive number"
    assert check_horizon(10, 0.05) == 200 and check_horizon(0.05, 0.05) == 1
    assert check_horizon(100 + 5e-8, 0.5) == 200  # within 1e-9 of the stop time, relative


def test_a_toml_file_is_read_from_its_path_when_no_text_is_given(tmp_path):
    from cosim.scenario import read_toml

    (tmp_path / "f.toml").write_text('a = 1\n[b]\nc = "d"\n')
    assert read_toml(tmp_path / "f.toml", {"a", "b"}, ("a",), ValueError) == {"a": 1, "b": {"c": "d"}}


def test_a_scenario_without_a_vehicle_or_plant_values_gives_the_plant_nothing():
    assert Scenario("bare").plant_values() == {}


@pytest.mark.parametrize("name", ["a/b", "a..b", "..", "", 5, None, "-x"])
def test_a_name_that_would_not_be_a_plain_file_name_is_refused(name):
    from cosim.scenario import check_name

    with pytest.raises(ScenarioError) as err:
        check_name(name)
    assert str(err.value) == f"name = {name!r} must be a plain file name (letters, digits, '_', '.', '+', '-'; " \
                             "no '/' or '..')"
    assert check_name("s1_nominal.v2+b-c") == "s1_nominal.v2+b-c"


def test_ssd_round_trips_through_the_master(fmu_dir, tmp_path):
    system = system_for(fmu_dir, stop=5.0)
    ssd = write_system(system, tmp_path / "sys" / "SystemStructure.ssd")
    text = ssd.read_text()
    for needle in ("<ssd:SystemStructureDescription", 'version="1.0"', "<ssc:Real", "<ssv:ParameterSet",
                   "<ssd:Units>", "baseStepSize"):
        assert needle in text
    back = read_ssd(ssd)
    assert [c.parameters for c in back.components] == [c.parameters for c in system.components]
    assert len(back.connections) == len(system.connections) == 42
    a, b = run_system(system).data, run_system(back).data
    np.testing.assert_array_equal(a["plant.eta.z"], b["plant.eta.z"])


def test_a_user_scenario_file_runs_without_code(fmu_dir, tmp_path):
    path = tmp_path / "heavy.toml"
    path.write_text('name = "heavier"\nlaws = ["RPD"]\nstop_time = 5.0\n[parameters.plant]\nm = 30.0\n'
                    '"eta0.z" = 0.2\nnoise = false\n')
    entries = run(path, out=tmp_path / "out", fmu_dir=fmu_dir, progress=False)
    assert entries["RPD"]["complete"] and (tmp_path / "out" / "heavier" / "RPD.csv").exists()


def test_csv_round_trips_bit_for_bit(tmp_path):
    data = np.zeros(3, dtype=[("time", "f8"), ("a.b", "f8")])
    data["time"] = [0.0, 0.1, 0.2]
    data["a.b"] = [np.pi, -1e-300, 1 / 3]
    back = read_csv(write_csv(data, tmp_path / "x.csv"))
    assert back.dtype.names == data.dtype.names and np.array_equal(back["a.b"], data["a.b"])


def test_same_scenario_and_seed_give_bit_identical_csvs(fmu_dir, tmp_path):
    for out in ("a", "b"):
        run("s1_nominal", laws=["RPD"], out=tmp_path / out, fmu_dir=fmu_dir, stop_time=5.0, progress=False)
    assert (tmp_path / "a/s1_nominal/RPD.csv").read_bytes() == (tmp_path / "b/s1_nominal/RPD.csv").read_bytes()


@pytest.mark.parametrize("scenario", ["s1_nominal", "s2_parametric", "s3_payload", "s4_pushes"])
def test_reference_results_are_unchanged(fmu_dir, scenario):
    """A behaviour change shows up here on purpose: regenerate with AUV_REGENERATE_REFERENCE=1. The files are
    the default coupling's, the paper's loop (what `auv-cosim run` and `paper` run)."""
    data = run_system(system_for(fmu_dir, scenario, stop=30.0, algorithm=DEFAULT_ALGORITHM)).data
    table = np.zeros(len(data), dtype=[(c, "f8") for c in REFERENCE_COLUMNS])
    for c in REFERENCE_COLUMNS:
        table[c] = data[c]
    path = REFERENCE / f"{scenario}_RPD.csv"
    if os.environ.get("AUV_REGENERATE_REFERENCE"):
        write_csv(table, path)
    reference = read_csv(path)
    for c in REFERENCE_COLUMNS:
        np.testing.assert_allclose(table[c], reference[c], rtol=0, atol=1e-9, err_msg=c)


# -- bad input and faults -------------------------------------------------------------------------
def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_missing_and_malformed_system_files_are_named(tmp_path):
    with pytest.raises(SspError, match="no such system structure file"):
        read_ssd(tmp_path / "none.ssd")
    bad = tmp_path / "bad.ssd"
    bad.write_text("<ssd:SystemStructureDescription")
    with pytest.raises(SspError, match=r"bad\.ssd: not well-formed XML"):
        read_ssd(bad)


def _rewired(fmu_dir, tmp_path, old, new):
    ssd = write_system(system_for(fmu_dir, stop=1.0), tmp_path / "s.ssd")
    ssd.write_text(ssd.read_text().replace(old, new, 1))
    return read_ssd(ssd)


@pytest.mark.parametrize("old, new, message", [
    ('endConnector="eta.z"', 'endConnector="eta.depth"',
     "connection plant.y.z -> controller.eta.depth: controller has no variable 'eta.depth'"),
    ('startConnector="y.z" endElement="controller"', 'startConnector="y.depth" endElement="controller"',
     "connection plant.y.depth -> controller.eta.z: plant has no variable 'y.depth'"),
    ('startElement="plant" startConnector="y.x"', 'startElement="plant" startConnector="tau.X"',
     "connection plant.tau.X -> controller.eta.x: the start 'tau.X' is an input, not an output"),
    ('endElement="controller" endConnector="eta.x"', 'endElement="controller" endConnector="tau.X"',
     "connection plant.y.x -> controller.tau.X: the end 'tau.X' is an output, not an input"),
])
def test_a_connection_the_fmus_cannot_make_is_named_before_anything_runs(fmu_dir, tmp_path, old, new, message):
    system = _rewired(fmu_dir, tmp_path, old, new)
    with pytest.raises(CosimError) as err:
        run_system(system)
    assert str(err.value) == message


def test_run_system_refuses_what_it_cannot_run_and_runs_from_the_systems_start(fmu_dir):
    system = system_for(fmu_dir, stop=1.0, step=0.1)
    with pytest.raises(CosimError) as err:
        run_system(system, "rk4")
    assert str(err.value) == "unknown algorithm 'rk4'; choose one of jacobi, gauss-seidel"
    for step, shown in ((0.0, "0.0"), (-0.1, "-0.1"), (math.inf, "inf")):
        with pytest.raises(CosimError) as err:
            run_system(dataclasses.replace(system, step_size=step))
        assert str(err.value) == f"step size {shown} must be > 0"
    with pytest.raises(CosimError) as err:
        run_system(system, stop_time=0.0)
    assert str(err.value) == "stop time 0.0 must be after the start time 0.0"
    late = dataclasses.replace(system, start_time=1.0, stop_time=2.0)
    assert run_system(late).data["time"].tolist() == (1.0 + 0.1 * np.arange(11)).tolist()
    assert run_system(late, stop_time=1.5).data["time"][-1] == 1.5


@pytest.mark.parametrize("build", ["fmus", "fmus3"])
def test_a_run_started_later_gives_the_references_and_pushes_of_its_own_times(build, request):
    """The sources (trajectory, disturbance) are functions of time: from a start at 9 s, during the first push
    (10 s) and the first depth ramp (from 5 s), they give what a run from 0 s gave at the same times."""
    pushes = system_for(request.getfixturevalue(build)["AuvPlant"].parent, scenario="s4_pushes", stop=12.0)
    whole = run_system(pushes).data[180:]  # from t = 9 s
    late = run_system(dataclasses.replace(pushes, start_time=9.0)).data
    np.testing.assert_allclose(late["time"], whole["time"], rtol=0, atol=1e-12)
    sources = [c for c in whole.dtype.names if c.startswith(("trajectory.", "disturbance."))]
    assert np.ptp(late["disturbance.w.Z"]) > 5.0 and np.ptp(late["trajectory.eta_d.z"]) > 0.05
    for column in sources:
        np.testing.assert_allclose(late[column], whole[column], rtol=1e-9, atol=1e-12, err_msg=column)


def test_timings_say_how_long_loading_and_the_loop_took(fmu_dir):
    timings = {}
    start = time.perf_counter()
    run_system(system_for(fmu_dir, stop=1.0), timings=timings)
    wall = time.perf_counter() - start
    assert set(timings) == {"load", "loop"}  # per call only when asked for
    assert 0.0 < timings["load"] and 0.0 < timings["loop"] and timings["load"] + timings["loop"] < wall


def test_ctrl_c_while_the_fmus_load_is_taken_once_they_are_loaded(fmu_dir, monkeypatch):
    """Taken inside an FMU's Python (its bundle import, its initialisation), it would be a failed call."""
    import signal

    import cosim.master as master

    made, closed = [], []

    class Watched(master.FmuInstance):
        def __init__(self, path, name, *args):
            if not made:
                signal.raise_signal(signal.SIGINT)
            super().__init__(path, name, *args)
            made.append(name)

        def close(self):
            closed.append(self.name)
            super().close()

    monkeypatch.setattr(master, "FmuInstance", Watched)
    with pytest.raises(KeyboardInterrupt):
        run_system(system_for(fmu_dir, stop=1.0))
    assert made == ["controller", "plant", "trajectory", "disturbance"] and closed == made


def test_ctrl_c_during_a_run_stops_it_at_the_next_step(fmu_dir):
    import signal

    seen = []

    def progress(t, end):
        seen.append(t)
        if len(seen) == 3:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        run_system(system_for(fmu_dir, stop=1.0), progress=progress)
    assert len(seen) == 3


def test_parameters_an_fmu_does_not_have_or_of_the_wrong_type_are_named(tmp_path, fmu_dir):
    cases = {'name = "x"\n[parameters.plant]\nmass = 3.0\n': "'mass' is not a parameter of AuvPlant",
             'name = "x"\n[parameters.plant]\nseed = 1.5\n': "seed = 1.5 must be Integer"}
    for i, (text, needle) in enumerate(cases.items()):
        path = tmp_path / f"s{i}.toml"
        path.write_text(text)
        with pytest.raises(ScenarioError, match=needle):
            build_system(load_scenario(path), "RPD", fmu_dir)


def test_cli_reports_bad_input_without_traceback(fmu_dir, tmp_path):
    res = cli("run", "--law", "LQR", "--fmus", str(fmu_dir), "--out", str(tmp_path))
    assert res.returncode == 2
    assert res.stderr.splitlines()[0].startswith("auv-cosim: error:") and "LQR" in res.stderr
    assert "Traceback" not in res.stderr
    res = cli("run", "--scenario", str(tmp_path / "missing.toml"), "--fmus", str(fmu_dir))
    assert res.returncode == 2 and "no scenario" in res.stderr


def test_fmu_failure_mid_run_keeps_the_log_and_marks_it_incomplete(fmu_dir, tmp_path):
    scenario = tmp_path / "tipping.toml"
    # CG above CB: the vehicle tips over and reaches the Euler singularity after a few seconds
    scenario.write_text('name = "tipping"\nlaws = ["PD"]\nstop_time = 30.0\n[parameters.plant]\n'
                        'zG = -0.05\nzB = 0.05\n"eta0.theta" = 0.3\n"eta0.z" = 0.2\n')
    res = cli("run", "--scenario", str(scenario), "--fmus", str(fmu_dir), "--out", str(tmp_path / "out"), "--quiet")
    assert res.returncode == 1, res.stderr
    assert "INCOMPLETE" in res.stderr and "Euler singularity" in res.stderr and "Traceback" not in res.stderr
    entry = read_summary(tmp_path / "out")["tipping"]["PD"]
    assert entry["complete"] is False and "t = " in entry["error"]
    log = read_csv(tmp_path / "out" / "tipping" / "PD.csv")
    assert 1 < len(log) < 601 and log["time"][-1] == pytest.approx(entry["stop_time"])
    assert np.all(np.isfinite(log["plant.eta.theta"]))
    # every FMU was freed: the same process runs the next system normally
    assert run_system(system_for(fmu_dir, stop=1.0)).complete


# -- the paper, end to end ------------------------------------------------------------------------
def test_paper_reproduction_end_to_end(fmu_dir, tmp_path):
    out = tmp_path / "paper"
    res = cli("paper", "--out", str(out), "--fmus", str(fmu_dir), "--quiet")
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr, res.stderr  # the gain sweep's points below the bound are one line of tables
    assert "4 of those points (0.0625, 0.125, 0.25, 0.5 x) are below Levant's bound" in res.stdout
    one = cli("run", "--scenario", "s2_parametric", "--law", "RPD", "--out", str(tmp_path / "run"), "--fmus",
              str(fmu_dir), "--quiet")
    assert one.returncode == 0 and "warning" not in one.stderr, one.stderr
    assert read_summary(tmp_path / "run")["s2_parametric"]["RPD"]["rmse"] == \
        read_summary(out)["s2_parametric"]["RPD"]["rmse"]  # a one-off run is the table's cell
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert len(figures) == 8 and "observer_gain_tradeoff.png" in figures, figures
    tables = (out / "tables.md").read_text()
    assert all(f"Table {n}" in tables for n in (2, 3, 4, 5))
    from cosim.docs import DOCS, PAPER, blocks, paper_tables

    assert blocks((DOCS / "paper.md").read_text())[PAPER] == paper_tables(out), \
        "docs/paper.md's tables are stale: python -m cosim.docs --paper results/paper"
    s = read_summary(out)
    rm = {sc: {law: v["rmse"] for law, v in laws.items()} for sc, laws in s.items()}
    print({sc: {law: round(v["z"], 4) for law, v in laws.items()} for sc, laws in rm.items()})
    # the paper's findings that its physics explain (scenario 1's RPD < PD in depth is not one here: with
    # the gains scenario 4's pushes need, the sensor noise through d_hat costs RPD as much as the model
    # error costs PD; docs/paper.md, "Results beside the paper")
    assert rm["s1_nominal_noise_free"]["RPD"]["z"] < rm["s1_nominal"]["PD"]["z"] / 5
    assert rm["s2_parametric"]["RPD"]["z"] < rm["s2_parametric"]["PD"]["z"] / 5
    assert rm["s2_parametric"]["RBS"]["z"] < rm["s2_parametric"]["BS"]["z"] / 5
    pd2 = read_csv(out / "s2_parametric" / "PD.csv")
    hold = (pd2["time"] > 28) & (pd2["time"] < 35)  # PD's constant error under the floater
    error = pd2["plant.eta.z"][hold] - pd2["trajectory.eta_d.z"][hold]
    assert np.all(error < -0.05) and np.ptp(error) < 0.01
    rpd3 = read_csv(out / "s3_payload" / "RPD.csv")
    hanging = rpd3["plant.rope.T"] > 0
    step = np.mean(rpd3["controller.d_hat.z"][hanging]) - np.mean(rpd3["controller.d_hat.z"][~hanging])
    print(f"scenario 3: d_hat_z is {step:.4f} m/s2 higher while the payload hangs (2.87 N / 28 kg = 0.102)")
    assert step == pytest.approx(2.8677 / 28.0, rel=0.25)
    if os.environ.get("AUV_KEEP_PAPER"):
        shutil.copytree(out, os.environ["AUV_KEEP_PAPER"], dirs_exist_ok=True)


# -- what the FMU driver makes of what an FMU logs -----------------------------------------------------
def test_a_failure_names_the_last_three_warnings_errors_or_fatals_logged_during_the_call(fmus):
    from cosim.fmu import FmuInstance

    with FmuInstance(fmus["Trajectory"], "told") as f:
        seen = len(f.messages)
        f.messages += [("ok", "fine"), ("warning", "w1"), ("error", "e2"), ("fatal", "f3"), ("warning", "w4"),
                       ("ok", "also fine")]
        f.time = 1.25
        text = f._describe("doStep", seen, "fmi2DoStep returned error")
    assert text == "told (Trajectory.fmu): doStep failed at t = 1.2500 s: e2; f3; w4"
    with FmuInstance(fmus["Trajectory"], "quiet") as f:
        assert f._describe("doStep", len(f.messages), "fmi2DoStep returned error").endswith(
            ": fmi2DoStep returned error")  # nothing logged: the status is the reason


def test_logged_messages_are_routed_by_instance_and_kept_whatever_their_bytes_or_status():
    from cosim.fmu import _ROUTES, _route

    _route(None, b"routed \xff", 0, b"logAll", b"caf\xc3\xa9 \xff")
    _route(None, None, 7, b"logAll", None)
    _route(None, b"routed \xff", 3, b"logAll", b"second")
    _route(None, None, 6, b"logAll", b"")
    _route(None, None, -1, b"logAll", b"")
    assert _ROUTES.pop("routed \ufffd") == [("ok", "caf\u00e9 \ufffd"), ("error", "second")]
    assert _ROUTES.pop("") == [("7", ""), ("6", ""), ("-1", "")]


@pytest.mark.parametrize("logged, shown", [
    ("Fatal py exception encountered: [doStep] PyObject_CallMethod\nValueError('m = -1 must be > 0')",
     "m = -1 must be > 0"),
    ("Fatal py exception encountered: [init]\nRuntimeError('no model')", "no model"),
    ("Fatal py exception encountered: [doStep]\n  File \"model.py\", line 3\nValueError('the last line')",
     "the last line"),
    ("Fatal py exception encountered: [doStep]\nFloatingPointError('overflow')", "overflow"),
    ("Fatal py exception encountered: [doStep]\nKeyError('tau.Q')", "KeyError('tau.Q')"),
    ("  a message of our own FMUs  ", "a message of our own FMUs"),
])
def test_a_foreign_pythonfmu_exception_is_shown_as_its_own_text(logged, shown):
    """What pythonfmu's binary logs when another project's FMU lets an exception cross FMI."""
    from cosim.fmu import _clean

    assert _clean(logged) == shown


# -- metrics and result files on arrays made by hand -------------------------------------------------
def _track(time, z, z_d, psi=None, psi_d=None, tau_z=None) -> np.ndarray:
    names = ["time", "plant.eta.z", "trajectory.eta_d.z", "plant.eta.psi", "trajectory.eta_d.psi",
             "plant.tau_applied.Z"]
    data = np.zeros(len(time), dtype=[(n, "f8") for n in names])
    for name, column in zip(names, (time, z, z_d, psi, psi_d, tau_z)):
        if column is not None:
            data[name] = column
    return data


def test_tracking_errors_keep_their_sign_and_angles_wrap_to_the_nearest_turn():
    from cosim.metrics import tracking_error

    d = _track([0.0, 1.0, 2.0], [0.5, 0.1, 0.3], [0.4, 0.3, 0.3], psi=[2 * np.pi - 0.1, 0.2, -3.0],
               psi_d=[0.0, 0.1, 3.0])
    np.testing.assert_allclose(tracking_error(d, "z"), [0.1, -0.2, 0.0], atol=1e-15)
    # 2 pi - 0.1 against 0 is 0.1 rad short of the target; -3 against 3 is 2 pi - 6 = 0.283 rad past it
    np.testing.assert_allclose(tracking_error(d, "psi"), np.degrees([-0.1, 0.1, 2 * np.pi - 6.0]), atol=1e-12)


def test_rmse_divides_by_the_horizon_and_chatter_is_the_rms_of_the_force_steps():
    from cosim.metrics import _plain, chatter, rmse

    late = _track([10.0, 10.5, 11.0, 11.5, 12.0], [0.3] * 5, [0.2] * 5, tau_z=[0.0, 1.0, 0.0, 2.0, 2.0])
    assert rmse(late, "z") == pytest.approx(0.1, rel=1e-12)  # a run that starts at 10 s: T = 2 s
    assert chatter(late, "z") == pytest.approx(np.sqrt((1 + 1 + 4 + 0) / 4), rel=1e-12)
    assert [_plain(x) for x in (None, math.nan, math.inf, -math.inf, 2, 0.5)] == [None] * 4 + [2.0, 0.5]
    assert isinstance(_plain(2), float)


def test_result_files_have_their_names_and_exact_text(tmp_path):
    from cosim.results import read_summary, update_summary

    update_summary(tmp_path, "s1", "PD", {"complete": True})
    update_summary(tmp_path, "s1", "RPD", {"complete": False})
    path = update_summary(tmp_path, "s2", "PD", {"rmse": {"z": 0.5}})
    expected = {"s1": {"PD": {"complete": True}, "RPD": {"complete": False}}, "s2": {"PD": {"rmse": {"z": 0.5}}}}
    assert path == tmp_path / "summary.json" and read_summary(tmp_path) == expected
    assert path.read_text() == json.dumps(expected, indent=2) + "\n"
    table = np.zeros(2, dtype=[("time", "f8"), ("x", "f8")])
    table["x"] = [1.5, 1e-20]
    write_csv(table, tmp_path / "t.csv")
    assert (tmp_path / "t.csv").read_text() == "time,x\n0,1.5\n0,9.9999999999999995e-21\n"
    write_csv(table[:0], tmp_path / "empty.csv")
    assert (tmp_path / "empty.csv").read_text() == "time,x\n"
    assert len(read_csv(tmp_path / "empty.csv")) == 0
    write_csv(table[1:], tmp_path / "one.csv")  # one row is still a table
    assert read_csv(tmp_path / "one.csv").tolist() == [(0.0, 1e-20)]


def test_a_result_that_cannot_be_written_is_named_and_leaves_no_staged_file(tmp_path):
    from cosim.results import OutputError, write_atomically

    (tmp_path / "taken").mkdir()
    (tmp_path / "file").write_text("x")
    for target, reason in ((tmp_path / "taken", "Is a directory"), (tmp_path / "file" / "a.csv", "File exists")):
        with pytest.raises(OutputError) as err:
            write_atomically(target, "text")
        assert str(err.value) == f"cannot write {target}: {reason}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "taken"]


def test_the_observer_columns_are_added_only_for_our_controller_and_from_two_rows(fmu_dir):
    from cosim.observer import analyse
    from cosim.ssp import System

    system = system_for(fmu_dir, stop=0.1)
    data = run_system(system).data
    assert len(data) == 3
    assert "observer.d.z" in analyse(data[:2], system).dtype.names  # two rows are enough
    assert analyse(data[:1], system).dtype.names == data.dtype.names
    foreign = System("no_controller", [c for c in system.components if c.name != "controller"], [])
    assert analyse(data, foreign).dtype.names == data.dtype.names


def test_the_truth_uses_the_controllers_nominal_model_as_bound():
    from cosim.observer import nominal_model

    values = {"nominal.m": 31.0, "nominal.Ix": 0.4, "nominal.Iy": 0.8, "nominal.Iz": 0.7, "nominal.W": 300.0,
              "nominal.B": 310.0, "nominal.zB": -0.03, **{f"nominal.d.{f}": 1.0 + i for i, f in enumerate("XYZKMN")}}
    model = nominal_model(values)
    assert (model.m, model.Ix, model.Iy, model.Iz, model.W, model.B, model.zB, tuple(model.d)) == \
        (31.0, 0.4, 0.8, 0.7, 300.0, 310.0, -0.03, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))


def test_campaign_metric_names_give_the_metric_and_its_unit():
    from cosim.metrics import chatter, compute_metric, rmse, unit

    d = _track([0.0, 0.5, 1.0], [0.3, 0.25, 0.2], [0.2] * 3, psi=[0.1, 0.0, 0.0], psi_d=[0.0] * 3,
               tau_z=[0.0, 2.0, 1.0])
    assert compute_metric(d, "rmse.z") == rmse(d, "z") and compute_metric(d, "chatter.z") == chatter(d, "z")
    assert compute_metric(d, "rmse.psi") == rmse(d, "psi")
    assert [unit(n) for n in ("rmse.z", "rmse.psi", "int.z", "int.psi", "chatter.z", "d_rms.z", "d_rms.psi",
                              "d_converge.z")] == ["m", "deg", "N s", "N m s", "N", "m/s2", "rad/s2", "s"]
    log = _three_events_log()
    assert [compute_metric(log, f"d_{k}.z") for k in ("converge", "max", "outside")] == [2.375, 0.5, 0.0625]


def _three_events_log():
    from .test_observer_truth import _three_events

    return _three_events()


def test_an_ssp_archive_carries_the_system_and_its_fmus_and_runs_as_the_ssd_does(fmu_dir, tmp_path, monkeypatch):
    from cosim.ssp import pack_ssp

    monkeypatch.chdir(tmp_path)  # nothing may be read from, or left in, where the command runs

    ssd = write_system(system_for(fmu_dir, stop=1.0, step=0.1), tmp_path / "s.ssd")
    archive = pack_ssp(ssd, tmp_path / "s.ssp")
    system = read_ssd(archive)
    assert (system.start_time, system.stop_time, system.step_size) == (0.0, 1.0, 0.1)
    assert {i.compress_type for i in zipfile.ZipFile(archive).infolist()} == {zipfile.ZIP_DEFLATED}
    assert sorted(Path(c.source).name for c in system.components) == sorted(p.name for p in fmu_dir.glob("*.fmu"))
    assert all(c.source.startswith("resources/") for c in system.components)
    assert system.connections == read_ssd(ssd).connections
    np.testing.assert_array_equal(run_system(system).data, run_system(read_ssd(ssd)).data)
    packed = ET.fromstring(zipfile.ZipFile(archive).read("SystemStructure.ssd"))
    units = {el.get("unit") for el in packed.iter(SSC + "Real")}
    assert {"m", "rad", "N", "N.m"} <= units  # the connectors keep their types and units
    root = ET.parse(ssd).getroot()
    connector = _first(root, "Connector")  # SSP lets a connector leave its type out: we cannot pack that
    connector.remove(connector[0])
    (tmp_path / "untyped.ssd").write_bytes(ET.tostring(root))
    with pytest.raises(SspError) as err:
        pack_ssp(tmp_path / "untyped.ssd", tmp_path / "untyped.ssp")
    assert str(err.value) == "no type known for controller.eta.x; is it a variable of resources/StaController.fmu?"


def test_timing_every_call_reports_each_kind_per_component_inside_the_loop(fmu_dir):
    timings = {}
    run_system(system_for(fmu_dir, stop=1.0), timings=timings, time_calls=True)
    per_call = {k: v for k, v in timings.items() if "." in k}
    assert {f"{kind}.{c}" for kind in ("doStep", "getReal") for c in ("plant", "controller")} <= set(per_call)
    assert all(v > 0.0 for v in per_call.values()) and sum(per_call.values()) < timings["loop"]


def test_fmu_bytes_become_one_folder_per_content(fmus, tmp_path, monkeypatch):
    from cosim.fmu import materialize

    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))  # a machine where no worker has written yet
    blobs = {p.name: p.read_bytes() for p in fmus.values()}
    folder = materialize(blobs)
    assert folder.parent == tmp_path / "auv-cosim-fmus"
    assert materialize(dict(reversed(list(blobs.items())))) == folder  # the same content, the same folder
    assert {p.name: p.read_bytes() for p in folder.glob("*.fmu")} == blobs
    other = materialize({"AuvPlant.fmu": blobs["AuvPlant.fmu"]})
    assert other != folder and [p.name for p in other.iterdir()] == ["AuvPlant.fmu"]


VERSIONS = pytest.mark.parametrize("build, api", [
    ("fmus", {"get": "getReal", "raw": "fmi2GetReal", "set": "setReal", "state": "FMUstate"}),
    ("fmus3", {"get": "getFloat64", "raw": "fmi3GetFloat64", "set": "setFloat64", "state": "FMUState"}),
])


@VERSIONS
def test_a_raw_call_fails_on_a_status_worse_than_a_warning_or_on_an_error_logged_during_it(build, api, request):
    from cosim.fmu import FmuError, FmuInstance

    with FmuInstance(request.getfixturevalue(build)["Trajectory"], "judged") as f:
        method = f._api.getter
        f.messages.append(("error", "logged before the call"))  # not this call's
        seen = len(f.messages)
        f.messages += [("ok", "fine"), ("warning", "noted")]
        for status in (0, 1):  # ok and warning pass
            f._check(method, status, seen)
        for status, name in ((2, "discard"), (3, "error"), (4, "fatal"), (9, "9")):
            with pytest.raises(FmuError) as failed:
                f._check(method, status, len(f.messages))  # nothing logged: the status is the reason
            assert str(failed.value) == f"judged (Trajectory.fmu): {api['get']} failed at t = 0.0000 s: " \
                                        f"{api['raw']} returned {name}"
        for level in ("error", "fatal"):  # returned ok, but logged as failing
            f.messages.append((level, f"{level} during the call"))
            with pytest.raises(FmuError, match=f": {level} during the call$"):
                f._check(method, 0, len(f.messages) - 1)


@VERSIONS
def test_every_call_of_the_driver_is_named_when_it_fails(build, api, request):
    from cosim.fmu import FmuError, FmuInstance

    with FmuInstance(request.getfixturevalue(build)["AuvPlant"], "named", {"noise": False}) as f:
        where = r"named \(AuvPlant.fmu\): "
        with pytest.raises(FmuError, match=where + api["set"] + " failed at t = 0.0000 s: .*'eta.z' is an output"):
            f.set(["eta.z"], [1.0])
        with pytest.raises(FmuError) as err:
            f.get_real([99999])  # only this call's message, not the refusal before it
        assert str(err.value) == f"named (AuvPlant.fmu): {api['get']} failed at t = 0.0000 s: AuvPlant 'named': " \
                                 f"{api['get']}: value reference 99999 is not a variable of AuvPlant"
        with pytest.raises(FmuError, match=where + f"set{api['state']} failed .*UnpicklingError"):
            f.set_state(f.deserialize_state(b"not a state"))
        f.do_step(0.05, time=2.0)
        assert f.time == 2.05  # a step from the time given, not from where the instance was
        f.set(["tau.Z"], [math.nan])
        with pytest.raises(FmuError, match=where + "doStep failed at t = 2.0500 s: .*tau.Z = nan"):
            f.do_step(0.05)


@VERSIONS
def test_what_the_shim_may_set_follows_the_phase_and_any_set_of_references_reads_right(build, api, request):
    """The shim's table (fmus/table.py, Values) lets it set a parameter before initialisation and refuses the
    same reference after it; any sets of outputs read what one read of all gives."""
    from cosim.fmu import FmuError, FmuInstance

    with FmuInstance(request.getfixturevalue(build)["AuvPlant"], "resolved", {"m": 12.5, "noise": False}) as f:
        assert f.get(["m"]).tolist() == [12.5]
        with pytest.raises(FmuError, match="parameter 'm' is fixed"):
            f.set_parameters({"m": 13.0})
        f.do_step(0.05, time=0.0)
        outputs = f.names("output")
        every = dict(zip(outputs, f.get(outputs)))
        for names in [outputs[i:i + k] for k in (1, 2, 5) for i in range(len(outputs) - k)]:
            assert f.get(names).tolist() == [every[n] for n in names]
        assert f.get(outputs[::-1]).tolist() == [every[n] for n in outputs[::-1]]


@VERSIONS
def test_an_fmu_without_its_slave_script_is_refused_with_the_reason_and_the_host_lives_on(build, api, request,
                                                                                          tmp_path):
    """Both runtimes' binaries call a NULL class, a segmentation fault of the host, for such an FMU."""
    from cosim.fmu import FmuError, FmuInstance

    fmu, script = request.getfixturevalue(build)["AuvPlant"], re.compile(r"resources/auvplant_[0-9a-f]+_fmu\.py")
    broken = tmp_path / "AuvPlant.fmu"
    with zipfile.ZipFile(fmu) as whole, zipfile.ZipFile(broken, "w") as part:
        kept = [item for item in whole.infolist() if not script.fullmatch(item.filename)]
        for item in kept:
            part.writestr(item, whole.read(item))
    assert len(kept) == len(zipfile.ZipFile(fmu).infolist()) - 1
    with pytest.raises(FmuError, match=r"^incomplete \(AuvPlant.fmu\): instantiate failed at t = 0.0000 s: the FMU is "
                                       r"incomplete: its slave script /\S+[^/]/resources/auvplant_[0-9a-f]+_fmu\.py "
                                       r"cannot be read$"):
        FmuInstance(broken, "incomplete")
    with FmuInstance(fmu, "whole") as f:  # the host is still here, and a whole FMU runs in it
        f.do_step(0.05)
        with pytest.raises(TypeError):  # a caller's mistake is not the FMU's failure
            f.get_real(["eta.z"])


def test_what_is_not_an_fmu_or_not_its_parameter_is_named_before_any_call(fmus, tmp_path):
    from cosim.fmu import FmuError, FmuInstance

    (tmp_path / "text.fmu").write_text("not an archive")
    with zipfile.ZipFile(tmp_path / "empty.fmu", "w") as z:
        z.writestr("resources/nothing.txt", "")
    description = zipfile.ZipFile(fmus["Trajectory"]).read("modelDescription.xml").decode()
    model_exchange = re.sub(r"<CoSimulation[^>]*>(.*?</CoSimulation>)?", "<ModelExchange modelIdentifier=\"x\"/>",
                            description, flags=re.S)
    with zipfile.ZipFile(tmp_path / "me.fmu", "w") as z:
        z.writestr("modelDescription.xml", model_exchange)
    cases = [(tmp_path / "none.fmu", f"x: FMU file {tmp_path / 'none.fmu'} does not exist (run 'auv-cosim build')"),
             (tmp_path / "text.fmu", f"x: {tmp_path / 'text.fmu'} is not an FMU (not a zip archive)"),
             (tmp_path / "empty.fmu", f"x: {tmp_path / 'empty.fmu'} has no readable modelDescription.xml: "),
             (tmp_path / "me.fmu", "x: me.fmu is not an FMI 2.0 or 3.0 co-simulation FMU (fmiVersion 2.0)")]
    for path, message in cases:
        with pytest.raises(FmuError) as err:
            FmuInstance(path, "x")
        assert str(err.value).startswith(message) and (message.endswith(": ") or str(err.value) == message)
    for values, message in (({"tau.Z": 1.0}, "p: 'tau.Z' is an input, not a parameter"),
                            ({"rudder": 1.0}, "p: AuvPlant.fmu has no variable 'rudder'"),
                            ({"seed": 1.5}, "p: parameter seed is Integer; got 1.5"),
                            ({"seed": True}, "p: parameter seed is Integer; got True"),
                            ({"noise": 1}, "p: parameter noise is Boolean; got 1"),
                            ({"m": "heavy"}, "p: parameter m is Real; got 'heavy'")):
        with pytest.raises(FmuError) as err:
            FmuInstance(fmus["AuvPlant"], "p", values)
        assert str(err.value) == message
    with FmuInstance(fmus["AuvPlant"], "twice", {"seed": 2, "m": 30}) as f:
        f.close()  # and again on leaving the block: closing is safe to repeat
    assert not f._alive


@pytest.mark.parametrize("build", ["fmus", "fmus3"])
def test_closing_an_instance_frees_the_model_inside_the_fmu(build, request):
    import gc

    from cosim.fmu import FmuInstance

    def models() -> int:  # the slave objects the FMU's runtime made, in this process
        gc.collect()
        return sum(type(o).__name__ == "AuvPlant" and type(o).__module__.startswith("auvplant_")
                   for o in gc.get_objects())

    before = models()
    for i in range(3):
        with FmuInstance(request.getfixturevalue(build)["AuvPlant"], f"freed{i}") as f:
            f.do_step(0.05)
            assert models() == before + 1
    assert models() == before


def test_a_call_that_returns_ok_but_logs_an_error_has_failed(fmus):
    from cosim.fmu import FmuError, FmuInstance

    with FmuInstance(fmus["AuvPlant"], "quiet") as f:
        f.messages.append(("warning", "logged before the call"))
        read = f._slave.getReal

        def quietly_failing(vrs):  # an FMU whose status does not say what it logged
            f.messages.append(("error", "a value was lost"))
            return read(vrs)

        f._slave.getReal = quietly_failing
        with pytest.raises(FmuError) as err:
            f.get(["eta.z"])
    assert str(err.value) == "quiet (AuvPlant.fmu): getReal failed at t = 0.0000 s: a value was lost"


def test_a_failing_call_that_logs_nothing_is_explained_by_its_status(fmus):
    from cosim.fmu import _ROUTES, FmuError, FmuInstance

    with FmuInstance(fmus["AuvPlant"], "mute") as f:
        _ROUTES["mute"] = []  # what the FMU logs now goes elsewhere: as an FMU that logs nothing
        with pytest.raises(FmuError) as err:
            f.get_real([99999])
    assert str(err.value) == "mute (AuvPlant.fmu): getReal failed at t = 0.0000 s: fmi2GetReal failed with " \
                             "status 3 (error)."



@VERSIONS
def test_the_loops_raw_calls_move_the_fmu_and_raise_with_its_reason(build, api, request):
    from cosim.fmu import FmuError, FmuInstance

    with FmuInstance(request.getfixturevalue(build)["AuvPlant"], "raw", {"noise": False}) as f:
        write, read, step = f.writer(["tau.Z", "tau.N"]), f.reader(["eta.z", "eta.psi", "tau_applied.Z"]), \
            f.stepper(0.05)
        with pytest.raises(FmuError):
            f.get_real([99999])  # an error logged before: the raw calls judge only what they log themselves
        write([20.0, -2.0])
        step(0.0)
        moved = read()
        assert moved[0] > 0.0 and moved[1] < 0.0 and moved[2] > 0.0 and f.time == 0.05  # down, turning left
        assert read() == moved and read() is not moved  # a new list each time, from the same buffer
        write([math.nan, 0.0])
        with pytest.raises(FmuError, match=r"raw \(AuvPlant.fmu\): doStep failed at t = 0.0500 s: .*tau.Z"):
            step(0.05)
        with pytest.raises(FmuError, match="refusing to step after an earlier failure"):
            step(0.1)
        assert read() == moved  # reading is still allowed, and gives the last good state
        write([0.0, 0.0])  # and so is setting inputs
        with pytest.raises(FmuError, match=f"{api['set']} failed .*'eta.z' is an output"):
            f.writer(["eta.z"])([1.0])


def _first(root, tag: str):
    return next(root.iter(SSD + tag))


def _drop(root, tag: str) -> None:
    for parent in list(root.iter()):
        for child in parent.findall(SSD + tag):
            parent.remove(child)


def _strip(element, *names) -> dict:
    for name in names:
        element.attrib.pop(name)
    return dict(element.attrib)


# edits of a written system's XML tree, and what the reader says of each (None: what it returns instead)
SSD_EDITS = {
    "foreign_root": (lambda r: setattr(r, "tag", "SystemStructureDescription"),
                     "the root element is SystemStructureDescription, not ssd:SystemStructureDescription (SSP 1.0)"),
    "no_system": (lambda r: _drop(r, "System"), "no ssd:System element"),
    "no_source": (lambda r: _strip(_first(r, "Component"), "source"),
                  "an ssd:Component lacks its name or source attribute"),
    "no_name": (lambda r: _strip(_first(r, "Component"), "name"),
                "an ssd:Component lacks its name or source attribute"),
    "same_name": (lambda r: _first(r, "Component").set("name", "plant"),
                  "two components are named 'plant'; every ssd:Component needs its own name"),
    "no_components": (lambda r: _drop(r, "Component"), "the system has no components"),
    "half_connection": (lambda r: _strip(_first(r, "Connection"), "endConnector"),
                        lambda attrib: "an ssd:Connection lacks one of startElement, startConnector, endElement, "
                                       f"endConnector: {attrib}"),
    "map_transformation": (lambda r: ET.SubElement(_first(r, "Connection"), SSC + "MapTransformation"),
                           "ssc:MapTransformation on ['plant', 'y.x', 'controller', 'eta.x'] is not supported"),
}


@pytest.mark.parametrize("edit", SSD_EDITS)
def test_each_fault_of_an_ssd_is_named_with_its_file(fmu_dir, tmp_path, edit):
    change, message = SSD_EDITS[edit]
    root = ET.parse(write_system(system_for(fmu_dir, stop=1.0), tmp_path / "s.ssd")).getroot()
    made = change(root)
    (tmp_path / "bad.ssd").write_bytes(ET.tostring(root))
    with pytest.raises(SspError) as err:
        read_ssd(tmp_path / "bad.ssd")
    assert str(err.value) == f"{tmp_path / 'bad.ssd'}: " + (message(made) if callable(message) else message)


def test_an_ssp_that_is_not_a_zip_or_has_no_system_structure_is_named(tmp_path):
    (tmp_path / "text.ssp").write_text("not an archive")
    with pytest.raises(SspError) as err:
        read_ssd(tmp_path / "text.ssp")
    assert str(err.value) == f"{tmp_path / 'text.ssp'}: not a zip archive, so not an .ssp file"
    with zipfile.ZipFile(tmp_path / "empty.ssp", "w") as z:
        z.writestr("resources/SystemStructure.ssd", "<not at the root/>")
    with pytest.raises(SspError) as err:
        read_ssd(tmp_path / "empty.ssp")
    assert str(err.value) == f"{tmp_path / 'empty.ssp'}: the archive has no SystemStructure.ssd at its root"


def test_an_ssds_name_and_experiment_fall_back_in_order(fmu_dir, tmp_path):
    root = ET.parse(write_system(system_for(fmu_dir, stop=1.0), tmp_path / "s.ssd")).getroot()
    system, experiment = _first(root, "System"), _first(root, "DefaultExperiment")
    system.set("name", "inner")
    root.set("name", "outer")
    experiment.set("startTime", "2.5")
    next(el for el in root.iter() if el.tag.endswith("FixedStepAlgorithm")).set("baseStepSize", "0.1")
    seen = []
    for edit in (lambda: None, lambda: _strip(system, "name"), lambda: _strip(root, "name"),
                 lambda: _strip(experiment, "startTime", "stopTime"), lambda: _drop(experiment, "Annotations")):
        edit()
        (tmp_path / "named.ssd").write_bytes(ET.tostring(root))
        s = read_ssd(tmp_path / "named.ssd")
        seen.append((s.name, s.start_time, s.stop_time, s.step_size))
    assert seen == [("inner", 2.5, 1.0, 0.1), ("outer", 2.5, 1.0, 0.1), ("named", 2.5, 1.0, 0.1),
                    ("named", 0.0, 70.0, 0.1), ("named", 0.0, 70.0, 0.05)]


def test_the_ssd_reader_names_what_is_wrong_and_reads_a_half_given_transformation(fmu_dir, tmp_path):
    text = write_system(system_for(fmu_dir, stop=1.0), tmp_path / "s.ssd").read_text()
    cases = {
        "twice": (text.replace('endConnector="eta.x"', 'endConnector="eta.y"', 1),
                  "input controller.eta.y is fed by two connections, from plant.y.x and from plant.y.y"),
        "unknown": (text.replace('startElement="plant" startConnector="y.x"', 'startElement="rudder" '
                                 'startConnector="y.x"', 1),
                    "connection rudder.y.x -> controller.eta.x names component 'rudder', which is not in the system"),
    }
    for name, (bad, message) in cases.items():
        (tmp_path / f"{name}.ssd").write_text(bad)
        with pytest.raises(SspError) as err:
            read_ssd(tmp_path / f"{name}.ssd")
        assert str(err.value) == f"{tmp_path / name}.ssd: {message}"
    # a LinearTransformation that gives only its factor, or only its offset: the other keeps its default
    for attrib, expected in (({"factor": "3.0"}, (3.0, 0.0)), ({"offset": "0.25"}, (1.0, 0.25))):
        root = ET.fromstring(text)
        first = _first(root, "Connection")
        ET.SubElement(first, SSC + "LinearTransformation", attrib)
        (tmp_path / "lt.ssd").write_bytes(ET.tostring(root))
        con = read_ssd(tmp_path / "lt.ssd").connections[0]
        assert (con.factor, con.offset) == expected


def test_an_integer_given_for_a_real_parameter_is_written_as_a_real(fmu_dir, tmp_path):
    """The SSD writer's own guard, for a System built by hand (build_system converts already)."""
    from cosim.scenario import variable_types
    from cosim.ssp import Component, System, write_ssd

    fmus = {"plant": fmu_dir / "AuvPlant.fmu"}
    system = System("ints", [Component("plant", str(fmus["plant"]), {"m": 28, "seed": 4, "noise": False})], [])
    root = ET.parse(write_ssd(system, tmp_path / "s.ssd", variable_types(fmus))).getroot()
    values = {p.get("name"): (p[0].tag.split("}")[1], p[0].get("value"))
              for p in root.iter(SSV + "Parameter")}
    assert values == {"m": ("Real", "28.0"), "seed": ("Integer", "4"), "noise": ("Boolean", "false")}
    assert read_ssd(tmp_path / "s.ssd").component("plant").parameters == {"m": 28.0, "seed": 4, "noise": False}


def test_the_ssd_writer_declares_each_connector_parameter_and_unit_it_uses(tmp_path):
    """A System built by hand, with types given for some variables only: what the file says of each."""
    from cosim.ssp import Component, System, write_ssd

    types = {("a", "y"): ("output", "Real", "deg"), ("b", "u"): ("input", "Real", "N"),
             ("b", "gain"): ("parameter", "Real", "N"), ("b", "spare"): ("output", "Real", "kg")}
    system = System("by_hand", [Component("a", "a.fmu", {}),
                                Component("b", "b.fmu", {"gain": 2, "n": 3, "on": True, "label": "x"})],
                    [Connection("a", "y", "b", "u")], 1.0, 3.0, 0.25)
    text = write_ssd(system, tmp_path / "s.ssd", types).read_text()
    assert text.startswith("<?xml version='1.0' encoding='utf-8'?>\n<ssd:SystemStructureDescription")
    root = ET.fromstring(text)
    assert (root.get("version"), root.get("name"), root.get("generationTool")) == ("1.0", "by_hand", "auv-cosim")
    comps = {c.get("name"): c for c in root.iter(SSD + "Component")}
    assert {c.get("type") for c in comps.values()} == {"application/x-fmu-sharedlibrary"}
    declared = {n: [(k.get("name"), k.get("kind"), k[0].tag.split("}")[1], k[0].get("unit"))
                    for k in c.iter(SSD + "Connector")] for n, c in comps.items()}
    assert declared == {"a": [("y", "output", "Real", "deg")],
                        "b": [("u", "input", "Real", "N"), ("gain", "parameter", "Real", "N"),
                              ("n", "parameter", "Integer", None), ("on", "parameter", "Boolean", None),
                              ("label", "parameter", "String", None)]}
    pset = next(root.iter(SSV + "ParameterSet"))
    assert pset.get("version") == "1.0"
    values = [(p.get("name"), p[0].tag.split("}")[1], p[0].get("value"))
              for p in pset.iter(SSV + "Parameter")]
    assert values == [("gain", "Real", "2.0"), ("n", "Integer", "3"), ("on", "Boolean", "true"),
                      ("label", "String", "x")]
    units = {u.get("name"): dict(u[0].attrib) for u in root.iter(SSC + "Unit")}
    # only the units the connectors use (kg is declared for a variable no connector names)
    assert units == {"N": {"kg": "1", "m": "1", "s": "-2"}, "deg": {"rad": "1", "factor": repr(math.pi / 180)}}
    again = read_ssd(tmp_path / "s.ssd")
    assert (again.start_time, again.stop_time, again.step_size) == (1.0, 3.0, 0.25)
    assert again.component("b").parameters == {"gain": 2.0, "n": 3, "on": True, "label": "x"}
    with pytest.raises(SspError) as err:
        again.component("c")
    assert str(err.value) == "system 'by_hand' has no component 'c'"
    stray = System("stray", system.components, [Connection("a", "y", "c", "u")])
    with pytest.raises(SspError) as err:
        write_ssd(stray, tmp_path / "stray.ssd", types)
    assert str(err.value) == f"connection {stray.connections[0]} names a component 'c' that the system does not have"
    with pytest.raises(SspError, match=r"^no type known for a.y; is it a variable of a.fmu\?$"):
        write_ssd(system, tmp_path / "untyped.ssd", {**types, ("a", "y"): ("output", None, None)})


def test_bad_parameter_bindings_are_named(fmu_dir, tmp_path):
    text = write_system(system_for(fmu_dir, stop=1.0), tmp_path / "s.ssd").read_text()
    first = text.index("<ssd:ParameterBinding>")
    cases = {
        "external": (text[:first] + '<ssd:ParameterBinding source="values.ssv">' + text[first + 22:],
                     "component 'controller' binds an external parameter file (values.ssv); only inline "
                     "ssd:ParameterValues are supported"),
        "untyped": (text.replace('<ssv:Real value="0.05" />', "", 1),
                    "parameter controller.Ts has no typed value"),
        "bad": (text.replace('<ssv:Real value="0.05" />', '<ssv:Real value="fast" />', 1),
                "parameter controller.Ts has a bad Real value 'fast'"),
        "unknown type": (text.replace('<ssv:Real value="0.05" />', '<ssv:Float64 value="0.05" />', 1),
                         "parameter controller.Ts has a bad Float64 value '0.05'"),
    }
    for name, (bad, message) in cases.items():
        assert bad != text, name
        (tmp_path / f"{name}.ssd").write_text(bad)
        with pytest.raises(SspError) as err:
            read_ssd(tmp_path / f"{name}.ssd")
        assert str(err.value) == f"{tmp_path / name}.ssd: {message}"
    (tmp_path / "text.ssd").write_text(text.replace('<ssv:Real value="0.05" />', '<ssv:String value="0.05" />', 1))
    assert read_ssd(tmp_path / "text.ssd").component("controller").parameters["Ts"] == "0.05"


@pytest.mark.parametrize("build", ["fmus", "fmus3"])
def test_parameter_starts_come_back_in_their_python_types(build, request):
    from cosim.scenario import parameter_starts

    fmus = request.getfixturevalue(build)
    plant, controller = parameter_starts(fmus["AuvPlant"]), parameter_starts(fmus["StaController"])
    assert (plant["seed"], plant["sensors"], plant["noise"], plant["m"]) == (0, 0, True, 28.0)
    assert [type(plant[n]) for n in ("seed", "noise", "m")] == [int, bool, float]
    assert (controller["controlled.x"], controller["controlled.z"], controller["law"]) == (False, True, 2)


def test_a_written_system_keeps_its_step_and_its_fmus_and_names_an_unknown_variable(fmu_dir, tmp_path):
    from cosim.ssp import Component, System

    system = system_for(fmu_dir, stop=1.0, step=0.1)
    again = read_ssd(write_system(system, tmp_path / "sub" / "s.ssd"))
    assert (again.step_size, again.stop_time) == (0.1, 1.0)
    assert [again.fmu_path(c).resolve() for c in again.components] == \
        [system.fmu_path(c).resolve() for c in system.components]
    wrong = System("wrong", [Component("plant", str(fmu_dir / "AuvPlant.fmu"), {})],
                   [Connection("plant", "eta.z", "plant", "rudder.angle")])
    unknown = r"^no type known for plant.rudder.angle; is it a variable of .*AuvPlant.fmu\?$"
    with pytest.raises(ScenarioError, match=unknown):
        write_system(wrong, tmp_path / "wrong.ssd")


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_instances_reset_between_runs_give_results_bit_identical_to_fresh_ones(request, version):
    """A campaign worker resets its instances (fmi2Reset / fmi3Reset) between runs: three runs of different
    laws and pool conditions, each equal bit for bit to the same run on fresh instances; the same instances
    serve all three; a failed run frees those it took, and the next run is still its fresh twin."""
    fmu_dir = next(iter(request.getfixturevalue(version).values())).parent
    sc = load_scenario("s2_parametric")
    sc.stop_time = 5.0
    runs = [("RPD", {"sensors": 1, "thrusters": 1, "trim.B": 1.5, "latency.measurement": 1, "seed": 3}),
            ("PD", {"seed": 4, "tether.w": 0.2, "latency.command": 2}),
            ("RBS", {"sensors": 1, "trim.B": -1.0, "seed": 3})]
    reuse: dict = {}
    held = None
    for law, plant in runs:
        system = build_system(sc, law, fmu_dir, overrides={"plant": plant}, algorithm="gauss-seidel")
        fresh = run_system(system)
        again = run_system(system, reuse=reuse)
        assert again.complete and np.array_equal(again.data, fresh.data), law
        assert sorted(name for name, _ in reuse) == sorted(c.name for c in system.components)
        if held is not None:
            assert all(a is b for a, b in zip(reuse.values(), held)), "instances were made again"
        held = list(reuse.values())
    taken = {name: inst for (name, _), inst in reuse.items() if name in ("controller", "plant")}
    bad = build_system(sc, "PD", fmu_dir, overrides={"plant": {"eta0.theta": 1.5707}})  # pitch at the singularity
    with pytest.raises(CosimError):
        run_system(bad, reuse=reuse)
    assert sorted(name for name, _ in reuse) == ["disturbance", "trajectory"]  # loaded after the plant: untouched
    assert not any(inst._alive for inst in taken.values())
    system = build_system(sc, "RPD", fmu_dir, overrides={"plant": runs[0][1]}, algorithm="gauss-seidel")
    assert np.array_equal(run_system(system, reuse=reuse).data, run_system(system).data)
