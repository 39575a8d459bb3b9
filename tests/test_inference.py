"""The tank inference: its ABC step from first principles, its file, and a small run end to end in which the
observer laws' tank values are replaced and nothing before the comparison moves."""

from __future__ import annotations

import copy
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.paper import PAPER_RMSE
from cosim.studies.campaign import CampaignError
from cosim.studies.inference import (
    INFERENCE_FILE,
    abc_weights,
    baseline_cells,
    effective_sample_size,
    load_inference,
    observed,
    refine_points,
    resample,
    run_inference,
    schedule,
    tune_per_draw,
    weighted_percentiles,
)
from cosim.studies.store import Store


def test_abc_on_a_normal_model_gives_its_known_posterior_mean_and_variance():
    """theta ~ N(mu0, tau^2), y | theta ~ N(theta, sigma^2); a Gaussian kernel of width h on y makes the ABC
    posterior exactly the one of y0 ~ N(theta, sigma^2 + h^2): normal, with mean and variance in closed form.
    Checked within 4 Monte-Carlo standard errors of the weighted sample (from its ESS)."""
    rng = np.random.default_rng(3)
    mu0, tau, sigma, h, y0, n = 1.0, 2.0, 1.0, 0.5, 3.0, 400_000
    theta = rng.normal(mu0, tau, n)
    y = theta + rng.normal(0.0, sigma, n)
    w = abc_weights(y[:, None], np.array([y0]), h)
    s2 = sigma ** 2 + h ** 2
    var = 1.0 / (1.0 / tau ** 2 + 1.0 / s2)
    mean = var * (mu0 / tau ** 2 + y0 / s2)
    ess = effective_sample_size(w)
    m = np.sum(w * theta) / np.sum(w)
    v = np.sum(w * (theta - m) ** 2) / np.sum(w)
    print(f"ESS {ess:.0f}: mean {m:.4f} (exact {mean:.4f}), variance {v:.4f} (exact {var:.4f})")
    assert abs(m - mean) < 4 * math.sqrt(var / ess)
    assert abs(v - var) < 4 * var * math.sqrt(2 / ess)
    # the same through the surrogate's form: a per-summary spread adds to the tolerance in quadrature
    w2 = abc_weights(y[:, None], np.array([y0]), math.sqrt(h ** 2 - 0.3 ** 2), spread=np.array([0.3]))
    assert np.allclose(w2, w, rtol=1e-12)


def test_an_infinite_tolerance_gives_the_prior():
    rng = np.random.default_rng(5)
    theta = rng.uniform(-1.0, 4.0, 5000)
    y = np.column_stack([theta + rng.normal(size=5000), rng.normal(size=5000)])
    w = abc_weights(y, np.array([10.0, -3.0]), math.inf)
    assert np.all(w == 1.0)
    assert weighted_percentiles(theta, w) == weighted_percentiles(theta, np.ones_like(theta))
    assert effective_sample_size(w) == pytest.approx(5000, rel=1e-12)


def test_equal_weights_have_an_effective_sample_size_equal_to_their_number():
    for n, value in ((1, 1.0), (37, 0.3), (1000, 7e-9)):
        assert effective_sample_size(np.full(n, value)) == pytest.approx(n, rel=1e-12)
    assert effective_sample_size(np.array([1.0, 0.0, 0.0, 0.0])) == 1.0


def test_the_schedule_stops_at_the_smallest_tolerance_whose_ess_reaches_the_target():
    rng = np.random.default_rng(1)
    y = rng.normal(size=(4000, 2))
    tolerances = [2.0, 1.0, 0.5, 0.25, 0.1]
    ess = {t: effective_sample_size(abc_weights(y, np.zeros(2), t)) for t in tolerances}
    assert all(ess[a] > ess[b] for a, b in zip(tolerances, tolerances[1:]))
    target = (ess[0.5] + ess[0.25]) / 2
    tolerance, w, e = schedule(y, np.zeros(2), 0.0, tolerances, target)
    assert tolerance == 0.5 and e == pytest.approx(ess[0.5])
    assert schedule(y, np.zeros(2), 0.0, tolerances, 1e9)[0] == 2.0  # none reaches it: the widest


