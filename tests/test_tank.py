"""The tank distribution: its file, its pairing, its statistics, and one small run end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from statistics import NormalDist

import numpy as np
import pytest

from cosim.metrics import compute_metric, trapezoid
from cosim.studies.campaign import CampaignError, load_campaign, overrides
from cosim.studies.tank import CLAIMS, TANK_FILE, load_tank, probability_interval

SMALL = """
name = "small"
samples = 3
seed = 1
stop_time = 5.0
[scenarios]
s1_nominal = ["PD", "RPD"]
s2_parametric = ["RPD"]
[fixed.plant]
sensors = 1
[parameters."plant.trim.B"]
distribution = "uniform"
low = -2.0
high = 2.0
source = "a newton or two, either sign"
[parameters."plant.latency.measurement"]
distribution = "choice"
values = [0, 1]
source = "a sample of serial delay, or not"
[inference]
parameter = "plant.trim.B"
above = 0.0
reason = "a test of the subset"
"""


def test_the_bootstrap_interval_covers_a_known_probability_at_its_stated_rate():
    """Paired draws (a, b = a + 0.3 + N(0, 0.6)): the claim a < b holds with p = Phi(0.5) = 0.69; over 400
    synthetic tanks of 64 draws the 95 % interval holds it about 95 % of the time (binomial sd 1.1 %)."""
    rng = np.random.default_rng(7)
    p_true = NormalDist().cdf(0.3 / 0.6)
    covered, widths = 0, []
    for i in range(400):
        a = rng.lognormal(size=64)
        b = a + 0.3 + rng.normal(0.0, 0.6, size=64)
        p, (low, high) = probability_interval(a < b, seed=i)
        assert low <= p <= high
        covered += low <= p_true <= high
        widths.append(high - low)
    print(f"p = {p_true:.3f}: covered {covered} of 400 ({covered / 4:.1f} %), mean width {np.mean(widths):.3f}")
    assert 0.91 <= covered / 400 <= 0.98


def test_a_claim_that_every_draw_agrees_on_has_a_point_interval():
    assert probability_interval(np.ones(10, bool)) == (1.0, [1.0, 1.0])
    assert probability_interval(np.zeros(5, bool)) == (0.0, [0.0, 0.0])


def test_the_paper_pool_gives_every_range_a_source_and_every_scenario_the_same_draws():
    tank = load_tank()
    assert {p.target for p in tank.parameters} >= {"plant.trim.B", "plant.latency.measurement",
                                                   "plant.latency.command", "plant.thruster.deadband",
                                                   "plant.thruster.tau", "plant.tether.w", "plant.seed"}
    assert all(len(p.source) > 20 for p in tank.parameters if p.target != "plant.seed")
    campaigns = tank.campaigns()
    assert list(campaigns) == ["s1_nominal", "s2_parametric", "s3_payload", "s4_pushes"]
    draws = [c.draws() for c in campaigns.values()]
    assert all(d == draws[0] for d in draws) and len(draws[0]) == 64  # a pool day is the same for every scenario
    trim = [d["plant.trim.B"] for d in draws[0]]
    assert min(trim) < 0.0 < max(trim)  # the sign is not known a priori: both are drawn
    for c in campaigns.values():
        assert c.algorithm == "gauss-seidel"
        assert c.scenario.parameters["plant"]["sensors"] == 1 and c.scenario.parameters["plant"]["thrusters"] == 1
    assert campaigns["s2_parametric"].scenario.parameters["plant"]["floater.B"] == 9.0  # the scenario's own stays
    assert [c.scenario for c in CLAIMS if c.scenario not in campaigns] == []


def test_a_condition_of_each_experiment_is_drawn_apart_per_scenario_and_set_in_its_own_runs_only(tmp_path):
    """each_scenario = true: one column per scenario, drawn independently (so a scenario's value says nothing of
    another's), every campaign carrying all of them (the draws stay paired) and each run setting its own."""
    path = tmp_path / "tank.toml"
    path.write_text(SMALL.replace("[inference]", """[parameters."plant.tether.pull"]
distribution = "uniform"
low = 0.0
high = 0.5
each_scenario = true
source = "the tether as it was laid for that run"
[inference]"""))
    tank = load_tank(path, samples=8)
    assert [p.target for p in tank.parameters][-2:] == ["plant.tether.pull@s1_nominal",
                                                         "plant.tether.pull@s2_parametric"]
    draws = tank.campaigns()["s2_parametric"].draws()
    s1, s2 = ([d[f"plant.tether.pull@{sc}"] for d in draws] for sc in ("s1_nominal", "s2_parametric"))
    assert s1 != s2 and all(0.0 <= v <= 0.5 for v in s1 + s2)
    assert tank.campaigns()["s1_nominal"].draws() == draws
    plant = overrides(draws[3], "s2_parametric")["plant"]
    assert plant["tether.pull"] == s2[3] and "tether.pull@s1_nominal" not in plant and plant["trim.B"] == \
        draws[3]["plant.trim.B"]
    assert overrides(draws[3], "s1_nominal")["plant"]["tether.pull"] == s1[3]
    assert "tether.pull" not in overrides({"plant.tether.pull@s1_nominal": 0.3}, "s3_payload").get("plant", {})


def test_each_scenario_belongs_to_tank_files_alone(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('name = "c"\nscenario = "s1_nominal"\nlaws = ["PD"]\nsamples = 2\n[parameters."plant.trim.B"]\n'
                    'distribution = "uniform"\nlow = 0.0\nhigh = 1.0\neach_scenario = true\n')
    with pytest.raises(CampaignError, match="each_scenario = True must be true or false, and true only in a tank"):
        load_campaign(path)


def test_a_condition_of_one_experiment_acts_in_its_runs_alone_and_a_loguniform_keeps_its_sign(tmp_path):
    """``<component>.<name>@<scenario>``: drawn once, set in that scenario's runs and no other's; a log-uniform
    range below zero is the negative of one above it."""
    path = tmp_path / "tank.toml"
    push = """[parameters."disturbance.pulse3.amplitude@s2_parametric"]
distribution = "loguniform"
low = -20.0
high = -2.0
source = "a push, down"
"""
    path.write_text(SMALL.replace("[inference]", push + "[inference]"))
    tank = load_tank(path, samples=16)
    draws = tank.campaigns()["s1_nominal"].draws()
    values = [d["disturbance.pulse3.amplitude@s2_parametric"] for d in draws]
    assert all(-20.0 <= v <= -2.0 for v in values) and sum(v > -20.0 * 0.1 ** 0.5 for v in values) == 8
    assert overrides(draws[0], "s2_parametric")["disturbance"] == {"pulse3.amplitude": values[0]}
    assert "disturbance" not in overrides(draws[0], "s1_nominal")
    for bad, message in ((push.replace("@s2_parametric", "@s9"), "'@s9' must name a law .* or one of the tank's"),
                         (push.replace("low = -20.0", "low = -20.0\neach_scenario = true"), "without each_scenario"),
                         (push.replace("high = -2.0", "high = 2.0"), "a loguniform value keeps one sign")):
        path.write_text(SMALL.replace("[inference]", bad + "[inference]"))
        with pytest.raises(CampaignError, match=message):
            load_tank(path)


@pytest.mark.parametrize("edit, message", [
    (('source = "a newton or two, either sign"', 'source = " "'),
     "parameters.plant.trim.B: a tank's range needs its source"),
    (('s2_parametric = ["RPD"]', 's2_parametric = ["LQR"]'), "scenarios.s2_parametric: unknown law 'LQR'"),
    (('s2_parametric = ["RPD"]', 's9 = ["RPD"]'), "no scenario 's9'"),
    (('parameter = "plant.trim.B"', 'parameter = "plant.B"'), "inference = "),
    (("[fixed.plant]", "[fixed.pool]"), "fixed: unknown component ['pool']"),
    (("samples = 3", "samples = 0"), "samples = 0 must be a whole number >= 1"),
    (("stop_time = 5.0", "stop_time = 5.01"), "step_size = 0.05 does not divide stop_time = 5.01"),
])
def test_a_wrong_tank_file_is_refused_with_the_field_named(tmp_path, edit, message):
    path = tmp_path / "tank.toml"
    path.write_text(SMALL.replace(*edit))
    with pytest.raises(CampaignError) as err:
        load_tank(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_the_rmse_of_the_measured_pose_is_the_tanks_own_metric():
    t = np.arange(0.0, 1.0001, 0.05)
    data = np.zeros(t.size, dtype=[(n, "f8") for n in ("time", "plant.eta.z", "plant.y.z", "trajectory.eta_d.z")])
    data["time"], data["plant.eta.z"], data["plant.y.z"] = t, 0.01, 0.01 + 0.002 * np.cos(40 * t)
    assert compute_metric(data, "rmse.z") == pytest.approx(0.01, rel=1e-12)
    expected = np.sqrt(trapezoid((0.01 + 0.002 * np.cos(40 * t)) ** 2, t))
    assert compute_metric(data, "rmse_measured.z") == pytest.approx(expected, rel=1e-12)


def test_a_small_tank_end_to_end_through_the_cli_then_resumed(fmus, tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    cmd = [sys.executable, "-m", "cosim.cli", "paper", "--tank", str(path), "--serial", "--quiet",
           "--out", str(tmp_path / "paper"), "--fmus", str(next(iter(fmus.values())).parent)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "paper" / "tank"
    result = json.loads((out / "tank.json").read_text())
    assert result["samples"] == 3 and set(result) == {"s1_nominal", "s2_parametric", "claims", "samples"}
    for sc, laws in (("s1_nominal", ("PD", "RPD")), ("s2_parametric", ("RPD",))):
        assert set(result[sc]) == set(laws)
        for law in laws:
            for metric in ("rmse", "rmse_measured"):
                for dof in ("z", "psi"):
                    band = result[sc][law][metric][dof]
                    assert set(band) == {"p5", "p50", "p95"} and 0 < band["p5"] <= band["p50"] <= band["p95"]
    texts = [c["claim"] for c in result["claims"]]
    assert texts == [c.text for c in CLAIMS if c.scenario == "s1_nominal" and {c.lower, c.higher} <= {"PD", "RPD"}]
    for c in result["claims"]:
        assert 0 <= c["ci"][0] <= c["p"] <= c["ci"][1] <= 1
    report = (out / "tank.md").read_text()
    assert "of 6** cells" in report and "An inference from the tank's own data" in report and "Per run" in report
    assert (out / "figures" / "tank_cells.png").stat().st_size > 10_000
    again = subprocess.run([a for a in cmd if a != "--quiet"], capture_output=True, text=True)  # resumed
    assert again.returncode == 0 and json.loads((out / "tank.json").read_text()) == result
    assert "small_s1_nominal: 6 runs kept" in again.stderr and "0 to run" in again.stderr


def test_the_tank_options_go_with_tank_only(tmp_path):
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "paper", "--workers", "2", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--workers goes with --tank" in res.stderr


def test_the_default_tank_file_is_the_papers_pool():
    assert TANK_FILE.name == "leonard_pool.toml" and TANK_FILE.is_file()
