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
from array import array
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller import disturbance, laws, trajectory
from controller.disturbance import Pulse, PulseTrain
from controller.laws import LAWS, Controller, Gains
from controller.observer import SCHEMES, StaObserver
from cosim.api import run
from cosim.master import run_system
from cosim.scenario import build_system, load_scenario
from cosim.studies.campaign import overrides
from cosim.studies.tank import load_tank
from fmus.build import compile_kernels
from plant import native, sensors
from plant.auv import Payload, compile_model, native_advance
from plant.ccode import Signature, Untranslatable, translate
from plant.kinematics import SingularAttitudeError
from plant.parameters import load_vehicle, thruster_geometry
from plant.thrusters import Thrusters, ThrusterState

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
    for module in (laws, sensors, trajectory, disturbance):
        monkeypatch.setattr(module, "load", lambda folder, name: native.load(kernels, name))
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


LAGS = {"first order": {}, "second-order pair": {"lag_wn": 60.0, "lag_zeta": 0.6},
        "pair and zero": {"lag_wn": 90.0, "lag_zeta": 0.45, "lag_zero": 0.02}}
fault = st.tuples(st.floats(-0.1, 0.4), st.sampled_from([1.0, 0.7, 0.0]), st.one_of(st.none(), st.floats(-14.0, 21.6)))


@settings(max_examples=120, deadline=None)
@given(geometry=st.sampled_from(["leonard", "bluerov2_heavy"]), lag=st.sampled_from(sorted(LAGS)),
       deadband=st.floats(0.0, 3.0), levels=st.sampled_from([1, 5, 127, 1000]), tau=st.floats(0.02, 0.2),
       faults=st.lists(fault, min_size=8, max_size=8),
       commands=st.lists(st.lists(st.floats(-150.0, 150.0), min_size=6, max_size=6), min_size=3, max_size=3),
       w=st.lists(st.floats(-5.0, 5.0), min_size=8, max_size=8), current=st.booleans(), hanging=st.booleans(),
       n=st.integers(1, 8), h=st.floats(0.002, 0.05), t0=st.floats(0.0, 0.2))
def test_the_thrusters_in_the_plant_kernel_give_the_interpreted_bits(plant_kernel, geometry, lag, deadband, levels,
                                                                    tau, faults, commands, w, current, hanging, n,
                                                                    h, t0):
    """Any lag order, dead band, driver resolution (a command past the limits saturates), fault times falling
    within a step, dead, weak and stuck thrusters, either geometry, every variant of the model text: three
    steps of the compiled advance with thrusters give the interpreted one's bits (state, applied force and the
    thrusters' state: lags, gains, thrusts, saturation count), or stop at the same singular pitch."""
    positions, directions = thruster_geometry(geometry)
    count = len(positions)
    t_fault, efficiency, stuck = (tuple(column[:count]) for column in zip(*faults))
    thrusters = Thrusters(positions, directions, deadband=deadband, levels=levels, tau=tau, t_fault=t_fault,
                          efficiency=efficiency, stuck=stuck, **LAGS[lag])
    v = load_vehicle(geometry)
    payload = Payload(m=0.335, r=(0.05, -0.02, 0.1), floor_z=10.0)
    model = (v, v.B + 2.0, [1.0] * 6, payload, payload.wet_weight(v.g) if hanging else 0.0)
    logs = []
    for advance in (compile_model(*model, current=current, thrusters=True)[1],
                    native_advance(plant_kernel, *model, current=current, thrusters=True)):
        state, applied = ThrusterState(thrusters), array("d", [0.0] * 6)
        state.prepare(h)
        x, t, log = [0.0] * 6 + [0.1, -0.05, 0.02, 0.0, 0.01, 0.0], t0, []
        try:
            for command in commands:
                x = advance(x, w if current else w[:6], n, h, command, state.params, state.state, t, applied)
                log += bits([*x, *applied, *state.state])
                t += n * h
        except SingularAttitudeError as err:  # stuck thrusters may pitch it over: both stop with the same angle
            log.append(str(err))
        logs.append(log)
    assert logs[0] == logs[1]