def test_resampling_follows_the_weights():
    w = np.array([0.0, 1.0, 3.0, 0.0])
    picks = resample(w, 4000, seed=2)
    assert set(picks) == {1, 2} and np.mean(picks == 2) == pytest.approx(0.75, abs=1e-3)


def test_the_evidence_is_the_baselines_only():
    inference = load_inference()
    cells = baseline_cells(inference.prior_tank().scenarios)
    assert len(cells) == 16 and {law for _, law, _ in cells} == {"PD", "PID", "BS"}
    assert observed(cells)[0] == pytest.approx(math.log(0.0151))
    with pytest.raises(ValueError, match="held out"):
        observed([("s1_nominal", "RPD", "z")])
    assert inference.held_out() == [["s1_nominal", "RPD"], ["s1_nominal", "RBS"], ["s2_parametric", "RPD"],
                                    ["s2_parametric", "RBS"], ["s3_payload", "RPD"], ["s4_pushes", "RPD"]]
    assert all(p.source.strip() for p in inference.prior)


def test_the_surrogate_sees_neither_the_noise_realisation_nor_what_acts_only_where_no_baseline_runs():
    from cosim.studies.inference import NOISE, features

    inference = load_inference()
    prior = inference.prior
    seen = [p.target for p in prior if p.target != NOISE and not p.target.endswith("@s4_pushes")]
    assert any(p.target.startswith("disturbance.pulse") for p in prior) and "plant.tether.pull@s3_payload" in seen
    u = np.random.default_rng(1).random((5, len(prior)))
    x = features(prior, u, inference.prior_tank().scenarios)
    assert x.shape == (5, len(seen))
    assert np.array_equal(x[:, seen.index("controller.Kp.z")], u[:, [p.target for p in prior].index("controller.Kp.z")])
    # a law's own gain: PID's has baseline runs to learn it from, an observer law's has none
    pid, rpd = (replace(prior[0], target=f"controller.Kp.psi@{law}") for law in ("PID", "RPD"))
    both = features([*prior, pid, rpd], np.hstack([u, u[:, :2]]), inference.prior_tank().scenarios)
    assert both.shape == (5, len(seen) + 1) and np.array_equal(both[:, -1], u[:, 0])


def test_a_bad_inference_file_is_refused_naming_the_value(tmp_path):
    text = INFERENCE_FILE.read_text().replace('tank = "leonard_pool.toml"',
                                              f'tank = "{INFERENCE_FILE.parent / "leonard_pool.toml"}"')
    for old, new, message in (("low = 10.0", "low = -1.0", "loguniform value keeps one sign"),
                              ("check = 0.2 ", "check = 1.5 ", "check = 1.5"),
                              ('law = "RPD"', 'law = "PD"', "law = 'PD'"),
                              ("trials = 16 ", "held_out = 2\ntrials = 16 ", r"tuning: unknown \['held_out'\]"),
                              ("trials = 16 ", "trials = 0 ", "tuning.trials = 0 must be a whole number"),
                              ("refine = [0.25, 0.125]", "refine = [0.25, 1.5]", r"refine = \[0.25, 1.5\] must be"),
                              ("refine = [0.25, 0.125]", 'refine = "0.25"', "tuning.refine = '0.25' must be")):
        path = tmp_path / "bad.toml"
        path.write_text(text.replace(old, new, 1))
        with pytest.raises(CampaignError, match=message):
            load_inference(path)


def _small(stop_time=2.0):
    inference = load_inference(samples=5)
    inference.tank.stop_time = stop_time
    inference.surrogate_draws, inference.ess_min = 256, 2.0
    inference.posterior_draws, inference.prior_view = 2, 2
    inference.tuning.trials, inference.tuning.refine = 2, (0.25, 0.125)
    return inference


