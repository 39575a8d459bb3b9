"""The FMUs as artefacts that travel: their own code, any number of loads, bad calls, other machines."""

from __future__ import annotations

import ast
import json
import math
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2DoStepStatus, fmi2LastSuccessfulTime, fmi2Terminated
from fmpy.fmi3 import FMU3Slave

from cosim.fmu import FmuError, FmuInstance, _shared_callbacks, _unzip
from fmus.build import FMI2, FMI3, build, runtime_binaries
from fmus.sta_controller_fmu import ROUND_OFF, STEP_TOLERANCE

from .hosts import (
    HOST_CASES,
    ROOT,
    compile_host,
    expected_output,
    hidden_paths,
    host_command,
    namespaces_available,
    on_another_machine,
    other_python,
    run_fmpy_script,
)

NAMES = list(HOST_CASES)


def _bundled(fmu: Path) -> dict[str, str]:
    with zipfile.ZipFile(fmu) as z:
        return {n: z.read(n).decode() for n in z.namelist() if n.startswith("resources/") and n.endswith(".py")}


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_each_bundled_module_carries_bytecode_this_python_imports_without_compiling(request, version):
    """Checked against its source's hash, which unzipping keeps (its time it does not): the import uses it."""
    import importlib.util

    for fmu in request.getfixturevalue(version).values():
        sources = {n: s for n, s in _bundled(fmu).items() if not n.endswith("_fmu.py")}
        with zipfile.ZipFile(fmu) as z:
            for name, source in sources.items():
                pyc = z.read(importlib.util.cache_from_source(name))
                assert pyc[:4] == importlib.util.MAGIC_NUMBER and int.from_bytes(pyc[4:8], "little") == 0b11
                assert pyc[8:16] == importlib.util.source_hash(source.encode()), name


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_each_fmu_bundles_only_its_own_namespace_and_no_numpy(request, version):
    fmus = request.getfixturevalue(version)  # the FMI 2.0 or the FMI 3.0 build
    RUNTIME = "pythonfmu" if version == "fmus" else "pythonfmu3"
    packages = set()
    for name, fmu in fmus.items():
        files = _bundled(fmu)
        tops = {n.split("/")[1].removesuffix(".py") for n in files}
        package = next(t for t in tops if not t.endswith("_fmu"))
        assert tops == {package, f"{package}_fmu"}, tops  # one package and its slave script, nothing generic
        assert re.fullmatch(rf"{name.lower()}_[0-9a-f]{{12}}", package)
        packages.add(package)
        for path, text in files.items():
            tree = ast.parse(text)
            for node in ast.walk(tree):
                modules = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
                for m in modules:
                    assert m.split(".")[0] not in ("plant", "controller", "fmus", "pythonfmu", "pythonfmu3"), \
                        f"{name}: {path} imports {m}"
                    # pythonfmu3 imports numpy inside the functions that handle array variables, which
                    # these FMUs do not have; no module imports it when it is loaded
                    assert m.split(".")[0] != "numpy" or (f"/{RUNTIME}/" in path and node not in tree.body), \
                        f"{name}: {path} imports {m}"
    assert len(packages) == 4


def test_simulate_fmu_twenty_times_on_each_fmu_in_one_process_gives_the_same_numbers(fmus):
    """A notebook-style session: every FMU loaded, run and unloaded again and again, alternating,
    with and without start values; the host imports nothing of the project."""
    script = f"""
import json, sys
from fmpy import simulate_fmu
paths = {[str(fmus[n]) for n in NAMES]!r}
seen = {{}}
for k in range(20):
    for path in paths:
        start = {{"m": 28.0 + k % 3}} if path.endswith("AuvPlant.fmu") and k % 2 else {{}}
        r = simulate_fmu(path, stop_time=0.5, output_interval=0.05, start_values=start)
        seen.setdefault(path + repr(start), set()).add(tuple(tuple(map(float, row)) for row in r))
mine = [m for m in sys.modules if m.split(".")[0] in ("plant", "controller", "fmus", "pythonfmu")]
print(json.dumps({{"distinct": {{k: len(v) for k, v in seen.items()}}, "generic": mine}}))
"""
    res = subprocess.run([sys.executable, "-I", "-c", script], capture_output=True, text=True, cwd="/")
    assert res.returncode == 0, f"exit {res.returncode} (139 is a segfault): {res.stderr[-2000:]}"
    report = json.loads(res.stdout)
    print(f"{len(report['distinct'])} distinct set-ups in 80 runs, each gave one result every time")
    assert set(report["distinct"].values()) == {1} and len(report["distinct"]) == 7  # 4 defaults, 3 masses
    assert report["generic"] == []


