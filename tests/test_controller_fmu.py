"""StaController, Trajectory and Disturbance FMUs through FMI: laws by hand, observer, closed loop, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.laws import Controller, Gains
from controller.nominal import NominalModel
from cosim.fmu import FmuError, FmuInstance

from .conftest import simulate
from .loop import DOFS, FORCES, NU, REFS, closed_loop, rmse

QUIET = {"noise": False}
# A plant that is exactly the controller's nominal model in heave and yaw: no added mass, linear
# damping equal to (51), no products of inertia, r_G = 0 and z_B as the nominal (52).
NOMINAL_PLANT = {
    **QUIET, "Xudot": 0.0, "Yvdot": 0.0, "Zwdot": 0.0, "Kpdot": 0.0, "Mqdot": 0.0, "Nrdot": 0.0,
    "Xu": -30.0, "Yv": -70.0, "Zw": -80.0, "Kp": -1.4, "Mq": -2.5, "Nr": -2.9,
    "Xuu": 0.0, "Yvv": 0.0, "Zww": 0.0, "Kpp": 0.0, "Mqq": 0.0, "Nrr": 0.0,
    "Ixz": 0.0, "zG": 0.0, "zB": -0.02,
}
HOLD = {"z.n": 1, "z.p1": 1.0, "psi.n": 1, "psi.p1": 0.0}  # constant references
LAW = {"PD": 0, "PID": 1, "RPD": 2, "BS": 3, "RBS": 4}


@pytest.mark.parametrize("name", ["StaController", "Trajectory", "Disturbance"])
def test_validate_fmu_reports_nothing(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


def test_law_parameter_documents_its_integer_codes(fmus):
    with FmuInstance(fmus["StaController"], "c") as c:
        assert c.variable("law").description == "0=PD, 1=PID, 2=RPD, 3=BS, 4=RBS"


# -- each law against the equations, computed by hand for one input vector ------------------------
# eta = [0 0 1 0 0 0.3], nu = [0 0 0.1 0 0 0.05], references below; only z and psi controlled. With
# phi = theta = 0 and only w, r moving, the Coriolis terms of z and psi vanish and J leaves z, psi as is.
INPUT = {
    "eta": [0, 0, 1.0, 0, 0, 0.3], "nu": [0, 0, 0.1, 0, 0, 0.05],
    "eta_d": [0, 0, 1.2, 0, 0, 0.5], "eta_d_dot": [0, 0, 0.05, 0, 0, 0.02],
    "eta_d_ddot": [0, 0, 0.01, 0, 0, 0.001],
}
m, Iz, Dz, Dpsi, net = 28.0, 0.65, 80.0, 2.9, 9.0  # nominal (50)-(52): g_z = B - W = 9 N
# every gain its own value, none its default, so a dropped factor or two gains swapped shows
Kp, Kd, Ki, Lam, Ups = (133.0, 5.5), (47.0, 2.1), (29.0, 0.7), (1.9, 1.3), (2.7, 3.1)
Gam, K2s, beta, beta_BS, Ts = (1.6, 0.8), (3.7, 11.0), 0.03, 0.07, 0.05
GAINS = {"beta": beta, "beta_BS": beta_BS}
for _name, _values in (("Kp", Kp), ("Kd", Kd), ("Ki", Ki), ("Lambda", Lam), ("Upsilon", Ups), ("Gamma", Gam),
                       ("K2", K2s), ("K1", (2.9, 5.3))):
    GAINS.update({f"{_name}.z": _values[0], f"{_name}.psi": _values[1]})
e, edot = (-0.2, -0.2), (0.1 - 0.05, 0.05 - 0.02)
vel, acc_d, vel_d = (0.1, 0.05), (0.01, 0.001), (0.05, 0.02)
mass, damp, grav = (m, Iz), (Dz, Dpsi), (net, 0.0)


def pd_by_hand(i):
    return mass[i] * acc_d[i] + damp[i] * vel_d[i] + grav[i] - Kp[i] * e[i] - Kd[i] * edot[i]


def bs_bracket_by_hand(i):
    F = -(damp[i] * vel[i] + grav[i]) / mass[i]
    e2 = edot[i] + Lam[i] * e[i]
    return acc_d[i] - e[i] - F + Lam[i] * (Lam[i] * e[i] - e2) - Ups[i] * e2


def d_hat_after_one_sample(i, tau_eta0):
    """One implicit STA step with the same measurement twice: r = h f0 (sigma_hat0 = sigma0, d_hat0 = 0)."""
    K2 = K2s[i]
    F = -(damp[i] * vel[i] + grav[i]) / mass[i]
    r = Ts * (F + Gam[i] * vel[i] + tau_eta0 / mass[i])
    band = Ts * Ts * K2 / 2
    return -r / Ts if abs(r) <= band else -Ts * (K2 / 2) * math.copysign(1.0, r)


INPUT_NAMES = [f"eta.{d}" for d in DOFS] + [f"nu.{n}" for n in NU] + REFS
INPUT_VALUES = sum((INPUT[k] for k in ("eta", "nu", "eta_d", "eta_d_dot", "eta_d_ddot")), [])


def law_output(fmus, law, samples, delay=0):
    with FmuInstance(fmus["StaController"], "c", {"law": LAW[law], "delay": delay, **GAINS}) as c:
        c.set(INPUT_NAMES, INPUT_VALUES)
        for _ in range(samples):
            c.do_step(Ts)
        return c.get(["tau.Z", "tau.N"]), c.get(["tau.X", "tau.Y", "tau.K", "tau.M"]), c.get(["K_hat"])[0]


def test_pd_matches_equation_28(fmus):
    (Z, N), rest, _ = law_output(fmus, "PD", 1)
    assert Z == pytest.approx(pd_by_hand(0), rel=1e-12) and N == pytest.approx(pd_by_hand(1), rel=1e-12)
    np.testing.assert_allclose(rest, 0.0, atol=1e-12)  # uncontrolled DOF get nothing


def test_pid_adds_the_integral_from_the_second_sample(fmus):
    (Z, N), _, _ = law_output(fmus, "PID", 2)
    assert Z == pytest.approx(pd_by_hand(0) - Ki[0] * e[0] * Ts, rel=1e-12)
    assert N == pytest.approx(pd_by_hand(1) - Ki[1] * e[1] * Ts, rel=1e-12)


def test_bs_matches_equation_38(fmus):
    (Z, N), _, _ = law_output(fmus, "BS", 1)
    assert Z == pytest.approx(m * bs_bracket_by_hand(0), rel=1e-12)
    assert N == pytest.approx(Iz * bs_bracket_by_hand(1), rel=1e-12)


@pytest.mark.parametrize("delay", [0, 1])
def test_rpd_matches_equations_29_30(fmus, delay):
    """With delay 0 the first command acts over the first interval; with delay 1 nothing does yet (the
    plant's input starts at 0), and the observer's drift follows."""
    (Z, N), _, K_hat_out = law_output(fmus, "RPD", 2, delay)
    K_hat = Ts * beta * math.hypot(*edot)  # (30) integrated over the first sample
    assert K_hat_out == pytest.approx(2.0 * K_hat, rel=1e-12)  # and over the second, as the FMU reports it
    for i, got in enumerate((Z, N)):
        d_hat = d_hat_after_one_sample(i, pd_by_hand(i) if delay == 0 else 0.0)
        want = pd_by_hand(i) - mass[i] * d_hat - K_hat * math.copysign(1.0, edot[i])
        assert got == pytest.approx(want, rel=1e-12)


def test_rbs_matches_equations_39_40(fmus):
    (Z, N), _, K_hat_out = law_output(fmus, "RBS", 2)
    e2 = [edot[i] + Lam[i] * e[i] for i in range(2)]
    K_hat = Ts * beta_BS * math.hypot(*e2)  # (40)
    assert K_hat_out == pytest.approx(2.0 * K_hat, rel=1e-12)
    for i, got in enumerate((Z, N)):
        d_hat = d_hat_after_one_sample(i, mass[i] * bs_bracket_by_hand(i))
        want = mass[i] * (bs_bracket_by_hand(i) - d_hat - K_hat * math.copysign(1.0, e2[i]))
        assert got == pytest.approx(want, rel=1e-12)


# -- the observer against a known plant -----------------------------------------------------------
def observer_run(fmus, w_of_t, steps=600):
    """PD on a plant equal to the nominal model with a known external force; returns d and d_hat (z)."""
    names = {"eta": [f"eta.{d}" for d in DOFS], "nu": [f"nu.{n}" for n in NU]}
    with FmuInstance(fmus["AuvPlant"], "p", {**NOMINAL_PLANT, "eta0.z": 1.0}) as p, \
            FmuInstance(fmus["StaController"], "c", {"law": LAW["PD"], "delay": 0}) as c, \
            FmuInstance(fmus["Trajectory"], "r", HOLD) as r:
        d, d_hat = [], []
        for k in range(steps):
            c.set(names["eta"] + names["nu"] + REFS, np.concatenate([p.get(names["eta"]), p.get(names["nu"]),
                                                                      r.get(REFS)]))
            c.do_step(0.05)
            w = w_of_t(k * 0.05)
            p.set([f"tau.{f}" for f in FORCES], c.get([f"tau.{f}" for f in FORCES]))
            p.set(["w.Z"], [w])
            p.do_step(0.05)
            r.do_step(0.05)
            # d_hat at sample k+1 estimates the disturbance acting over [t_k, t_k+1]
            d.append(w / 28.0)
            d_hat.append(c.get(["d_hat.z"])[0])
    return np.array(d), np.roll(np.array(d_hat), -1)[:-1], np.array(d)[:-1]


def settle_time(err, bound, dt=0.05):
    outside = np.flatnonzero(np.abs(err) > bound)
    return 0.0 if outside.size == 0 else (outside[-1] + 1) * dt


@pytest.mark.parametrize(
    "case, w_of_t, bound",
    [
        ("constant 5 N", lambda t: 5.0, 1e-3),
        ("slow sine 5 N, 0.05 Hz", lambda t: 5.0 * math.sin(2 * math.pi * 0.05 * t), 2e-3),
        ("step 0 -> 5 N at 10 s", lambda t: 5.0 if t >= 10.0 else 0.0, 1e-3),
    ],
)
def test_observer_converges_in_finite_time_and_stays(fmus, case, w_of_t, bound):
    _, d_hat, d = observer_run(fmus, w_of_t)
    err = d_hat - d
    start = 200 if case.startswith("step") else 0
    t_conv = settle_time(err[start:], bound)
    tail = err[-200:]
    print(f"{case}: d_hat within {bound:g} m/s2 of d after {t_conv:.2f} s"
          f"{' from the step' if start else ''}; last 10 s error peak-to-peak {np.ptp(tail):.2e} m/s2")
    # d = 0.179 m/s2: the bound is 0.6 % of it; the residual is the zero-order hold of the drift f
    # over a sample while the vehicle still moves, not the STA (which is exact for constant d).
    assert t_conv < 5.0
    assert np.max(np.abs(tail)) <= bound


# -- closed loop against the vehicle ---------------------------------------------------------------
@pytest.mark.parametrize("law", ["PD", "PID", "RPD", "BS", "RBS"])
def test_every_law_tracks_the_default_references(fmus, law):
    log = closed_loop(fmus, LAW[law], steps=800)  # 40 s: the dive and the first turn
    z, psi = rmse(log, 2), math.degrees(rmse(log, 5))
    print(f"{law}: RMSE z {z:.4f} m, psi {psi:.4f} deg (nominal plant, sensor noise on)")
    assert z < 0.01 and psi < 0.5


@pytest.mark.parametrize("baseline, robust", [("PD", "RPD"), ("BS", "RBS")])
def test_observer_removes_the_steady_state_error_of_a_constant_disturbance(fmus, baseline, robust):
    plant = {**QUIET, "floater.B": 9.0}  # scenario 2's floater: 9 N the nominal model does not know
    offsets = {}
    for law in (baseline, robust):
        log = closed_loop(fmus, LAW[law], plant=plant, trajectory=HOLD, steps=600)
        offsets[law] = float(np.mean(log["eta"][-200:, 2] - 1.0))
    print(f"steady depth error with a 9 N floater: {baseline} {offsets[baseline] * 1000:.2f} mm, "
          f"{robust} {offsets[robust] * 1000:.4f} mm")
    assert abs(offsets[baseline]) > 0.02
    assert abs(offsets[robust]) < 1e-4


def test_yaw_error_is_wrapped_and_the_heading_unwrapped(fmus):
    names = [f"eta.{d}" for d in DOFS] + ["eta_d.psi"]
    with FmuInstance(fmus["StaController"], "c", {"law": LAW["PD"]}) as c:
        sigma = []
        for psi in (3.10, -3.12, -3.05):  # a plant that wraps its heading across +-pi
            c.set(names, [0, 0, 0, 0, 0, psi, -3.1])
            c.do_step(0.05)
            sigma.append(c.get(["sigma_hat.psi"])[0])
            e_psi = c.get(["e.psi"])[0]
            assert -math.pi < e_psi <= math.pi
        assert e_psi == pytest.approx((-3.05 + 2 * math.pi) - (-3.1) - 2 * math.pi, abs=1e-12)
    assert max(abs(np.diff(sigma))) < 0.5, f"sigma_hat.psi jumped: {sigma}"


@settings(max_examples=100, deadline=None)
@given(
    eta=st.lists(st.floats(-1.2, 1.2), min_size=6, max_size=6),
    rest=st.lists(st.floats(-1.0, 1.0), min_size=24, max_size=24),
    psi_turns=st.integers(-2, 2),
)
def test_scalar_pd_law_equals_the_matrix_form(eta, rest, psi_turns):
    """The controller works in plain floats; with every DOF controlled and the coupling terms alive it
    must equal eq. (28) written with the nominal model's matrices C_eta, D_eta, g_eta and J(eta)."""
    from controller.nominal_matrices import evaluate
    from plant.dynamics import J

    eta[5] += 2.0 * math.pi * psi_turns
    nu, eta_d, eta_d_dot, eta_d_ddot = (rest[i:i + 6] for i in range(0, 24, 6))
    c = Controller(law="PD", controlled=(True,) * 6, tau_max=(1e9,) * 6)
    out = c.update(eta, nu, eta_d, eta_d_dot, eta_d_ddot)
    Jk = J(np.array(eta))
    eta_dot = Jk @ np.array(nu)
    C, D, g = evaluate(NominalModel(), eta, eta_dot)
    e = np.array(eta) - eta_d
    e[3:] = (e[3:] + math.pi) % (2.0 * math.pi) - math.pi
    M = np.diag([28.0, 28.0, 28.0, 0.35, 0.69, 0.65])
    tau_eta = M @ eta_d_ddot + (C + D) @ eta_d_dot + g - np.array(c.Kp) * e - np.array(c.Kd) * (eta_dot - eta_d_dot)
    np.testing.assert_allclose(out.tau_eta, tau_eta, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(out.tau, Jk.T @ tau_eta, rtol=1e-10, atol=1e-10)


@settings(max_examples=100, deadline=None)
@given(eta=st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6),
       tau=st.lists(st.floats(-100.0, 100.0), min_size=6, max_size=6))
def test_saturated_force_is_carried_back_to_the_earth_frame_exactly(eta, tau):
    """While saturated, anti-windup and the observer use the earth-frame force that was applied: J^-T tau."""
    from controller.laws import earth_from_body
    from plant.dynamics import J
    from plant.kinematics import rotation_rows

    tau_eta = earth_from_body(rotation_rows(*eta[3:]), eta[3], eta[4], tau)
    np.testing.assert_allclose(J(np.array(eta)).T @ tau_eta, tau, rtol=1e-12, atol=1e-11)


def test_pid_integral_and_adaptive_gain_do_not_wind_up_while_saturated():
    for law in ("PID", "RPD"):
        c = Controller(law=law, tau_max=(65, 65, 5.0, 16, 16, 16), gains=Gains(beta=1.0))
        hold = [0] * 6
        out = [c.update([0, 0, 0.0, 0, 0, 0], hold, [0, 0, 1.0, 0, 0, 0], hold, hold) for _ in range(100)]
        assert all(o.saturated for o in out[1:])
        assert c.integral == [0.0] * 6 and c.K_hat == 0.0 if law == "PID" else c.K_hat < 1e-9
        assert out[-1].tau[2] == 5.0


def test_reference_is_c2_and_hits_its_waypoints(fmus):
    dt = 0.01
    log = simulate(fmus["Trajectory"], {}, steps=6000, dt=dt,
                   outputs=["eta_d.z", "eta_d_dot.z", "eta_d_ddot.z", "eta_d.psi", "eta_d_ddot.psi"])
    t = log["time"]
    for when, depth in ((0.0, 0.2), (5.0, 0.2), (28.0, 1.6), (35.0, 1.6), (55.0, 0.5)):
        assert log["eta_d.z"][int(round(when / dt))] == pytest.approx(depth, abs=1e-12)
    for when, yaw in ((20.0, 60.0), (50.0, -30.0)):
        assert math.degrees(log["eta_d.psi"][int(round(when / dt))]) == pytest.approx(yaw, abs=1e-9)
    # derivatives consistent with the position, and acceleration continuous (bounded jerk)
    np.testing.assert_allclose(np.gradient(log["eta_d.z"], t)[1:-1], log["eta_d_dot.z"][1:-1], atol=2e-5)
    # (at the joins the jerk jumps, so the central difference errs by O(dt * jerk) there)
    np.testing.assert_allclose(np.gradient(log["eta_d_dot.z"], t)[1:-1], log["eta_d_ddot.z"][1:-1], atol=1e-4)
    for acc in ("eta_d_ddot.z", "eta_d_ddot.psi"):
        jump = np.max(np.abs(np.diff(log[acc])))
        print(f"{acc}: largest change between 10 ms samples {jump:.2e} (continuous: O(dt * jerk))")
        assert jump < 1e-3


def test_disturbance_pulses_are_smooth_and_placed(fmus):
    params = {"pulse1.t0": 2.0, "pulse1.duration": 1.0, "pulse1.dof": 2, "pulse1.amplitude": 20.0,
              "pulse2.t0": 2.5, "pulse2.duration": 2.0, "pulse2.dof": 5, "pulse2.amplitude": -3.0}
    log = simulate(fmus["Disturbance"], params, steps=500, dt=0.01, outputs=["w.Z", "w.N", "w.X"])
    t = log["time"]
    assert log["w.Z"][np.argmin(abs(t - 2.5))] == pytest.approx(20.0)
    assert log["w.N"][np.argmin(abs(t - 3.5))] == pytest.approx(-3.0)
    assert np.all(log["w.Z"][(t < 2.0) | (t > 3.0)] == 0.0) and np.all(log["w.X"] == 0.0)


# -- bad input -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "params, needle",
    [({"K1.z": -1.0}, "K1.z"), ({"K2.psi": -1.0}, "K2.psi"), ({"L.z": 0.0}, "L.z"), ({"Gamma.z": 0.0}, "Gamma"),
     ({"Kp.z": 0.0}, "Kp.z"),
     ({"Kd.psi": -2.0}, "Kd.psi"), ({"law": 7}, "law = 7"), ({"Ts": 0.0}, "Ts"), ({"observer.scheme": 5}, "scheme"),
     ({"nominal.m": -28.0}, "nominal.m"), ({"law": 3, "Upsilon.z": 0.0}, "Upsilon.z")],
)
def test_bad_controller_parameters_name_the_value(fmus, params, needle):
    with pytest.raises(FmuError, match=needle.replace(".", r"\.")):
        FmuInstance(fmus["StaController"], "bad", params)