def test_the_translator_refuses_a_floor_division_of_floats_and_floors_integers():
    """// is C's truncating division unless told otherwise; the kernels' subset takes it of integers only."""
    source = "def f(a, out):\n    out[0] = a // 2.0\n"
    with pytest.raises(Untranslatable, match="// of something other than integers"):
        translate(source, {"f": Signature({"a": "double", "out": "double*"})})
    text = translate("def f(a, out):\n    k = a // 2\n", {"f": Signature({"a": "long", "out": "double*"},
                                                                          longs={"k"})})
    assert "py_floordiv(a, 2L)" in text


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


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**64), skip=st.integers(0, 700), n=st.integers(1, 400))
def test_the_generator_in_the_subset_draws_the_standard_librarys_normals(seed, skip, n):
    """The compiled noise's source text, run by the interpreter: random.Random(seed).gauss(0.0, 1.0) bit for bit,
    across the twist of its 624 words and with the second value of a pair pending, and the same getstate()."""
    rng = random.Random(seed)
    for _ in range(skip):  # an odd number leaves gauss()'s second value pending
        rng.gauss(0.0, 1.0)
    mt = sensors.generator_array(rng)
    want = [rng.gauss(0.0, 1.0) for _ in range(n)]
    assert bits(sensors.mt_gauss(mt) for _ in range(n)) == bits(want)
    assert sensors.generator_state(mt) == rng.getstate()


channel = st.lists(st.floats(0.0, 0.02), min_size=12, max_size=12)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])  # set each time
@given(seed=st.integers(0, 2**32), sigma=channel, bias=st.lists(st.floats(-0.01, 0.01), min_size=12, max_size=12),
       resolution=st.lists(st.sampled_from([0.0, 1e-4, 1e-3, 0.0174, 0.5]), min_size=12, max_size=12),
       chain=st.booleans(), heave_tau=st.sampled_from([0.0, 0.05, 0.2]),
       steps=st.lists(st.sampled_from([0.05, 0.01, 0.0]), min_size=2, max_size=30),
       start=st.lists(st.floats(-3.0, 3.0), min_size=12, max_size=12))
def test_the_sensors_in_the_plant_kernel_report_the_interpreted_bits(compiled, monkeypatch, seed, sigma, bias,
                                                                    resolution, chain, heave_tau, steps, start):
    """Noise, bias, quantisation (ties at half a step included), the heave filter over any sample times (a repeated
    time too) and the unmeasured channels: the compiled measurement reports the interpreted one's bits, through an
    FMU state's pickle halfway, and leaves its generator where the interpreter's is."""
    model = sensors.Sensors(sigma=tuple(sigma), seed=seed, chain=chain, resolution=tuple(resolution), bias=tuple(bias),
                            heave_tau=heave_tau)
    logs = []
    for forced in ("", "1"):
        monkeypatch.setenv(native.PURE_PYTHON, forced)
        m, x, log = sensors.Measurement(model), list(start), []
        assert (m.compiled is None) == bool(forced)
        for k, dt in enumerate(steps):
            x = [a + 0.0005 * (i + 1) for i, a in enumerate(x)]
            log += bits(m(x, dt if k else None))
            if k == len(steps) // 2:
                m = pickle.loads(pickle.dumps(m))
        log.append(pickle.loads(pickle.dumps(m)).rng.getstate())
        logs.append(log)
    assert logs[0] == logs[1]


def test_a_quantisation_too_fine_for_a_double_fails_alike_compiled_and_interpreted(compiled, monkeypatch):
    model = sensors.Sensors(chain=True, resolution=(1e-310,) * 12)
    for forced in ("", "1"):
        monkeypatch.setenv(native.PURE_PYTHON, forced)
        with pytest.raises(OverflowError, match="inf"):
            sensors.Measurement(model)([1.0] * 12, None)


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


def _spaced(times) -> bool:
    return all(b - a >= trajectory.MIN_SPACING for a, b in zip(times, times[1:]))


