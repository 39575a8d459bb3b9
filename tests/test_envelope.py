"""The bound on the held-out cover: its arithmetic on made-up runs, and a small run end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim.paper import PAPER_RMSE
from cosim.studies.envelope import admissible, summarize
from cosim.studies.tank import DOF

CELLS = [("s1_nominal", "RPD"), ("s1_nominal", "RBS"), ("s2_parametric", "RPD"), ("s2_parametric", "RBS"),
         ("s3_payload", "RPD"), ("s4_pushes", "RPD")]


def _made_up(scale):
    """{(sc, law, dof): {(point, draw): value}}: each run the tank's value times scale(point, cell, draw)."""
    values = {}
    for sc, law in CELLS:
        for j, d in enumerate(DOF):
            tank = PAPER_RMSE[sc][law][j]
            values[(sc, law, d)] = {(k, i): tank * scale(k, d, i) for k in range(3) for i in range(4)}
    return values


def test_one_point_is_bounded_by_the_best_depth_and_the_best_yaw_point_and_reach_by_every_run():
    # point 0: every run 3x the tank; point 1 straddles the tank in depth only, point 2 in yaw only
    def scale(k, d, i):
        straddles = (k == 1 and d == "z") or (k == 2 and d == "psi")
        return (0.5, 0.6, 0.8, 1.3)[i] if straddles else 3.0  # the tank above the median, inside the band

    s = summarize(_made_up(scale), {}, [{"K1.z": 1.0}] * 3, 4)
    assert s["cells_total"] == 12 and s["reachable"] == 12
    assert s["tuned_cover"] == 0
    every = s["every"]
    assert (every["best_point"], every["best_cover"], every["points"]) == (1, 6, 2)
    assert every["one_point_bound_by_dof"] == {"z": 6, "psi": 6} and every["one_point_bound"] == 12
    assert s["accepted"] == every  # every point accepted when none is said
    # only points 0 and 2 accepted: the bound is point 2's (point 0 is the tuning's), 0 in depth and 6 in yaw
    s = summarize(_made_up(scale), {}, [{"K1.z": 1.0}] * 3, 4, accepted=[True, False, True])
    assert s["accepted"]["one_point_bound_by_dof"] == {"z": 0, "psi": 6} and s["accepted"]["best_point"] == 2
    assert s["every"]["one_point_bound"] == 12 and s["points"][1]["accepted"] is False
    for c in s["cells"]:  # the accepted points' runs: point 1's straddle in depth is not among them
        assert (c["accepted_low"] / c["tank"], c["accepted_high"] / c["tank"]) == pytest.approx(
            (3.0, 3.0) if c["dof"] == "z" else (0.5, 3.0))
        assert (c["low"] / c["tank"], c["high"] / c["tank"]) == pytest.approx((0.5, 3.0))
    assert summarize(_made_up(scale), {}, [{}] * 3, 4, accepted=[False] * 3)["accepted"] == {
        "best_point": None, "best_cover": 0, "best_winners": 0, "one_point_bound": 0,
        "one_point_bound_by_dof": {"z": 0, "psi": 0}, "points": 0}
    assert all(c["covering"] == ([1] if c["dof"] == "z" else [2]) for c in s["cells"])
    assert s["cells"][0]["tuned"]["p50"] == pytest.approx(3.0 * PAPER_RMSE["s1_nominal"]["RPD"][0])
    ratio = next(r for r in s["ratios"] if (r["scenario"], r["dof"]) == ("s2_parametric", "psi"))
    assert ratio["tank"] == pytest.approx(PAPER_RMSE["s2_parametric"]["RBS"][1] / PAPER_RMSE["s2_parametric"]["RPD"][1])
    assert ratio["low"] == pytest.approx(ratio["tank"]) == pytest.approx(ratio["high"])  # both laws scaled alike


def test_the_tunings_picks_are_no_point_and_stay_out_of_the_one_point_bound():
    # point 0 (a gain set per draw) straddles the tank everywhere; point 1 in depth only, point 2 nowhere
    def scale(k, d, i):
        return (0.5, 0.6, 0.8, 1.3)[i] if k == 0 or (k == 1 and d == "z") else 3.0

    s = summarize(_made_up(scale), {}, [[{"K1.z": 1.0}] * 4, {"K1.z": 2.0}, {"K1.z": 3.0}], 4)
    assert s["tuned_cover"] == 12 and s["points"][0]["gains"] == [{"K1.z": 1.0}] * 4
    for key in ("every", "accepted"):
        assert (s[key]["best_point"], s[key]["best_cover"], s[key]["one_point_bound"]) == (1, 6, 6), key