def test_nan_input_and_wrong_step_are_refused(fmus):
    with FmuInstance(fmus["StaController"], "c") as c:
        c.set(["eta.z"], [math.nan])
        with pytest.raises(FmuError, match="input eta"):
            c.do_step(0.05)
    with FmuInstance(fmus["StaController"], "c") as c:
        with pytest.raises(FmuError, match="does not match the sample time"):
            c.do_step(0.1)


def outputs_after_each_step(path, steps):
    """The controller's outputs after each of ``steps``, its inputs moving from sample to sample; a step
    shorter than 1e-6 Ts is given inputs three times as large, which it must not take."""
    with FmuInstance(path, "c", {"law": LAW["RPD"], **GAINS}) as c:
        rows, sample = [], 0
        for h in steps:
            sliver = h < 1e-6 * Ts
            c.set(INPUT_NAMES, np.array(INPUT_VALUES) * (3.0 if sliver else 1.0 + 0.01 * sample))
            c.do_step(h)
            sample += not sliver
            rows.append(c.get(c.names("output")))
        return np.array(rows)


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_a_step_off_ts_by_round_off_is_a_sample_and_a_sliver_of_a_step_does_nothing(request, version):
    path = request.getfixturevalue(version)["StaController"]
    regular = outputs_after_each_step(path, [Ts] * 4)
    # slivers add up to 0.6e-6 Ts between two samples: 1.2e-6 Ts in all, but not since one sample
    steps = [Ts, Ts * (1 + 1e-12), 1.8e-12, 3e-8, Ts, 3e-8, Ts]
    host = outputs_after_each_step(path, steps)
    assert not np.array_equal(regular[1], regular[2])  # the samples move the outputs (observer included)
    slivers = [i for i, h in enumerate(steps) if h < 1e-6 * Ts]
    assert np.array_equal(np.delete(host, slivers, axis=0), regular)  # bit for bit
    for i in slivers:
        assert np.array_equal(host[i], host[i - 1])  # a sliver holds every output


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
@pytest.mark.parametrize("name", ["StaController", "AuvPlant", "Trajectory", "Disturbance"])
def test_the_last_step_of_a_host_that_adds_up_its_clock_is_accepted(request, version, name):
    """OMSimulator adds 0.05 s per step and stops with a step of 70 s minus its clock. The controller holds
    its outputs over it; the others advance by it (the plant's sensors take a sample, as at every step)."""
    params = {"law": LAW["RPD"], **GAINS} if name == "StaController" else {}
    with FmuInstance(request.getfixturevalue(version)[name], "last", params) as f:
        if name == "StaController":
            f.set(INPUT_NAMES, INPUT_VALUES)
        held = [n for n in f.names("output") if not n.startswith("y.")]
        for _ in range(1400):
            f.do_step(Ts)  # the clock: f.time += Ts
        last = 70.0 - f.time
        assert 1e-12 < last < 2e-12  # 1.8e-12 s
        before = f.get(held)
        f.do_step(last)
        after = f.get(held)
        if name == "StaController":
            assert np.array_equal(after, before)
        else:
            np.testing.assert_allclose(after, before, rtol=0, atol=1e-9)
        if version == "fmus3":  # the FMU's clock is the host's
            assert f.get(["time"])[0] == f.time == 70.0


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
@pytest.mark.parametrize("steps", [[0.04], [Ts, 1.2e-7], [3e-8, 3e-8]],
                         ids=["0.04 s", "2.4e-6 Ts", "slivers adding up to 1.2e-6 Ts"])
