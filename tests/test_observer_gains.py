"""The observer's gains from a declared bound, checked against it; the coupling's command delay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.observer import DEFAULT_L, levant_gains, levant_shortfall
from cosim.api import run
from cosim.fmu import FmuInstance
from cosim.results import read_csv

from .test_observer_truth import NOMINAL_PLANT

DOF_INDEX = {"z": 2, "psi": 5}


@pytest.mark.parametrize("L", [0.01, 0.82, 1.0, 3.3, 40.0])
def test_the_default_gains_meet_levants_condition_and_a_smaller_k1_does_not(L):
    K1, K2 = levant_gains(L)
    assert levant_shortfall("z", K1, K2, L) is None
    assert K2 / 2 > L and K1**2 >= 4 * L * (K2 / 2 + L) / (K2 / 2 - L) * (1 - 1e-12)
    assert "K1.z" in levant_shortfall("z", 0.99 * K1, K2, L)
    assert "K2.z" in levant_shortfall("z", K1, 1.9 * L, L)


@pytest.mark.parametrize("version", ["fmus", "fmus3"])
def test_explicit_gains_below_the_condition_are_accepted_with_a_warning_saying_by_how_much(request, version):
    fmus = request.getfixturevalue(version)  # FMI 2.0 formats the message as printf does, FMI 3.0 does not
    with FmuInstance(fmus["StaController"], "warned", {"K2.psi": 4.4, "K1.z": 1.5, "K2.z": 2.2}) as c:
        warnings = [m for status, m in c.messages if status == "warning"]
        c.do_step(0.05)
    print("\n".join(warnings))
    assert any("K2.psi = 4.4" in w and "K2 > 8" in w and "82 % more" in w for w in warnings)
    assert any("K1.z = 1.5" in w and "= 9.165 (511 % more)" in w for w in warnings)


def _paper_run(fmus, tmp_path, scenario, law="RPD", algorithm="gauss-seidel", noise=False, **controller):
    from cosim.scenario import load_scenario

    sc = load_scenario(scenario)
    sc.parameters.setdefault("plant", {})["noise"] = noise
    sc.parameters.setdefault("controller", {}).update(controller)
    out = tmp_path / f"{scenario}_{algorithm}_{noise}_{len(controller)}"
    run(sc, laws=[law], out=out, fmu_dir=fmus["AuvPlant"].parent, algorithm=algorithm, progress=False)
    return read_csv(out / scenario / f"{law}.csv")


def measured_L(data, dof: str) -> float:
    """The largest rate of the true disturbance between two samples after the first second (m/s3,
    rad/s3); in that second the observer's own start from d_hat = 0 moves the vehicle, and with it
    the model-error part of d (1.07 m/s3 in scenario 2's depth)."""
    d = data[f"observer.d.{dof}"][data["time"] >= 1.0]
    return float(np.nanmax(np.abs(np.diff(d))) / (data["time"][1] - data["time"][0]))


def test_the_default_gains_satisfy_the_condition_for_each_scenarios_measured_bound(fmus, tmp_path):
    """Noise-free, in the paper's loop. Scenario 3's payload lands and lifts as a step of 0.1 m/s2, for
    which no bound holds in continuous time (between two samples it is a rate of 1 to 2 m/s3, as the
    step falls within the sample); the observer recovers after it (Table 5), so it is left out here."""
    lines = []
    for scenario in ("s1_nominal", "s2_parametric", "s4_pushes"):
        data = _paper_run(fmus, tmp_path, scenario)
        for dof, i in DOF_INDEX.items():
            L = measured_L(data, dof)
            lines.append(f"{scenario} {dof}: measured L = {L:.3g}, declared {DEFAULT_L[i]:g}")
            K1, K2 = levant_gains(DEFAULT_L[i])
            assert L < DEFAULT_L[i] and levant_shortfall(dof, K1, K2, L) is None, lines[-1]
    print("\n".join(lines))


def test_scenario_4s_yaw_estimate_stays_within_its_bound(fmus, tmp_path):
    data = _paper_run(fmus, tmp_path, "s4_pushes")
    error = data["observer.error.psi"][20:]
    worst = float(np.nanmax(np.abs(error)))
    print(f"scenario 4, noise-free, default gains: yaw estimation error at most {worst:.3f} rad/s2 "
          f"on a {np.nanmax(np.abs(data['observer.d.psi'])):.2f} rad/s2 peak (0.40 with K1 2, K2 4.4)")
    assert worst < 0.25


def test_jacobi_with_delay_1_estimates_as_well_as_gauss_seidel_with_delay_0(fmus, tmp_path):
    """A constant, known disturbance: a plant equal to the nominal model, 5 N of extra buoyancy."""
    from cosim.scenario import load_scenario

    results = {}
    for algorithm, delay in (("gauss-seidel", 0), ("jacobi", 1), ("jacobi", 0)):
        sc = load_scenario("s1_nominal")
        sc.stop_time = 20.0
        sc.parameters["plant"] = {**NOMINAL_PLANT, "floater.B": 5.0}
        sc.parameters["controller"] = {"delay": delay}
        out = tmp_path / f"{algorithm}_{delay}"
        run(sc, laws=["RPD"], out=out, fmu_dir=fmus["AuvPlant"].parent, algorithm=algorithm, progress=False)
        data = read_csv(out / "s1_nominal" / "RPD.csv")
        settled = data["observer.error.z"][100:-1]  # from 5 s on
        assert np.allclose(data["observer.d.z"][100:-1], -5.0 / 28.0, atol=2e-3)
        results[(algorithm, delay)] = float(np.sqrt(np.mean(settled**2)))
    print({f"{a}, delay {d}": f"{v:.2e} m/s2" for (a, d), v in results.items()})
    right = results[("gauss-seidel", 0)], results[("jacobi", 1)]
    assert max(right) < 2e-3 and math.isclose(*right, rel_tol=0.5, abs_tol=2e-4)
    assert results[("jacobi", 0)] > 3 * max(right)  # told the wrong delay, the observer is off


def test_levant_shortfall_words_in_full_and_k2_at_exactly_twice_l_falls_short():
    assert levant_shortfall("z", 10.0, 2.0, 1.0) == (
        "K2.z = 2 is below what the declared L.z = 1 needs: K2/2 must exceed L, so K2 > 2 (it is at the bound, not "
        "above it); convergence is not guaranteed")
    assert "so K2 > 2 (0.5 % more)" in levant_shortfall("z", 10.0, 1.99, 1.0)  # small, and not read as 0 %
    assert levant_shortfall("psi", 10.0, 4.4, 4.0) == (
        "K2.psi = 4.4 is below what the declared L.psi = 4 needs: K2/2 must exceed L, so K2 > 8 (82 % more); "
        "convergence is not guaranteed")
    assert levant_shortfall("z", 1.5, 2.2, 1.0).endswith("= 9.165 (511 % more); convergence is not guaranteed")


def test_sign_is_zero_at_zero():
    from controller.observer import sign

    assert [sign(x) for x in (-0.5, -1e-300, 0.0, -0.0, 1e-300, 0.5)] == [-1.0, -1.0, 0.0, 0.0, 1.0, 1.0]