def test_the_observer_laws_tank_values_steer_nothing_before_the_comparison(fmus, tmp_path, monkeypatch):
    """A small run end to end; then the same with RPD's and RBS's tank values replaced by other numbers (the
    prior runs reused, everything after them recomputed): posterior, ESS, tuned gains and predictions equal;
    only the comparison with the tank moves."""
    fmu_dir = next(iter(fmus.values())).parent
    first = json.loads(run_inference(_small(), tmp_path / "a", fmu_dir=fmu_dir, serial=True,
                                     progress=False).read_text())
    shutil.copytree(tmp_path / "a" / "prior", tmp_path / "b" / "prior")
    changed = copy.deepcopy(PAPER_RMSE)
    for laws in changed.values():
        for law in ("RPD", "RBS"):
            if law in laws:
                laws[law] = (0.5, 9.0)
    for sc in PAPER_RMSE:
        monkeypatch.setitem(PAPER_RMSE, sc, changed[sc])
    second = json.loads(run_inference(_small(), tmp_path / "b", fmu_dir=fmu_dir, serial=True,
                                      progress=False).read_text())
    for key in ("posterior", "ess", "held_out", "claims_posterior", "gains_posterior", "conditions_posterior",
                "claims"):
        assert second[key] == first[key], key
    assert second["observer_gains"]["gains"] == first["observer_gains"]["gains"]
    assert second["abc"]["best_fit"] == first["abc"]["best_fit"]
    assert set(first["gains_posterior"]) == {"Kp.z", "Kd.z", "Kp.psi", "Kd.psi", "Ki.z", "Ki.psi", "Lambda.z",
                                             "Upsilon.z", "Lambda.psi", "Upsilon.psi"}
    # each draw ran with the gains tuned on it: the posterior's and the prior view's own
    og = first["observer_gains"]
    assert len(og["per_draw"]) == 2 and len(og["prior_view_per_draw"]) == 2
    for folder, picks in (("posterior", og["per_draw"]), ("prior_view", og["prior_view_per_draw"])):
        with Store(tmp_path / "a" / folder / "s2_parametric") as store:
            rows = [r for r in store.rows() if r["law"] in ("RPD", "RBS")]
        assert len(rows) == 4
        for r in rows:
            assert {g: r[f"controller.{g}"] for g in picks[r["sample"]]} == picks[r["sample"]], folder
    tuning = json.loads((tmp_path / "a" / "tuning" / "tuning.json").read_text())
    assert [p["gains"] for p in tuning["picks"]] == og["per_draw"] + og["prior_view_per_draw"]
    assert tuning["points"][0] == og["today"] and len(tuning["points"]) == 3  # today's and 2 candidates
    # then two rounds of 8 moves (4 gains up and down), each around every draw's pick of the rounds before it
    assert (og["candidates"], og["spread"], og["refine"]) == (19, 2, [0.25, 0.125])
    assert "today's gains and 2 spread candidates, then 2 rounds" in (tmp_path / "a" / "tank.md").read_text()
    stores = [tmp_path / "a" / "tuning" / name for name in ("s1_nominal", "s1_nominal_refine1", "s1_nominal_refine2")]
    rounds = list(zip(stores, [tuning["points"], *tuning["refined"]]))
    for r, step in ((1, 0.25), (2, 0.125)):
        before = tune_per_draw(_small(), rounds[:r], 4)["picks"]
        assert tuning["refined"][r - 1] == refine_points(_small(), before, step)
        with Store(stores[r]) as store:
            assert len(store.rows(32)) == 32
    assert tune_per_draw(_small(), rounds, 4)["picks"] == tuning["picks"]
    band = first["posterior"]["s4_pushes"]["RPD"]["z"]
    assert 0 < band["p5"] <= band["p50"] <= band["p95"]
    assert "(held out)" in (tmp_path / "a" / "tank.md").read_text()
    assert "0.5000" in (tmp_path / "b" / "tank.md").read_text()  # the replaced values reach the comparison


def test_the_default_tank_run_is_the_inference_and_fixed_gains_go_with_tank_only(tmp_path):
    import subprocess
    import sys

    from cosim.studies.inference import tank_of
    from cosim.studies.tank import TANK_FILE

    assert tank_of(INFERENCE_FILE) == TANK_FILE and tank_of(TANK_FILE) is None
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "paper", "--fixed-gains", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--fixed-gains goes with --tank" in res.stderr


