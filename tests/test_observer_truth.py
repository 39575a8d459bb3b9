"""The true lumped disturbance rebuilt from the plant's state, against a disturbance we inject ourselves."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from cosim.fmu import FmuInstance
from cosim.observer import (
    BAND,
    HOLD,
    controller_values,
    convergence_times,
    events,
    observer_metrics,
    with_observer_truth,
)
from cosim.scenario import build_system, load_scenario

DOFS = ("x", "y", "z", "phi", "theta", "psi")
NU = ("u", "v", "w", "p", "q", "r")
FORCES = ("X", "Y", "Z", "K", "M", "N")
REFS = [f"{k}.{d}" for k in ("eta_d", "eta_d_dot", "eta_d_ddot") for d in DOFS]
M = 28.0

# a vehicle that is exactly the controller's nominal model (50)-(52): no added mass, linear damping only,
# CG at the origin, CB 2 cm above it, 9 N of net buoyancy
NOMINAL_PLANT = {
    "noise": False, "m": M, "g": 9.81, "B": M * 9.81 + 9.0, "Ix": 0.35, "Iy": 0.69, "Iz": 0.65,
    "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0, "xG": 0.0, "yG": 0.0, "zG": 0.0, "xB": 0.0, "yB": 0.0, "zB": -0.02,
    **{n: 0.0 for n in ("Xudot", "Yvdot", "Zwdot", "Kpdot", "Mqdot", "Nrdot", "Xuu", "Yvv", "Zww", "Kpp", "Mqq",
                        "Nrr")},
    "Xu": -30.0, "Yv": -70.0, "Zw": -80.0, "Kp": -1.4, "Mq": -2.5, "Nr": -2.9, "eta0.z": 0.2,
    **{f"tau_max.{f}": 1000.0 for f in FORCES},
}


def heave_push(t: float) -> float:
    """5 N, then a 3 N sine at 0.2 Hz, then a step to -4 N, then nothing (N, body frame)."""
    if t < 20.0:
        return 5.0
    if t < 40.0:
        return 3.0 * math.sin(2.0 * math.pi * 0.2 * t)
    return -4.0 if t < 60.0 else 0.0


def _loop(fmus, steps: int, h: float = 0.05) -> tuple[np.ndarray, list[float]]:
    """Controller, then plant, then references, each step (the paper's loop), with the push held over
    each interval; the log has the master's column names."""
    columns = (["time"] + [f"plant.eta.{d}" for d in DOFS] + [f"plant.nu.{n}" for n in NU]
               + [f"plant.tau_applied.{f}" for f in FORCES] + [f"controller.d_hat.{d}" for d in DOFS])
    held = [0.0]
    sc = load_scenario("s1_nominal")
    controller = {"law": 2, "delay": 0}
    with FmuInstance(fmus["AuvPlant"], "plant", NOMINAL_PLANT) as p, \
            FmuInstance(fmus["StaController"], "ctrl", controller) as c, \
            FmuInstance(fmus["Trajectory"], "ref") as r:
        def row(t):
            return [t, *p.get([f"eta.{d}" for d in DOFS]), *p.get([f"nu.{n}" for n in NU]),
                    *p.get([f"tau_applied.{f}" for f in FORCES]), *c.get([f"d_hat.{d}" for d in DOFS])]

        rows = [row(0.0)]
        for k in range(steps):
            t = k * h
            c.set([f"eta.{d}" for d in DOFS] + [f"nu.{n}" for n in NU] + REFS,
                  np.concatenate([p.get([f"eta.{d}" for d in DOFS]), p.get([f"nu.{n}" for n in NU]), r.get(REFS)]))
            c.do_step(h, t)
            p.set([f"tau.{f}" for f in FORCES], c.get([f"tau.{f}" for f in FORCES]))
            w = heave_push(t)
            p.set(["w.Z"], [w])
            held.append(w)
            p.do_step(h, t)
            r.do_step(h, t)
            rows.append(row(t + h))
    data = np.array([tuple(x) for x in rows], dtype=[(n, "f8") for n in columns])
    system = build_system(sc, "RPD", fmus["AuvPlant"].parent, overrides={"controller": controller})
    return with_observer_truth(data, controller_values(system), h), held


def test_the_true_disturbance_is_the_injected_force_and_the_observer_converges_to_it(fmus):
    data, held = _loop(fmus, steps=1400)
    injected = np.array(held) / M  # earth-frame heave, roll and pitch stay zero on this vehicle
    gap = np.abs(data["observer.d.z"][1:] - injected[1:])
    others = max(float(np.nanmax(np.abs(data[f"observer.d.{d}"][1:]))) for d in ("x", "y", "phi", "theta", "psi"))
    print(f"true heave disturbance against the injected force / m over 70 s: median difference "
          f"{np.median(gap):.1e}, largest {gap.max():.1e} m/s2 (in the interval after a step of the force, where "
          f"the trapezoid's O(h^2) is largest); largest true disturbance in the other DOF {others:.1e}")
    assert np.median(gap) < 1e-5 and gap.max() < 5e-4  # against a 0.18 m/s2 force: 0.3 % at worst
    assert others < 5e-4  # yaw turns: the same O(h^2) of its own motion
    # the estimate: after each change (t = 0, 20 s, 40 s, 60 s) the 0.5 s mean error is within the band
    # within a second, and stays within a hundredth of it between changes
    t, error = data["time"], data["observer.error.z"]
    for start in (0.0, 20.0, 40.0, 60.0):
        k = int(round(start / 0.05)) + 1
        window = error[k: k + int(HOLD / 0.05) * 3]
        settled = error[k + 20: k + 380] if start < 60 else error[k + 20:]
        print(f"after {start:4.1f} s: largest error {np.nanmax(np.abs(window)):.3f}, after 1 s "
              f"{np.nanmax(np.abs(settled)):.2e} m/s2")
        assert np.nanmax(np.abs(settled)) < 0.01 * BAND["z"] / 0.05
    times = convergence_times(data, "z")
    assert times[0] <= 1.0
    assert len(t) == 1401


def test_under_perfect_knowledge_the_error_is_half_the_drift_change(fmus):
    """Inside the sliding band the implicit step estimates (sigma_k - sigma_k-1)/h - f_k-1; the truth uses
    the interval's mean drift, so the error is (f_k - f_k-1)/2: small while the depth reference moves,
    and going to zero while the vehicle holds its depth against the constant push (before 5 s)."""
    data, _ = _loop(fmus, steps=400)
    holding, moving = data["observer.error.z"][60:100], data["observer.error.z"][200:399]
    assert np.all(data["observer.sliding.z"][60:399] == 1.0)
    print(f"error while sliding: {np.max(np.abs(holding)):.1e} m/s2 holding the depth (3-5 s), "
          f"{np.max(np.abs(moving)):.1e} m/s2 as the depth reference moves (10-20 s)")
    assert np.max(np.abs(holding)) < 5e-5 and np.max(np.abs(moving)) < 1e-3


@pytest.mark.parametrize("metric", ["rmse", "int", "chatter"])
def test_summary_metrics_cover_every_controlled_dof(fmus, tmp_path, metric):
    from cosim.api import run

    entries = run("s4_pushes", laws=["RPD"], out=tmp_path, fmu_dir=fmus["AuvPlant"].parent, stop_time=12.0,
                  progress=False)
    entry = entries["RPD"]
    assert set(entry[metric]) == {"z", "psi"}
    assert set(entry["observer"]) >= {"converge", "rms", "max", "outside"}
    assert all(entry["observer"]["outside"][d] is not None for d in ("z", "psi"))


# -- the convergence metrics on a log made by hand -------------------------------------------------------
H = 0.0625  # binary-exact sample times, so "at or after" is exact; WINDOW = 8 samples, HOLD = 16


def _log(error, sliding, pushing_rows=(), rope_change_row=None) -> np.ndarray:
    n = len(error)
    names = ["time", "observer.error.z", "observer.sliding.z", "disturbance.w.Z", "plant.rope.T"]
    data = np.zeros(n, dtype=[(c, "f8") for c in names])
    data["time"] = np.arange(n) * H
    data["observer.error.z"] = error
    data["observer.sliding.z"] = sliding
    data["disturbance.w.Z"][list(pushing_rows)] = 7.0
    data["plant.rope.T"] = 10.0
    if rope_change_row is not None:
        data["plant.rope.T"][rope_change_row:] = 0.0
    return data


def _three_events() -> np.ndarray:
    """Start (row 1), a push from row 80 (t = 5 s) and a lift-off at row 192 (t = 12 s), to t = 20 s. The
    error is 1 until 2 s, 0.5 from the push until 7 s then 0.01, 0.3 from the lift-off until 13 s then 0;
    the observer leaves its sliding band for 20 samples of the push."""
    error = np.zeros(321)
    error[:32], error[80:112], error[112:192], error[192:208] = 1.0, 0.5, 0.01, 0.3
    sliding = np.ones(321)
    sliding[0], sliding[80:100] = math.nan, 0.0
    return _log(error, sliding, pushing_rows=range(80, 96), rope_change_row=192)


def test_events_are_the_start_each_push_and_each_change_of_rope_tension():
    assert events(_three_events()) == [1, 80, 192]


def test_a_push_in_any_force_is_an_event_from_the_second_row_on():
    data = np.zeros(12, dtype=[(c, "f8") for c in ("time", "disturbance.w.X", "disturbance.w.Z")])
    data["disturbance.w.X"][[1, 2, 6]] = [1.0, 1.0, -2.0]  # a push at the start, and one later
    data["disturbance.w.Z"][[4, 9]] = 5.0
    assert events(data) == [1, 4, 6, 9]
    data["disturbance.w.X"][1] = 0.0  # now the first push begins at row 2
    assert events(data) == [1, 2, 4, 6, 9]


def test_the_first_sample_counts_in_the_first_windows():
    """An error of 1 in row 0 only: the 8-sample mean is out of the band until row 8 leaves it behind."""
    single = _log(np.r_[1.0, np.zeros(99)], np.ones(100))
    assert convergence_times(single, "z") == [7 * H]


def test_convergence_metrics_of_a_log_made_by_hand():
    """Converged once the 8-sample mean of the error stays within 0.05 for 16 samples: at row 39 (the
    first window without the 1.0), 119 (without the 0.5: 0.5/8 + 7 x 0.01/8 = 0.071 is still out) and
    214 (one 0.3 in the window is 0.0375, in). RMS and maximum from row 39 (t[1] + 2.375 s) on."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no mean of nothing, no NaN arithmetic on the way
        got = observer_metrics(_three_events(), "z")
    assert convergence_times(_three_events(), "z") == [38 * H, 39 * H, 22 * H]
    squares = 32 * 0.5**2 + 80 * 0.01**2 + 16 * 0.3**2  # rows 80..111, 112..191, 192..207; 282 rows from 39
    assert got == {"converge": 38 * H, "converge_events": 39 * H, "events": 3,
                   "rms": pytest.approx(math.sqrt(squares / 282), rel=1e-12), "max": 0.5, "outside": 20 / 320}


def test_convergence_metrics_when_the_observer_never_converges_or_meets_no_event():
    never = _log(np.full(200, 0.5), np.ones(200))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = observer_metrics(never, "z")
    assert math.isnan(got["converge"]) and math.isnan(got["rms"]) and math.isnan(got["max"])
    assert got["events"] == 1 and got["converge_events"] == 0.0 and got["outside"] == 0.0
    lost = _three_events()
    lost["observer.error.z"][80:] = 0.5  # the push is never recovered from
    assert observer_metrics(lost, "z")["converge"] == 38 * H
    assert math.isnan(observer_metrics(lost, "z")["converge_events"])
    late = _three_events()
    late["observer.error.z"][192:] = 0.5  # the push is recovered from, the lift-off never
    times = convergence_times(late, "z")
    assert times[1] == 39 * H and math.isnan(times[2])
    assert math.isnan(observer_metrics(late, "z")["converge_events"])


def test_the_truth_equals_its_definition_in_numpy_on_a_tumbling_state():
    """d_k from the matrix forms (plant/dynamics.py's J, controller/nominal_matrices.py's C, D, g), on
    five rows of a state with roll, pitch and yaw all moving: no frame or index may be swapped."""
    from controller.nominal_matrices import evaluate
    from cosim.observer import nominal_model, true_disturbance
    from plant.dynamics import J

    rows, h = 5, 0.05
    k = np.arange(rows)[:, None]
    eta = np.array([0.1, -0.2, 0.5, 0.15, -0.1, 0.3]) + k * np.array([0.01, 0.02, -0.01, 0.02, 0.015, -0.03])
    nu = np.array([0.2, -0.1, 0.05, 0.1, -0.2, 0.15]) + k * np.array([0.01, -0.02, 0.03, -0.01, 0.02, 0.01])
    tau = np.array([3.0, -2.0, 5.0, 0.4, -0.3, 0.2]) + k * 0.1
    names = [f"plant.eta.{d}" for d in DOFS] + [f"plant.nu.{n}" for n in NU] + \
        [f"plant.tau_applied.{f}" for f in FORCES]
    data = np.zeros(rows, dtype=[(n, "f8") for n in names])
    for j in range(6):
        data[f"plant.eta.{DOFS[j]}"], data[f"plant.nu.{NU[j]}"] = eta[:, j], nu[:, j]
        data[f"plant.tau_applied.{FORCES[j]}"] = tau[:, j]
    values = {"nominal.m": 31.0, "nominal.Ix": 0.4, "nominal.Iy": 0.8, "nominal.Iz": 0.7, "nominal.W": 300.0,
              "nominal.B": 310.0, "nominal.zB": -0.03, **{f"nominal.d.{f}": 5.0 + i for i, f in enumerate(FORCES)},
              **{f"Gamma.{d}": 0.5 + 0.1 * i for i, d in enumerate(DOFS)}}
    model = nominal_model(values)
    gamma = np.array([values[f"Gamma.{d}"] for d in DOFS])
    Minv = 1.0 / np.array([model.m, model.m, model.m, model.Ix, model.Iy, model.Iz])

    def sigma_and_drift(i, force):
        Ji = J(eta[i])
        z2 = Ji @ nu[i]
        C, D, g = evaluate(model, eta[i], z2)
        return z2 + gamma * eta[i], Minv * (np.linalg.solve(Ji.T, force) - C @ z2 - D @ z2 - g) + gamma * z2

    expected = np.full((rows, 6), np.nan)
    for i in range(1, rows):
        s0, f0 = sigma_and_drift(i - 1, tau[i])
        s1, f1 = sigma_and_drift(i, tau[i])
        expected[i] = (s1 - s0) / h - 0.5 * (f0 + f1)
    got = true_disturbance(data, values, h)
    print(got[1])
    assert np.isnan(got[0]).all()
    np.testing.assert_allclose(got[1:], expected[1:], rtol=1e-10, atol=1e-10)


def test_sliding_is_a_step_below_h_k2_over_2_and_needs_our_controller_and_plant():
    """K2.z = 4, h = 0.05: the estimate may move by h K2/2 = 0.1 per sample at the most; a step of 0.1
    is the observer saturated (not sliding), 0.05 and 0.01 are inside the band. The logged d_hat
    describes the interval one row earlier."""
    from cosim.observer import DOFS as OBS_DOFS

    rows, h = 6, 0.05
    names = [f"plant.eta.{d}" for d in DOFS] + [f"plant.nu.{n}" for n in NU] + \
        [f"plant.tau_applied.{f}" for f in FORCES] + [f"controller.d_hat.{d}" for d in OBS_DOFS]
    data = np.zeros(rows, dtype=[(n, "f8") for n in names])
    data["controller.d_hat.z"] = [0.0, 0.0, 0.05, 0.15, 0.25, 0.26]
    values = {"nominal.m": 28.0, "nominal.Ix": 0.35, "nominal.Iy": 0.69, "nominal.Iz": 0.65, "nominal.W": 274.68,
              "nominal.B": 283.68, "nominal.zB": -0.02, **{f"nominal.d.{f}": 10.0 for f in FORCES},
              **{f"{g}.{d}": v for d in DOFS for g, v in (("Gamma", 1.0), ("L", 1.0), ("K1", 5.0), ("K2", 4.0))}}
    out = with_observer_truth(data, values, h)
    np.testing.assert_array_equal(out["observer.d_hat.z"], [0.0, 0.05, 0.15, 0.25, 0.26, np.nan])
    np.testing.assert_array_equal(out["observer.sliding.z"], [np.nan, 1.0, 0.0, 0.0, 1.0, np.nan])
    np.testing.assert_array_equal(out["observer.error.z"], out["observer.d_hat.z"] - out["observer.d.z"])
    for missing in ("controller.d_hat.z", "plant.tau_applied.Z"):
        kept = [n for n in names if n != missing]
        assert with_observer_truth(data[kept], values, h).dtype.names == tuple(kept)


def test_convergence_search_ends_at_the_last_sample_that_leaves_a_whole_hold():
    """One event, h = 0.0625 (8-sample window, 16-sample hold), 80 rows: the last start that leaves a
    whole hold is row 79 - 16 = 63. An error that falls to 0 at row 56 is inside from row 63: found;
    from row 57 on it is found by no start. A log that starts at 10 s and one that is inside from its
    first sample after a NaN, count from the event too."""
    def times(error, t0=0.0):
        log = _log(np.asarray(error, float), np.ones(len(error)))
        log["time"] += t0
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return convergence_times(log, "z")

    assert times([1.0] * 56 + [0.0] * 24) == [62 * H]
    assert math.isnan(times([1.0] * 57 + [0.0] * 23)[0])
    assert times([1.0] * 56 + [0.0] * 24, t0=10.0) == [62 * H]
    quiet = [0.0] * 40
    quiet[0] = math.nan  # row 0 has no estimate: its window is 0/0, and it lies before the first event
    assert times(quiet) == [0.0]
    # two events: the first is judged before the second begins, not after it
    log = _log(np.array([1.0] * 20 + [0.0] * 100), np.ones(120), pushing_rows=range(50, 60))
    assert convergence_times(log, "z") == [26 * H, 0.0]  # inside from row 27, held to row 42 < 50
    late = _log(np.array([1.0] * 45 + [0.0] * 75), np.ones(120), pushing_rows=range(50, 60))
    assert math.isnan(convergence_times(late, "z")[0])  # its error settles only after the push began


def test_the_window_is_one_sample_when_the_step_is_half_a_second_or_more():
    log = _log(np.array([1.0, 1.0, 0.0, 0.0, 0.0]), np.ones(5))
    log["time"] = np.arange(5) * 0.5  # WINDOW 0.5 s = 1 sample, HOLD 1 s = 2 samples
    assert convergence_times(log, "z") == [0.5]