def test_our_master_and_libcosim_twice_after_simulate_fmu_in_one_process(fmus, tmp_path):
    fmu_dir = fmus["AuvPlant"].parent
    script = f"""
import sys
sys.path.insert(0, {str(ROOT)!r})
from fmpy import simulate_fmu
from cosim.libcosim import run_with_libcosim
from cosim.master import run_system
from cosim.scenario import build_system, load_scenario, write_system
from cosim.ssp import read_ssd
simulate_fmu({str(fmus["AuvPlant"])!r}, stop_time=1.0)
sc = load_scenario("s2_parametric"); sc.stop_time = 2.0
ssd = write_system(build_system(sc, "RPD", {str(fmu_dir)!r}), {str(tmp_path / "s.ssd")!r})
ours = run_system(read_ssd(ssd)).data
a = run_with_libcosim(ssd, 2.0); b = run_with_libcosim(ssd, 2.0)
again = run_system(read_ssd(ssd)).data
print(ours["plant.eta.z"][-1], a["plant.eta.z"][-1], b["plant.eta.z"][-1], again["plant.eta.z"][-1])
"""
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert res.returncode == 0, f"exit {res.returncode}: {res.stderr[-2000:]}"
    values = [float(x) for x in res.stdout.split()]
    print(f"depth at 2 s: ours, libcosim, libcosim again, ours again: {values}")
    ours, theirs, theirs_again, ours_again = values
    assert ours == ours_again and theirs == theirs_again  # the same numbers every time in one process
    assert abs(ours - theirs) < 1e-12  # the two engines agree to round-off (tests/test_interop.py)


def test_two_builds_with_different_code_run_side_by_side_each_its_own(fmus, tmp_path):
    """A plant whose bundled integrator doubles every applied force, beside the real one."""
    tree = tmp_path / "tree"
    for package in ("plant", "controller", "fmus"):
        shutil.copytree(ROOT / package, tree / package, ignore=shutil.ignore_patterns("__pycache__", "build"))
    auv = tree / "plant" / "auv.py"
    text = auv.read_text()
    line = "x = self.advance(x, [c + d for c, d in zip(commanded, w)] + flow, n, h)"
    assert line in text
    auv.write_text(text.replace(line, line.replace("[c + d for", "[2.0 * (c + d) for")))
    [variant] = build(tmp_path / "variant", ["AuvPlant"], root=tree, versions=(2,))
    assert read_model_description(str(variant)).guid != read_model_description(str(fmus["AuvPlant"])).guid
    params = {"noise": False, "B": 28.0 * 9.81}
    with FmuInstance(fmus["AuvPlant"], "original", params) as a, FmuInstance(variant, "variant", params) as b:
        for f in (a, b):
            f.set(["tau.Z"], [10.0])
        for _ in range(3):
            a.do_step(0.05)
            b.do_step(0.05)
        w_a, w_b = a.get(["nu.w"])[0], b.get(["nu.w"])[0]
    print(f"heave velocity after 0.15 s of 10 N: original {w_a:.6g} m/s, variant (forces doubled) {w_b:.6g} m/s")
    # twice the force, a little less than twice the speed: the damping grows with it
    assert w_a > 0.0 and 1.95 < w_b / w_a < 2.0


# -- bad calls: an error status, a host that survives, a new instance that works ---------------------
class Raw:
    """One FMU through fmpy's raw FMU2Slave, so calls can be made in any order."""

    def __init__(self, fmu: Path, name: str):
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=_unzip(fmu),
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(callbacks=_shared_callbacks(), loggingOn=False)

    def refused(self, call, *args) -> bool:
        try:
            call(*args)
        except FMICallException as err:
            return err.status == 3  # fmi2Error / fmi3Error: not fatal, and the host is still here
        return False


FAULTS = {
    "AuvPlant": {"integer": "seed", "real": "m", "input": "tau.Z", "output": "eta.z"},
    "StaController": {"integer": "law", "real": "nominal.m", "input": "eta.z", "output": "tau.Z"},  # a fixed Real
    "Trajectory": {"integer": "z.n", "real": "z.p2", "input": None, "output": "eta_d.z"},
    "Disturbance": {"integer": "pulse1.dof", "real": "pulse1.amplitude", "input": None, "output": "w.Z"},
}