def test_a_cell_outside_every_run_is_out_of_reach():
    s = summarize(_made_up(lambda k, d, i: 2.0 + i + k), {}, [{}] * 3, 4)
    assert s["reachable"] == 0 and s["every"]["best_cover"] == 0 and s["every"]["one_point_bound"] == 0
    assert all(c["low"] == pytest.approx(2.0 * c["tank"]) and c["high"] == pytest.approx(7.0 * c["tank"])
               for c in s["cells"])


def test_a_band_needs_every_draw_and_winners_use_the_baselines_medians():
    values = _made_up(lambda k, d, i: 1.0 if i else 0.5)
    del values[("s1_nominal", "RPD", "z")][(0, 3)]  # point 0 lost a run of this cell: no band for it
    baselines = {(sc, law, d): PAPER_RMSE[sc][law][DOF.index(d)] for sc, laws in PAPER_RMSE.items()
                 for law in laws if law in ("PD", "PID", "BS") for d in DOF}
    s = summarize(values, baselines, [{}] * 3, 4)
    assert [c["covering"] for c in s["cells"] if c["scenario"] == "s1_nominal" and c["law"] == "RPD"
            and c["dof"] == "z"] == [[1, 2]]
    # the observer laws' medians equal the tank's: every comparison but the one whose runs are missing agrees
    assert s["comparisons"] == 10 and s["points"][1]["winners"] == 10 and s["points"][0]["winners"] == 9


def test_a_tuner_accepts_a_point_no_worse_than_todays_gains_in_every_objective_and_a_failed_run_is_worst():
    from cosim.studies.tune import Objective

    def runs(z, chatter, status="ok"):
        return [{"status": status, "rmse_measured.z": z + 0.001 * i, "chatter.z": chatter} for i in range(3)]

    objectives = [Objective("rmse_measured.z", "median"), Objective("chatter.z", "median")]
    rows = {("s1", "RPD", 0): runs(0.01, 1.0), ("s1", "RPD", 1): runs(0.02, 2.0),  # today's gains: point 1
            ("s1", "RPD", 2): runs(0.01, 3.0), ("s1", "RPD", 3): runs(0.02, 2.0),
            ("s1", "RPD", 4): runs(0.0, 0.0, "failed")}
    assert admissible(rows, "s1", "RPD", objectives, 6) == [True, True, False, True, False, False]


def test_points_spread_log_uniformly_over_the_box_and_repeat_with_the_seed():
    from cosim.studies.tune import box_points

    bounds = {"K1.z": (0.1, 20.0), "K2.z": (0.05, 40.0)}
    points = box_points(bounds, 64, 7)
    assert points == box_points(bounds, 64, 7) and points != box_points(bounds, 64, 8)
    for g, (lo, hi) in bounds.items():
        u = sorted(math.log(p[g] / lo) / math.log(hi / lo) for p in points)
        assert 0 <= u[0] < 1 / 32 and 1 - 1 / 32 < u[-1] < 1  # a Sobol set fills both ends
        assert sum(x < 0.5 for x in u) == 32


def test_the_bound_runs_after_the_inference_on_its_draws_and_the_tunings_picks(fmus, tmp_path):
    from cosim.studies.envelope import run_envelope
    from tests.test_inference import _small

    inference = _small()
    inference.envelope = (1, 2)
    path = run_envelope(inference, tmp_path, fmu_dir=next(iter(fmus.values())).parent, serial=True, progress=False)
    s = json.loads(path.read_text())
    tank = json.loads((tmp_path / "tank.json").read_text())
    assert s["points"][0]["gains"] == tank["observer_gains"]["per_draw"][:2]
    assert s["points"][1]["gains"] == tank["observer_gains"]["today"] and s["points"][1]["accepted"]
    assert s["points"][2]["gains"] not in s["points"][0]["gains"] and len(s["points"]) == 3
    assert s["cells_total"] == 12 and all(c["low"] <= c["tuned"]["p50"] <= c["high"] for c in s["cells"])
    # the tuning's picks on the first posterior draws: the prediction's own runs of them
    with_prediction = {(r["sample"], r["law"]): r for r in _rows(tmp_path / "posterior" / "s2_parametric")}
    for r in _rows(tmp_path / "envelope" / "s2_parametric"):
        if r["sample"] < 2:
            assert r["rmse_measured.z"] == with_prediction[(r["sample"], r["law"])]["rmse_measured.z"]
    tuned = next(c for c in s["cells"] if (c["scenario"], c["law"], c["dof"]) == ("s2_parametric", "RBS", "z"))
    assert tuned["tuned"]["p50"] == pytest.approx(
        np.median([with_prediction[(i, "RBS")]["rmse_measured.z"] for i in (0, 1)]))
    assert (tmp_path / "envelope" / "envelope.png").stat().st_size > 10_000
    assert "within reach of some run" in (tmp_path / "envelope" / "envelope.md").read_text()


def _rows(folder):
    from cosim.studies.store import Store

    with Store(folder) as store:
        return store.rows()