def test_the_surrogate_fitted_cell_by_cell_on_the_workers_is_the_one_fitted_here(fmus):
    """The surrogate's cells fitted on the pool's workers (one BLAS thread each) and in this process: the same
    numbers, so where the fit runs changes nothing in the posterior."""
    from cosim.studies.campaign import Pool
    from cosim.studies.inference import fit_surrogate

    rng = np.random.default_rng(3)
    x = rng.random((40, 5))
    y = np.column_stack([np.sin(3 * x[:, 0]) + x[:, 1] ** 2, np.log1p(x[:, 2]) - x[:, 3]]) + \
        0.05 * rng.normal(size=(40, 2))
    here = fit_surrogate(x, y, 0.2, 7)
    with Pool(next(iter(fmus.values())).parent, workers=2) as pool:
        there = fit_surrogate(x, y, 0.2, 7, pool)
    fresh = rng.random((200, 5))
    assert np.array_equal(there.predict(fresh), here.predict(fresh))
    assert np.array_equal(there.error, here.error) and np.array_equal(there.r2, here.r2, equal_nan=True)
    assert (here.trained, here.checked) == (32, 8) and here.r2.min() > 0.5  # it learnt the cells


def _runs(folder: Path, metrics: list, runs: dict) -> Path:
    """A store of one round: ``runs`` maps a draw to its points' objective values (None: the run failed)."""
    with Store(folder, {"made": "up"}) as store:
        for i, values in runs.items():
            for k, v in enumerate(values):
                row = {"sample": k * len(runs) + i, "law": "RPD", "status": "ok" if v else "failed"}
                store.add(row | dict(zip(metrics, v or ())))
    return folder


def test_each_draw_is_tuned_on_its_own_runs_by_the_rule_of_auv_cosim_tune(tmp_path):
    """Three draws, today's gains and two candidates. Draw 0: candidate 1 is better everywhere, 2 worse in yaw;
    draw 1: neither is no worse than today's, so the smaller relative sum (2); draw 2: candidate 1 failed, 2
    equals today's (no worse counts). Then a round of one point per draw: draw 0's beats its pick, draw 1's is
    worse than its pick, draw 2's is no worse than today's and has the smaller sum."""
    from cosim.studies.inference import observer_summary

    inference = load_inference()
    metrics = [o.metric for o in inference.tuning.objectives]
    assert metrics == ["rmse_measured.z", "rmse_measured.psi", "chatter.z", "chatter.psi"]
    first = _runs(tmp_path / "first", metrics, {0: [(1, 1, 1, 1), (0.5, 0.5, 0.5, 0.5), (0.1, 2, 0.1, 0.1)],
                                                1: [(1, 1, 1, 1), (2, 2, 2, 2), (1.5, 0.5, 1, 1)],
                                                2: [(1, 1, 1, 1), None, (1, 1, 1, 1)]})
    points = [{"K1.z": 1.0}, {"K1.z": 2.0}, {"K1.z": 3.0}]
    tuning = tune_per_draw(inference, [(first, points)], 3)
    assert [p["candidate"] for p in tuning["picks"]] == [1, 2, 2]
    assert [p["accepted"] for p in tuning["picks"]] == [True, False, True]
    assert [p["front"] for p in tuning["picks"]] == [2, 1, 1]
    assert tuning["today"] == {"K1.z": 1.0} and tuning["picks"][0]["gains"] == {"K1.z": 2.0}
    inference.tuning.gains = {"K1.z": (0.1, 20.0)}
    summary = observer_summary(inference, tuning, 2)  # two posterior draws, the third a prior view's
    assert summary["per_draw"] == [{"K1.z": 2.0}, {"K1.z": 3.0}] and summary["prior_view_per_draw"] == [{"K1.z": 3.0}]
    assert summary["accepted"] == 0.5 and summary["gains"]["K1.z"]["p50"] == 2.5 and summary["draws"] == 2

    second = _runs(tmp_path / "second", metrics, {0: [(0.4, 0.4, 0.4, 0.4)], 1: [(3, 3, 3, 3)],
                                                  2: [(0.9, 1, 1, 1)]})
    moved = [[{"K1.z": 2.5}, {"K1.z": 9.0}, {"K1.z": 3.5}]]  # one point, its gains per draw
    tuning = tune_per_draw(inference, [(first, points), (second, moved)], 3)
    assert [p["candidate"] for p in tuning["picks"]] == [3, 2, 3]
    assert [p["gains"] for p in tuning["picks"]] == [{"K1.z": 2.5}, {"K1.z": 3.0}, {"K1.z": 3.5}]
    assert [p["accepted"] for p in tuning["picks"]] == [True, False, True]
    assert tuning["points"] == points and tuning["refined"] == [moved]
    assert observer_summary(inference, tuning, 2)["candidates"] == 4