waypoint_times = st.lists(st.floats(-5.0, 80.0, allow_nan=False), min_size=1, max_size=trajectory.SLOTS,
                          unique=True).map(sorted).filter(_spaced)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])  # set each time
@given(times=st.lists(waypoint_times, min_size=6, max_size=6), values=st.lists(finite, min_size=48, max_size=48),
       at=st.lists(st.floats(-10.0, 90.0, allow_nan=False), min_size=1, max_size=30))
def test_the_references_in_the_controller_kernel_give_the_interpreted_bits(compiled, monkeypatch, times, values, at):
    """Random waypoints (one to SLOTS per DOF), sampled before, between, on and after them."""
    waypoints = {d: [(t, values[8 * i + j]) for j, t in enumerate(ts)]
                 for i, (d, ts) in enumerate(zip(trajectory.DOFS, times))}
    at = at + [t for ts in times for t in ts]
    runs = []
    for forced in ("", "1"):
        monkeypatch.setenv(native.PURE_PYTHON, forced)
        reference = trajectory.Reference(waypoints)
        assert (reference._kernel is None) == (forced == "1")
        runs.append([bits(v) for t in at for v in reference(t)])
    assert runs[0] == runs[1]


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pulses=st.lists(st.tuples(st.floats(-5.0, 60.0), st.floats(1e-3, 10.0), st.integers(0, 5),
                                 st.one_of(st.just(0.0), st.floats(-50.0, 50.0))), max_size=10),
       at=st.lists(st.floats(-10.0, 80.0, allow_nan=False), min_size=1, max_size=30))
def test_the_pushes_in_the_controller_kernel_give_the_interpreted_bits(compiled, monkeypatch, pulses, at):
    """Random trains, overlapping on one axis or not, sampled inside, outside and on their edges."""
    at = at + [t for t0, duration, _, _ in pulses for t in (t0, t0 + duration)]
    runs = []
    for forced in ("", "1"):
        monkeypatch.setenv(native.PURE_PYTHON, forced)
        train = PulseTrain(Pulse(*p) for p in pulses)
        assert (train._kernel is None) == (forced == "1")
        runs.append([bits(train(t)) for t in at])
    assert runs[0] == runs[1]


@pytest.mark.parametrize("forced", ["", "1"])
def test_the_sources_give_their_closed_forms_compiled_and_interpreted(compiled, monkeypatch, forced):
    """What the shared text must compute, from the formulas: a minimum-jerk segment's midpoint, the values held
    outside the waypoints, and overlapping pushes on one axis adding up."""
    monkeypatch.setenv(native.PURE_PYTHON, forced)
    reference = trajectory.Reference({"z": [(2.0, 1.0), (6.0, 3.0)], "psi": [(0.0, 0.5)]})
    eta_d, eta_d_dot, eta_d_ddot = reference(4.0)  # tau = 1/2: s = 1/2, s' = 15/8 / T, s'' = 0
    assert (eta_d[2], eta_d_dot[2], eta_d_ddot[2]) == (2.0, 2.0 * 1.875 / 4.0, 0.0)
    for t, z in ((1.0, 1.0), (2.0, 1.0), (6.0, 3.0), (60.0, 3.0)):
        eta_d, eta_d_dot, eta_d_ddot = reference(t)
        assert (eta_d[2], eta_d[5], eta_d_dot[2], eta_d_ddot[2]) == (z, 0.5, 0.0, 0.0), t
    pushes = PulseTrain([Pulse(1.0, 2.0, 2, 4.0), Pulse(1.5, 2.0, 2, -1.0), Pulse(1.0, 2.0, 5, 3.0)])
    w = pushes(2.0)  # the first at its peak, the second halfway up
    assert w[2] == 4.0 * math.sin(math.pi * 0.5) ** 2 + -1.0 * math.sin(math.pi * 0.25) ** 2
    assert w[5] == 3.0 and w[:2] == [0.0, 0.0] and pushes(3.6) == [0.0] * 6