@pytest.mark.parametrize("name", NAMES)
def test_every_bad_call_returns_an_error_and_a_new_instance_works(fmus, name):
    fmu, names = fmus[name], FAULTS[name]
    raw = Raw(fmu, f"fault_{name}")
    s, vr = raw.slave, raw.vr
    checks = {
        "doStep before initialisation": raw.refused(s.doStep, 0.0, 0.05),
        "getReal of an unknown reference": raw.refused(s.getReal, [99999]),
        "getReal of an Integer": raw.refused(s.getReal, [vr[names["integer"]]]),
        "setReal of an Integer": raw.refused(s.setReal, [vr[names["integer"]]], [1.0]),
        "setInteger of a Real": raw.refused(s.setInteger, [vr[names["real"]]], [1]),
        "getInteger of an unknown reference": raw.refused(s.getInteger, [123456]),
        "setBoolean of an unknown reference": raw.refused(s.setBoolean, [99999], [True]),
        "setReal of an output": raw.refused(s.setReal, [vr[names["output"]]], [1.0]),
        "setupExperiment from NaN": raw.refused(s.setupExperiment, None, 0.0 * math.inf, None),
        "exitInitializationMode before enter": raw.refused(s.exitInitializationMode),
        "setFMUstate from bytes that are no state": raw.refused(
            lambda: s.setFMUstate(s.deSerializeFMUstate(b"not a state"))),
    }
    s.enterInitializationMode()
    checks["enterInitializationMode twice"] = raw.refused(s.enterInitializationMode)
    s.exitInitializationMode()
    checks.update({
        "a parameter set after initialisation": raw.refused(s.setReal, [vr[names["real"]]], [1.0]),
        "setReal of an output after initialisation": raw.refused(s.setReal, [vr[names["output"]]], [1.0]),
        "doStep of 0 s": raw.refused(s.doStep, 0.0, 0.0),
        "doStep of -1 s": raw.refused(s.doStep, 0.0, -1.0),
        "doStep from NaN": raw.refused(s.doStep, math.nan, 0.05),
    })
    if names["input"]:
        s.setReal([vr[names["input"]]], [math.nan])
        checks["doStep with a NaN input"] = raw.refused(s.doStep, 0.0, 0.05)
        checks["doStep after a failure"] = raw.refused(s.doStep, 0.05, 0.05)
    print({k: v for k, v in checks.items()})
    assert all(checks.values()), [k for k, v in checks.items() if not v]
    s.terminate()
    s.freeInstance()
    with FmuInstance(fmu, f"after_faults_{name}") as fresh:
        fresh.do_step(0.05)
        assert all(math.isfinite(x) for x in fresh.get(fresh.names("output")))


@pytest.mark.parametrize("parameters, message", [
    ({"m": -1.0}, "parameter m = -1.0 must be > 0"),
    ({"h": 1e-320}, "RK4 sub-steps"),
    ({"h": 1e-9}, "RK4 sub-steps"),
])
def test_the_plant_refuses_bad_parameters_and_unbounded_steps_visibly(fmus, parameters, message):
    raw = Raw(fmus["AuvPlant"], "bounded")
    s = raw.slave
    for name, value in parameters.items():
        s.setReal([raw.vr[name]], [value])
    s.enterInitializationMode()
    if "m" in parameters:
        assert raw.refused(s.exitInitializationMode)
    else:
        s.exitInitializationMode()
        assert raw.refused(s.doStep, 0.0, 0.05)
    s.freeInstance()


def test_a_huge_step_is_refused_in_bounded_time(fmus):
    raw = Raw(fmus["AuvPlant"], "huge")
    s = raw.slave
    s.enterInitializationMode()
    s.exitInitializationMode()
    assert raw.refused(s.doStep, 0.0, 1e300)
    s.freeInstance()


def test_fmpy_simulate_with_an_invalid_parameter_fails_with_the_message(fmus):
    res = subprocess.run([sys.executable, "-m", "fmpy.command_line", "simulate", str(fmus["AuvPlant"]),
                          "--start-values", "m", "-1"], capture_output=True, text=True)
    print(res.returncode, (res.stdout + res.stderr).strip()[-300:])
    assert res.returncode != 0


