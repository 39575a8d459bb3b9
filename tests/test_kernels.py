"""The compiled kernels: the same bits as the interpreted models they are translated from, in the models
directly and through both FMI versions' FMUs; the fallback where a kernel cannot load, and its notice."""

from __future__ import annotations

import math
import os
import pickle
import random
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import laws
from controller.laws import LAWS, Controller, Gains
from controller.observer import SCHEMES, StaObserver
from cosim.api import run
from cosim.master import run_system
from cosim.scenario import build_system, load_scenario
from fmus.build import compile_kernels
from plant import native
from plant.auv import Payload, compile_model, native_advance
from plant.kinematics import SingularAttitudeError
from plant.parameters import load_vehicle

SCENARIOS = sorted(p.stem for p in (Path(__file__).parent.parent / "cosim" / "scenarios").glob("*.toml"))


@pytest.fixture(scope="module")
def kernels(tmp_path_factory) -> Path:
    """A folder with the kernels compiled from this tree."""
    folder = tmp_path_factory.mktemp("kernels")
    compile_kernels(folder)
    return folder


@pytest.fixture(scope="module")
def plant_kernel(kernels):
    library, why = native.load(kernels, "plant")
    assert library is not None, why
    return library


@pytest.fixture
def compiled(kernels, plant_kernel, monkeypatch):
    """The models load their kernels from ``kernels`` (not the tree, where none may be installed)."""
    monkeypatch.delenv(native.PURE_PYTHON, raising=False)
    monkeypatch.setattr(laws, "load", lambda folder, name: native.load(kernels, name))
    return plant_kernel


def bits(values) -> list[str]:
    """Each float's exact bits, the sign of a zero included."""
    return [float(x).hex() for x in values]


finite = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(state=st.lists(finite, min_size=12, max_size=12),
       force=st.lists(st.floats(-80.0, 80.0), min_size=8, max_size=8),
       offsets=st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6),
       vehicle=st.sampled_from(["leonard", "bluerov2_heavy"]), products=st.booleans(),
       hanging=st.sampled_from([None, True, False]), current=st.booleans(),
       n=st.integers(1, 12), h=st.floats(1e-4, 0.05), scale=st.lists(st.floats(0.2, 3.0), min_size=6, max_size=6))
def test_the_plant_kernel_advances_to_the_interpreted_bits(plant_kernel, state, force, offsets, vehicle, products,
                                                          hanging, current, n, h, scale):
    """Every variant of the model text (payload hanging or not, current or not), any vehicle with CG/CB offsets
    and products of inertia (a denser mass matrix): the compiled advance returns the interpreted one's bits."""
    v = load_vehicle(vehicle).with_values(**dict(zip(("xG", "yG", "zG", "xB", "yB", "zB"), offsets)),
                                          **({"Ixy": 0.01, "Iyz": -0.004} if products else {}))
    payload = Payload(m=0.335, r=(0.05, -0.02, 0.1), floor_z=10.0 if hanging else -10.0)
    tension = 0.0 if hanging is None else payload.wet_weight(v.g)
    model = (v, v.B + 7.0, scale, payload, tension)
    _, interpreted = compile_model(*model, current=current)
    kernel = native_advance(plant_kernel, *model, current=current)
    state[4] *= 0.4  # within the pitch the model integrates
    force = force if current else force[:6]
    try:
        want = interpreted(state, force, n, h)
    except (SingularAttitudeError, ValueError, OverflowError) as err:  # a step that leaves the model's domain
        if isinstance(err, SingularAttitudeError):
            with pytest.raises(SingularAttitudeError, match=str(err).split(" deg")[0]):
                kernel(state, force, n, h)
        return
    assert bits(kernel(state, force, n, h)) == bits(want)


def test_the_plant_kernel_stops_at_the_singular_pitch_with_the_interpreters_angle(compiled):
    v = load_vehicle("leonard")
    model = (v, v.B, [1.0] * 6, Payload(), 0.0)
    _, interpreted = compile_model(*model)
    kernel = native_advance(compiled, *model)
    state = [0.0] * 4 + [1.55] + [0.0] * 3 + [0.0, 0.0, 3.0, 0.0]  # pitching up fast near 90 deg
    errors = []
    for advance in (interpreted, kernel):
        with pytest.raises(SingularAttitudeError) as caught:
            advance(state, [0.0] * 6, 20, 0.01)
        errors.append(str(caught.value))
    assert errors[0] == errors[1]