def test_a_step_that_is_not_ts_or_round_off_is_refused(request, version, steps):
    with FmuInstance(request.getfixturevalue(version)["StaController"], "c") as c:
        for h in steps[:-1]:
            c.do_step(h)
        with pytest.raises(FmuError, match=rf"communication step {steps[-1]!r} s does not match the sample "
                                           r"time Ts = 0\.05 s"):
            c.do_step(steps[-1])


@pytest.mark.parametrize("params, needle", [({"z.n": 0}, "z.n"), ({"psi.t2": -1.0}, "increase")])
def test_bad_trajectory_parameters(fmus, params, needle):
    with pytest.raises(FmuError, match=needle):
        FmuInstance(fmus["Trajectory"], "bad", params)


def test_bad_disturbance_parameters(fmus):
    with pytest.raises(FmuError, match="pulse3.dof"):
        FmuInstance(fmus["Disturbance"], "bad", {"pulse3.dof": 9})


def test_pulses_and_references_refuse_bad_values_by_name():
    from controller.disturbance import Pulse
    from controller.laws import _six
    from controller.trajectory import DEFAULT_WAYPOINTS, Reference

    for dof in (0, 5):
        assert Pulse(t0=1.0, duration=2.0, dof=dof, amplitude=3.0).validate() is not None
    cases = [(dict(dof=6), "pulse.dof = 6 must be 0..5 (X Y Z K M N)"),
             (dict(dof=-1), "pulse.dof = -1 must be 0..5 (X Y Z K M N)"),
             (dict(duration=0.0), "pulse.duration = 0.0 must be > 0"),
             (dict(t0=math.inf), "pulse.t0 = inf is not finite"),
             (dict(amplitude=math.nan), "pulse.amplitude = nan is not finite")]
    for change, message in cases:
        with pytest.raises(ValueError) as err:
            Pulse(**{**dict(t0=1.0, duration=2.0, dof=2, amplitude=3.0), **change}).validate()
        assert str(err.value) == message
    with pytest.raises(ValueError) as err:
        Pulse(t0=1.0, duration=-1.0, dof=2, amplitude=3.0).validate("pulse4")
    assert str(err.value) == "pulse4.duration = -1.0 must be > 0"
    with pytest.raises(ValueError) as err:
        Reference({"z": [(0.0, 0.2)], "rudder": [(0.0, 1.0)]})
    assert str(err.value) == "unknown DOF ['rudder'] in waypoints; DOF are ('x', 'y', 'z', 'phi', 'theta', 'psi')"
    with pytest.raises(ValueError, match=r"^psi: waypoint times must increase by at least 1e-06 s, got 2.0 then 1.0$"):
        Reference({"psi": [(2.0, 0.0), (1.0, 0.5)]})
    held = Reference({"z": [(0.0, 0.7)]})
    assert [list(v) for v in held(3.0)] == [[0.0, 0.0, 0.7, 0.0, 0.0, 0.0], [0.0] * 6, [0.0] * 6]
    assert [list(v) for v in Reference()(12.0)] == [list(v) for v in Reference(DEFAULT_WAYPOINTS)(12.0)]
    assert _six(2) == [2.0] * 6 and _six((1, 2, 3, 4, 5, 6)) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]