# -- what pythonfmu's binary needs of Python ---------------------------------------------------------
@pytest.mark.parametrize("fmi", [FMI2, FMI3], ids=["pythonfmu", "pythonfmu3"])
def test_the_runtime_binaries_call_only_the_stable_abi(fmi):
    stable = pytest.importorskip("test.test_stable_abi_ctypes", reason="this Python ships no stable-ABI list")
    listed = subprocess.run(["nm", "-D", "--undefined-only", str(runtime_binaries(fmi) / fmi.platform /
                                                                    "libpythonfmu-export.so")],
                            capture_output=True, text=True, check=True).stdout
    used = sorted({line.split()[-1] for line in listed.splitlines() if re.search(r"\b_?Py", line)})
    print(f"{fmi.runtime}: {len(used)} Python symbols: {' '.join(used)}")
    assert used and set(used) <= set(stable.SYMBOL_NAMES), sorted(set(used) - set(stable.SYMBOL_NAMES))


# -- another machine ------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmi", [2, 3])
def test_on_another_machine_a_c_host_runs_every_fmu_on_the_system_python(fmus, fmus3, tmp_path, fmi):
    ok, why = namespaces_available()
    if not ok:
        pytest.skip(f"no private mount namespace here: {why}")
    if not Path("/usr/bin/python3").exists():
        pytest.skip("no system Python at /usr/bin/python3")
    probe = subprocess.run(["/usr/bin/python3", "-c", "import numpy"], capture_output=True)
    print(f"hidden: {[str(p) for p in hidden_paths()]}; system Python has numpy: {probe.returncode == 0}")
    exe = compile_host(tmp_path, fmi)
    for name in NAMES:
        cmd = host_command(exe, (fmus if fmi == 2 else fmus3)[name], tmp_path / name, rounds=2)
        res = subprocess.run(on_another_machine(cmd), capture_output=True, text=True, cwd="/")
        assert res.returncode == 0, f"{name}: exit {res.returncode}: {res.stderr[-2000:]}"
        got = [float(x) for x in res.stdout.split()]
        expected = expected_output(fmus[name])  # the FMI 2.0 FMU in this process
        print(f"FMI {fmi}.0 {name}: {got[0]!r} there, {expected!r} here")
        assert got == [expected, expected]


def test_on_another_machine_a_python_of_another_minor_version_runs_every_fmu(fmus, fmus3):
    ok, why = namespaces_available()
    if not ok:
        pytest.skip(f"no private mount namespace here: {why}")
    python, which = other_python()
    if python is None:
        print(which)
        pytest.skip(which)
    paths = [fmus[n] for n in NAMES] + [fmus3[n] for n in NAMES]
    here = run_fmpy_script(sys.executable, paths)
    there = run_fmpy_script(python, paths, wrap=lambda cmd: on_another_machine(cmd, empty_env=False))
    print(f"here Python {here['python']}, there Python {there['python']} ({which}), FMI 2.0 and 3.0")
    assert there["python"] != here["python"] and there["generic_modules"] == here["generic_modules"] == []
    assert len(here["results"]) == 8
    for fmu, results in here["results"].items():
        for column, values in results.items():
            assert there["results"][fmu][column] == values, f"{fmu}.{column}"