def _samples(seed: int, law: str, scheme: str, substeps: int, delay: int, lag: float,
             steps: int = 40) -> tuple[list[str], bool]:
    """A controller's outputs and state over random inputs (saturating, with yaw beyond +-pi), pickled and
    restored halfway as an FMU state would be; and whether it ran compiled."""
    rng = random.Random(seed)
    observer = StaObserver([rng.uniform(0.5, 5.0) for _ in range(6)], [rng.uniform(0.5, 5.0) for _ in range(6)],
                           [rng.uniform(0.5, 2.0) for _ in range(6)], h=0.05, scheme=scheme, substeps=substeps)
    c = Controller(law=law, observer=observer, controlled=tuple(rng.random() < 0.7 for _ in range(6)), delay=delay,
                   actuator_tau=lag, tau_max=(65.0, 65.0, 20.0, 16.0, 16.0, 5.0),
                   gains=Gains(beta=0.5, beta_BS=0.3, K_hat0=rng.choice([0.0, 0.2])))
    log = []
    for k in range(steps):
        def six(s):
            return [rng.uniform(-s, s) for _ in range(6)]
        eta = six(1.0)
        eta[5] = rng.uniform(-7.0, 7.0)
        o = c.update(eta, six(0.5), six(1.0), six(0.3), six(0.1))
        log += [*bits(o.tau + o.tau_eta + o.e + o.d_hat + o.sigma_hat + c.integral), float(o.K_hat).hex(),
                str(o.saturated)]
        if k == steps // 2:
            c = pickle.loads(pickle.dumps(c))
    return log, c._kernel is not None


@pytest.mark.parametrize("law", LAWS)
def test_the_controller_kernel_samples_to_the_interpreted_bits(compiled, monkeypatch, law):
    """Every law, both observer schemes (explicit with sub-steps), both delays, with and without the actuator lag."""
    for i, (scheme, substeps, delay, lag) in enumerate(
            (s, n, d, lag) for s in SCHEMES for n in ((1,) if s == "implicit" else (1, 3)) for d in (0, 1)
            for lag in (0.0, 0.2)):
        monkeypatch.delenv(native.PURE_PYTHON, raising=False)
        fast, used = _samples(i, law, scheme, substeps, delay, lag)
        assert used
        monkeypatch.setenv(native.PURE_PYTHON, "1")
        slow, used = _samples(i, law, scheme, substeps, delay, lag)
        assert not used
        assert fast == slow, (law, scheme, substeps, delay, lag)


def test_the_controller_kernel_stops_at_the_singular_pitch_as_the_interpreter_does(compiled, monkeypatch):
    messages = []
    for forced in ("", "1"):
        monkeypatch.setenv(native.PURE_PYTHON, forced)
        c = Controller()
        with pytest.raises(SingularAttitudeError) as caught:
            c.update([0.0, 0.0, 0.0, 0.0, math.pi / 2, 0.0], [0.0] * 6, [0.0] * 6, [0.0] * 6, [0.0] * 6)
        messages.append(str(caught.value))
    assert messages[0] == messages[1]


def test_the_environment_variable_forces_the_interpreter_with_one_notice_per_model(monkeypatch, compiled):
    monkeypatch.setenv(native.PURE_PYTHON, "1")
    assert native.load(Path(), "plant") == (None, "AUV_COSIM_PURE_PYTHON=1 asks for the interpreted models")
    c = Controller()
    assert c._kernel is None and "AUV_COSIM_PURE_PYTHON=1" in c.kernel_notice
    monkeypatch.setenv(native.PURE_PYTHON, "0")
    assert Controller()._kernel is not None