def test_a_round_moves_each_gain_of_each_draws_pick_up_and_down_within_the_box():
    from cosim.studies.tune import compass

    bounds = {"K1.z": (0.1, 10.0), "K2.z": (1.0, 16.0)}
    moves = compass({"K1.z": 1.0, "K2.z": 15.0}, bounds, 0.25)
    # a quarter of K1.z's two decades is a factor sqrt(10); K2.z's factor 2 up is clipped at its bound
    up, down = pytest.approx(10 ** 0.5), pytest.approx(10 ** -0.5)
    assert moves == [{"K1.z": up, "K2.z": 15.0}, {"K1.z": down, "K2.z": 15.0}, {"K1.z": 1.0, "K2.z": 16.0},
                     {"K1.z": 1.0, "K2.z": 7.5}]
    inference = load_inference()
    inference.tuning.gains = bounds
    picks = [{"gains": {"K1.z": 1.0, "K2.z": 15.0}}, {"gains": {"K1.z": 0.1, "K2.z": 4.0}}]
    points = refine_points(inference, picks, 0.25)
    assert len(points) == 4 and points[0][0] == moves[0] and points[1][1] == {"K1.z": 0.1, "K2.z": 4.0}  # clipped
    assert points[3] == [moves[3], {"K1.z": 0.1, "K2.z": 2.0}]


def test_the_cover_counts_resampled_over_the_draws_are_firm_where_the_bands_are():
    """Cell 0's draws all equal its tank value: inside in every resample. Cell 1's tank value is above every draw:
    never inside. Cell 2's (in sample) is the median of 64 draws spread evenly: inside unless a resample puts 5 %
    of its draws beyond it on one side, which 64 draws of a fair coin almost never do. Cell 3's tank value is
    its draws' 6th lowest of 64: inside about half the time. Cell 4's (held out) is the 58th lowest."""
    from cosim.studies.inference import cover_counts

    x = np.array([np.full(64, 2.0), np.arange(64.0), np.arange(64.0), np.arange(64.0), np.arange(64.0)])
    tank = np.array([2.0, 100.0, 31.5, 5.0, 57.0])
    held = np.array([True, True, False, False, True])
    counts = cover_counts(x, tank, held, resamples=400, seed=1)
    # cell 4's 57 is inside a resample's 5-95 % band 88 % of the time (a 10-90 % band: 44 %)
    assert counts["held_out"] == {"p5": 1.0, "p50": 2.0, "p95": 2.0}
    assert counts["in_sample"]["p5"] == 1.0 and counts["in_sample"]["p95"] == 2.0
    assert cover_counts(x, tank, held, resamples=400, seed=1) == counts  # seeded
    x[0, 0] = np.nan  # a draw whose run gave no value is left out of that cell's band, not counted as one
    assert cover_counts(x, tank, held, resamples=400, seed=1)["held_out"]["p50"] == 2.0


def test_each_prediction_draw_runs_with_the_gains_tuned_on_it():
    inference = load_inference()
    draws = inference.prior_tank().campaigns()["s1_nominal"].draws(4)
    picks = [{"K1.z": 1.0 + k, "K2.psi": 10.0 - k} for k in range(4)]
    views = inference.predictions(draws[:2], draws[2:], picks)
    for folder, own, days in (("posterior", picks[:2], draws[:2]), ("prior_view", picks[2:], draws[2:])):
        assert set(views[folder]) == set(inference.tank.scenarios)
        for campaign in views[folder].values():
            ran = campaign.draws()
            assert [{g: d[f"controller.{g}"] for g in own[0]} for d in ran] == own, folder
            assert [{k: d[k] for k in days[0]} for d in ran] == days  # the draw's own conditions beside them