def test_campaign_workers_need_only_the_fmus_as_data(fmus, tmp_path):
    """A worker given the scenario text and the FMU bytes runs a sample with the FMUs' folder gone."""
    from cosim.scenario import dump_scenario, load_scenario
    from cosim.studies.campaign import run_one

    copy = tmp_path / "fmus"
    copy.mkdir()
    for fmu in fmus.values():
        shutil.copy2(fmu, copy)
    blobs = {p.name: p.read_bytes() for p in copy.glob("*.fmu")}
    shutil.rmtree(copy)
    text = dump_scenario(load_scenario("s2_parametric"))
    row = run_one(blobs, text, 5.0, "RPD", 0, {"plant.floater.B": 9.0}, ["rmse.z"])
    print(row)
    assert row["status"] == "ok" and np.isfinite(row["rmse.z"])


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_each_fmu_carries_its_documentation_with_every_variable(request, version):
    for name, fmu in request.getfixturevalue(version).items():
        with zipfile.ZipFile(fmu) as z:
            page = z.read("documentation/index.html").decode()
        for v in read_model_description(str(fmu)).modelVariables:
            assert f"<td>{v.name}</td>" in page, f"{name}: {v.name} undocumented"
        assert "AUV_COSIM_LIBPYTHON" in page
        if name == "StaController":  # the steps it takes, round-off included
            assert f"to {STEP_TOLERANCE:g} of Ts (relative)" in page and f"less than {ROUND_OFF:g} Ts" in page


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_gets_and_sets_a_host_may_make_are_answered_by_the_shim_from_the_python_table(request, version,
                                                                                     monkeypatch):
    """The shim's table (fmus/loader.h) is the instance's own: what the host sets there the model steps
    with, what the model writes the host reads, and no Python runs for either; the shim steps the model
    itself; a call the table does not allow (an output set) still reaches Python and is refused with its
    reason."""
    with FmuInstance(request.getfixturevalue(version)["AuvPlant"], "table") as inst:
        calls, stepped = {"_get": 0, "_set": 0, "do_step": 0}, []  # do_step: what the runtime's binary calls

        def count(cls, method):
            def counted(self, *args, _original=getattr(cls, method)):
                calls[method] += 1
                return _original(self, *args)
            monkeypatch.setattr(cls, method, counted)

        for name, module in [(n, m) for n, m in sys.modules.items() if re.search(r"\.fmus\.(table|fmi2|fmi3)$", n)]:
            if name.endswith(".table"):
                count(module.TableSlave, "_get")
                count(module.TableSlave, "_set")
                monkeypatch.setattr(module.TableSlave, "_step", lambda self, t, h, _step=module.TableSlave._step:
                                    stepped.append(self) or _step(self, t, h))
            else:
                count(getattr(module, f"Fmi{name[-1]}Adapter"), "do_step")
        start = inst.get(["eta.z"])[0]
        inst.set(["tau.Z", "w.N"], [5.0, -0.25])
        inst.do_step(0.05)
        eta_z, mass = inst.get(["eta.z", "m"])
        assert calls == {"_get": 0, "_set": 0, "do_step": 0} and len(stepped) == 1  # the shim stepped it
        slave = stepped[0]
        assert slave.v.shared and slave.v["tau.Z"] == 5.0 and slave.v["w.N"] == -0.25
        assert (slave.v["eta.z"], slave.v["m"]) == (eta_z, mass) and eta_z != start
        with pytest.raises(FmuError, match="'eta.z' is an output"):
            inst.set(["eta.z"], [1.0])
        assert calls == {"_get": 0, "_set": 1, "do_step": 0}


def test_a_step_the_shim_makes_reports_its_outcome_as_the_runtime_s_binary_does(fmus, fmus3):
    """FMI 2.0: fmi2LastSuccessfulTime and fmi2Terminated, and a refused step's status; FMI 3.0: the last
    successful time doStep returns. The step is the shim's (the runtime's binary keeps its own record)."""
    raw = Raw(fmus["AuvPlant"], "statuses")
    s, vr = raw.slave, raw.vr
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 0.05)
    assert s.getRealStatus(fmi2LastSuccessfulTime) == 0.05 and s.getBooleanStatus(fmi2Terminated) is False
    s.setReal([vr["tau.Z"]], [math.nan])
    assert raw.refused(s.doStep, 0.05, 0.05)
    assert s.getRealStatus(fmi2LastSuccessfulTime) == 0.05 and s.getBooleanStatus(fmi2Terminated) is True
    with pytest.raises(FMICallException) as other:  # other kinds: the runtime's answer, a discard
        s.getRealStatus(fmi2DoStepStatus)
    assert other.value.status == 2
    s.terminate()
    s.freeInstance()

    md = read_model_description(str(fmus3["AuvPlant"]))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU3Slave(guid=md.instantiationToken, unzipDirectory=_unzip(fmus3["AuvPlant"]),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="statuses3")
    slave.instantiate(loggingOn=False)
    slave.enterInitializationMode(startTime=1.0)
    slave.exitInitializationMode()
    assert slave.doStep(1.0, 0.05) == (False, False, False, 1.05)
    slave.setFloat64([refs["tau.Z"]], [math.nan])
    with pytest.raises(FMICallException) as refused:
        slave.doStep(1.05, 0.05)
    assert refused.value.status == 3
    slave.terminate()
    slave.freeInstance()


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_a_python_exception_in_a_step_the_shim_makes_is_an_error_with_its_traceback(request, version, monkeypatch,
                                                                                    capfd):
    """Nothing may cross FMI: the shim logs and prints the traceback, returns an error, and the host runs on."""
    with FmuInstance(request.getfixturevalue(version)["Disturbance"], "raising") as inst:
        for module in [m for name, m in sys.modules.items() if name.endswith(".fmus.table")]:
            monkeypatch.setattr(module.TableSlave, "_step", lambda self, t, h: 1 / 0)
        with pytest.raises(FmuError, match="the model.s Python raised: Traceback(.|\n)*ZeroDivision"):
            inst.do_step(0.05)
    assert "ZeroDivisionError" in capfd.readouterr().err
    with FmuInstance(request.getfixturevalue(version)["Disturbance"], "after") as inst:
        monkeypatch.undo()
        inst.do_step(0.05)