def test_a_non_finite_input_is_refused_naming_the_input():
    from controller.laws import Controller

    c = Controller(law="RPD")
    zero = [0.0] * 6
    for name in ("eta", "nu", "eta_d", "eta_d_dot", "eta_d_ddot"):
        args = {n: list(zero) for n in ("eta", "nu", "eta_d", "eta_d_dot", "eta_d_ddot")}
        args[name][2] = math.nan
        with pytest.raises(ValueError) as err:
            c.update(*args.values())
        assert str(err.value) == f"input {name} = [0.0, 0.0, nan, 0.0, 0.0, 0.0] is not finite"


@pytest.mark.parametrize("make, message", [
    (lambda: Controller(law="LQR"), "unknown law 'LQR'; known laws: PD, PID, RPD, BS, RBS"),
    (lambda: Controller(delay=2), "parameter delay = 2 must be 0 (Gauss-Seidel, controller first) or 1 (Jacobi) "
                                  "samples"),
    (lambda: Controller(tau_max=(10.0,) * 5 + (0.0,)), "actuator limits tau_max = (10.0, 10.0, 10.0, 10.0, 10.0, "
                                                      "0.0) must all be > 0"),
    (lambda: Controller(law="PD", gains=Gains(Kp=(1.0, 1.0, 1.0, 0.0, 1.0, 1.0)), controlled=(True,) * 6),
     "gain Kp.phi = 0.0 must be > 0 for PD (positive definite)"),
    (lambda: Controller(law="BS", gains=Gains(Upsilon=(1.0, 1.0, 1.0, 1.0, -1.0, 1.0)), controlled=(True,) * 6),
     "gain Upsilon.theta = -1.0 must be > 0 for BS (positive definite)"),
    (lambda: Controller(law="RPD", gains=Gains(beta_BS=-0.1)), "gain beta_BS = -0.1 must be >= 0"),
    (lambda: NominalModel(m=0.0), "parameter nominal.m = 0.0 must be > 0"),
    (lambda: NominalModel(d=(1.0, 1.0, 1.0, 1.0, -0.5, 1.0)), "parameter nominal.d.M = -0.5 must be >= 0"),
    (lambda: NominalModel(zB=math.nan), "parameter nominal.zB = nan is not finite"),
])
def test_the_controllers_parameters_are_refused_with_their_value(make, message):
    with pytest.raises(ValueError) as err:
        make()
    assert str(err.value) == message