@pytest.mark.parametrize("fmi", [2, 3])
def test_every_scenario_and_law_gives_the_same_columns_compiled_and_interpreted(fmus, fmus3, tmp_path, monkeypatch,
                                                                               fmi):
    """Through the FMUs of both FMI versions: each scenario's CSV, every law, byte for byte (a short run: the
    models' every branch is reached within it, and the reference results hold the long runs)."""
    fmu_dir = next(iter(fmus.values())).parent
    for mode, forced in (("compiled", ""), ("interpreted", "1")):
        monkeypatch.setenv(native.PURE_PYTHON, forced)
        for scenario in SCENARIOS:
            run(scenario, laws=list(LAWS), out=tmp_path / mode, fmu_dir=fmu_dir, stop_time=1.0, progress=False,
                fmi=fmi)
    csvs = sorted((tmp_path / "compiled").glob("*/*.csv"))
    assert len(csvs) == len(SCENARIOS) * len(LAWS)
    for path in csvs:
        twin = tmp_path / "interpreted" / path.relative_to(tmp_path / "compiled")
        assert path.read_bytes() == twin.read_bytes(), path


def test_the_fmus_carry_their_kernels(fmus):
    for name, kernel in (("AuvPlant", "plant"), ("StaController", "controller")):
        with zipfile.ZipFile(fmus[name]) as z:
            assert any(n.endswith("/" + native.library_name(kernel)) for n in z.namelist()), name
    with zipfile.ZipFile(fmus["Trajectory"]) as z:
        assert not any("_kernel." in n for n in z.namelist())


_FALLBACK_RUN = """
import sys, warnings
from cosim.master import run_system
from cosim.scenario import build_system, load_scenario
sc = load_scenario("s3_payload")
sc.stop_time = 3.0
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    result = run_system(build_system(sc, "RPD", sys.argv[1]))
print(repr(result.warnings))
print(repr([c for c in result.data.dtype.names]))
print(repr([[float(x).hex() for x in row] for row in result.data.tolist()]))
"""


def test_an_fmu_whose_kernel_is_removed_gives_the_same_numbers_and_says_so_once(fmus, tmp_path):
    """The kernel deleted from inside the plant and controller FMUs (as on a platform it was not built for):
    the interpreted models run, the result is the same to the bit, and each FMU logs one warning saying why.
    Fresh processes: a stripped FMU's bundle has the name of the whole one's."""
    stripped = tmp_path / "stripped"
    stripped.mkdir()
    fmu_dir = next(iter(fmus.values())).parent
    for path in fmu_dir.glob("*.fmu"):
        with zipfile.ZipFile(path) as src, zipfile.ZipFile(stripped / path.name, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                if "_kernel." not in item.filename:
                    dst.writestr(item, src.read(item))
    outputs = {}
    for label, folder in (("whole", fmu_dir), ("stripped", stripped)):
        done = subprocess.run([sys.executable, "-c", _FALLBACK_RUN, str(folder)], capture_output=True, text=True,
                              env={k: v for k, v in os.environ.items() if k != native.PURE_PYTHON})
        assert done.returncode == 0, done.stderr[-2000:]
        outputs[label] = done.stdout.splitlines()
    warnings_whole, warnings_stripped = eval(outputs["whole"][0]), eval(outputs["stripped"][0])
    assert warnings_whole == []
    assert len(warnings_stripped) == 2, warnings_stripped  # one from the plant, one from the controller
    for text, kernel in zip(sorted(warnings_stripped), ("controller", "plant")):
        assert f"no compiled {kernel} kernel" in text and "same numbers" in text
    assert outputs["whole"][1:] == outputs["stripped"][1:]


def test_the_master_reports_no_kernel_notice_when_the_kernels_load(fmus):
    sc = load_scenario("s1_nominal")
    sc.stop_time = 0.2
    assert run_system(build_system(sc, "RPD", next(iter(fmus.values())).parent)).warnings == []


def test_kernels_compile_from_the_tree_they_are_built_from(tmp_path):
    """A kernel is written by the code of the tree being built (not the running process's): a tree whose model
    text differs gives a different kernel."""
    root = Path(__file__).parent.parent
    tree = tmp_path / "tree"
    for package in ("plant", "controller"):
        shutil.copytree(root / package, tree / package, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    auv = tree / "plant" / "auv.py"
    auv.write_text(auv.read_text().replace("half = 0.5 * h", "half = 0.25 * h"))
    libraries = []
    for name, source in (("ours", root), ("theirs", tree)):
        (tmp_path / name).mkdir()
        libraries.append(compile_kernels(tmp_path / name, source)["plant"].read_bytes())
    assert libraries[0] != libraries[1]