def test_the_sources_write_into_the_buffer_they_are_given_and_are_rebound_when_restored(compiled, monkeypatch):
    """An FMU's table is the sources' output: each mode writes there, and a pickled source is rebound to a new one."""
    for forced in ("", "1"):
        monkeypatch.setenv(native.PURE_PYTHON, forced)
        for source, count in ((trajectory.Reference(), 18), (PulseTrain([Pulse(1.0, 2.0, 2, 3.0)]), 6)):
            table = memoryview(array("d", [7.0] * (count + 2)))
            source.rebind(table)
            source.sample(2.0)
            mine = source(2.0)
            expected = [x for group in mine for x in group] if count == 18 else mine
            assert table.tolist() == expected + [7.0, 7.0]
            restored = pickle.loads(pickle.dumps(source))
            other = memoryview(array("d", [7.0] * (count + 2)))
            restored.rebind(other)
            restored.sample(2.0)
            assert other.tolist() == table.tolist()


def test_the_environment_variable_forces_the_interpreter_with_one_notice_per_model(monkeypatch, compiled):
    monkeypatch.setenv(native.PURE_PYTHON, "1")
    assert native.load(Path(), "plant") == (None, "AUV_COSIM_PURE_PYTHON=1 asks for the interpreted models")
    c = Controller()
    assert c._kernel is None and "AUV_COSIM_PURE_PYTHON=1" in c.kernel_notice
    monkeypatch.setenv(native.PURE_PYTHON, "0")
    assert Controller()._kernel is not None


def test_a_kernel_installed_after_a_model_went_without_is_loaded_by_the_next(kernels, tmp_path, monkeypatch):
    """A missing kernel is not remembered: a process whose first controller ran interpreted (the FMU's module
    makes one at import) loads a kernel installed afterwards, as the benchmarks' direct loop does."""
    monkeypatch.delenv(native.PURE_PYTHON, raising=False)
    library, why = native.load(tmp_path, "controller")
    assert library is None and "no compiled controller kernel" in why
    shutil.copy(kernels / native.library_name("controller"), tmp_path)
    library, why = native.load(tmp_path, "controller")
    assert library is not None and why == ""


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


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_tanks_conditions_give_the_same_bytes_compiled_and_interpreted(fmus, fmus3, monkeypatch, fmi):
    """Leonard in the pool (sensor chain, thrusters with their dead band and lag, tether with its pull, latencies,
    the tank's coupling) through the FMUs of both FMI versions: every column of every scenario, byte for byte, for the
    draws of the first two samples (which differ in their latencies)."""
    folder = next(iter((fmus if fmi == 2 else fmus3).values())).parent
    for campaign in load_tank(samples=2).campaigns().values():
        for draw in campaign.draws():
            campaign.scenario.stop_time = 4.0
            runs = []
            for forced in ("", "1"):
                monkeypatch.setenv(native.PURE_PYTHON, forced)
                system = build_system(campaign.scenario, campaign.laws[-1], folder,
                                      overrides=overrides(draw, campaign.scenario.name), algorithm=campaign.algorithm)
                runs.append(run_system(system).data)
            assert runs[0].dtype == runs[1].dtype and runs[0].tobytes() == runs[1].tobytes(), (campaign.name, draw)


def test_the_fmus_carry_their_kernels(fmus):
    """Each FMU the kernel of the package its model is in, and no other."""
    for name, kernel in (("AuvPlant", "plant"), ("StaController", "controller"), ("Trajectory", "controller"),
                         ("Disturbance", "controller")):
        with zipfile.ZipFile(fmus[name]) as z:
            carried = [n.rpartition("/")[2] for n in z.namelist() if "_kernel." in n]
        assert carried == [native.library_name(kernel)], (name, carried)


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
    assert len(warnings_stripped) == 4, warnings_stripped  # one from each FMU of the run
    for model, kernel in (("AuvPlant", "plant"), ("StaController", "controller"), ("Trajectory", "controller"),
                          ("Disturbance", "controller")):
        said = [text for text in warnings_stripped if model in text]
        assert len(said) == 1 and f"no compiled {kernel} kernel" in said[0] and "same numbers" in said[0], said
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