def test_the_observers_gains_and_substeps_are_refused_with_their_value_and_zero_damping_is_allowed():
    from controller.observer import StaObserver

    for name, gains in (("K1", ([1.0] * 5 + [0.0], [1.0] * 6, [1.0] * 6)),
                        ("K2", ([1.0] * 6, [1.0, -2.0] + [1.0] * 4, [1.0] * 6)),
                        ("Gamma", ([1.0] * 6, [1.0] * 6, [1.0, 1.0, 0.0, 1.0, 1.0, 1.0]))):
        with pytest.raises(ValueError) as err:
            StaObserver(*gains, h=0.05)
        index = {"K1": 5, "K2": 1, "Gamma": 2}[name]
        bad = {"K1": 0.0, "K2": -2.0, "Gamma": 0.0}[name]
        assert str(err.value) == f"observer gain {name}[{index}] = {bad!r} must be > 0 (the STA needs " \
                                 "positive-definite gains)"
    with pytest.raises(ValueError) as err:
        StaObserver([1.0] * 6, [1.0] * 6, [1.0] * 6, h=0.05, substeps=1.5)
    assert str(err.value) == "observer substeps = 1.5 must be an integer >= 1"
    fresh = StaObserver([1.0] * 6, [1.0] * 6, [1.0] * 6, h=0.05)
    assert (fresh.substeps, fresh.sigma_hat, fresh.d_hat) == (1, [0.0] * 6, [0.0] * 6)
    assert NominalModel(d=(0.0,) * 6).d == (0.0,) * 6
