"""The studies' numbers against values worked out by hand, from rows the tests write into a store (or hand
to the summariser) themselves: no simulation runs here, so every expected figure below is arithmetic on
the inputs in this file.

Each test names, in its docstring, the wrong version of the code it is there to catch.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from cosim.studies import faults as faults_module
from cosim.studies import report as report_module
from cosim.studies.campaign import Uncertain
from cosim.studies.faults import FaultCampaign, analyse, bootstrap_rate, success
from cosim.studies.report import bootstrap_ci, summarize
from cosim.studies.store import Store
from cosim.studies.tank import (
    CLAIMS,
    RESAMPLES,
    Inference,
    Tank,
    _cell_lines,
    _counts,
    drivers,
    probability_interval,
    summarize_tank,
    winner_lines,
    write_tank_report,
)
from cosim.studies.tune import Objective, Tuning, aggregate, choose, dominates, front

NAN = math.nan

# -- the tank -----------------------------------------------------------------------------------------
# Five draws (samples 0-4) of two drawn parameters; the inference keeps plant.trim.B > 0: draws 1 and 2
# (draw 4's 0.0 is not above 0).
TRIM = [-1.5, 0.5, 1.0, -0.5, 0.0]
LATENCY = [0, 1, 0, 1, 0]
# (scenario, law) -> metric -> the five draws' values. The measured pose (rmse_measured) and the true pose
# (rmse) are chosen to disagree: every claim and winner comes out otherwise on the true pose.
CELLS = {
    ("s1_nominal", "PD"): {"rmse_measured.z": [0.004, 0.016, 0.001, 0.008, 0.002],
                           "rmse_measured.psi": [0.4, 0.1, 1.6, 0.2, 0.8],
                           "rmse.z": [0.05] * 5, "rmse.psi": [3.0] * 5, "int.z": [100.0] * 5},
    ("s1_nominal", "PID"): {"rmse_measured.z": [0.0083] * 5, "rmse_measured.psi": [0.45] * 5,
                            "rmse.z": [0.001] * 5, "rmse.psi": [1.0] * 5},
    # RPD against PD in depth: better in draws 0, 2 and 4, worse in 1, equal in 3
    ("s1_nominal", "RPD"): {"rmse_measured.z": [0.003, 0.017, 0.0005, 0.008, 0.001],
                            "rmse_measured.psi": [0.5, 0.05, 1.7, 0.3, 0.9],
                            "rmse.z": [0.01] * 5, "rmse.psi": [2.0] * 5, "int.z": [110.0, 90.0, 120.0, 130.0, 100.0]},
    # BS's yaw in draw 3 is NaN (a metric a run could not give); RBS's draw 4 failed (its row below)
    ("s1_nominal", "BS"): {"rmse_measured.z": [0.02] * 5, "rmse_measured.psi": [0.5, 0.5, 0.5, NAN, 0.5],
                           "rmse.z": [0.001] * 5, "rmse.psi": [1.0] * 5, "int.z": [100.0] * 5},
    ("s1_nominal", "RBS"): {"rmse_measured.z": [0.01, 0.03, 0.01, 0.02], "rmse_measured.psi": [0.4, 0.6, 0.4, 0.4],
                            "rmse.z": [0.05] * 4, "rmse.psi": [2.0] * 4, "int.z": [110.0, 90.5, 112.0, 95.0]},
    ("s2_parametric", "PD"): {"rmse_measured.z": [0.06] * 5, "rmse_measured.psi": [2.0] * 5,
                              "rmse.z": [0.01] * 5, "rmse.psi": [3.0] * 5},
    ("s2_parametric", "RPD"): {"rmse_measured.z": [0.01] * 5, "rmse_measured.psi": [3.0] * 5,
                               "rmse.z": [0.06] * 5, "rmse.psi": [2.0] * 5},
}


def tank_store(tmp_path, timing: bool = False) -> tuple[Tank, object]:
    """Write CELLS into one store per scenario as a tank run would, with a failed run, a run of a sixth draw
    beyond the five the stores say were asked for, and the same draws in both scenarios."""
    params = [Uncertain("plant.trim.B", "uniform", low=-2.0, high=2.0, source="by hand"),
              Uncertain("plant.latency.measurement", "choice", values=(0, 1), source="by hand")]
    scenarios: dict[str, list[str]] = {}
    for sc, law in CELLS:
        scenarios.setdefault(sc, []).append(law)
    tank = Tank("hand", scenarios, params, inference=Inference("plant.trim.B", 0.0, "a subset by hand"))
    for sc, laws in scenarios.items():
        with Store(tmp_path / sc, identity={"name": f"hand_{sc}"}) as store:
            store.set_meta("samples", 5)
            for law in laws:
                metrics = CELLS[(sc, law)]
                for s in range(6):
                    row = {"sample": s, "law": law, "status": "ok", "error": "", "plant.trim.B": TRIM[s % 5],
                           "plant.latency.measurement": LATENCY[s % 5]}
                    if s == 5:  # beyond the requested samples: never read
                        row.update({m: 9.9 for m in metrics})
                    elif s < len(metrics["rmse.z"]):
                        row.update({m: v[s] for m, v in metrics.items()})
                    else:
                        row.update(status="failed", error="diverged")
                    if timing:
                        row.update(wall_s=1.0 + s, load_s=0.5, loop_s=0.25 * s)
                    store.add(row)
    return tank, tmp_path


def claim(summary: dict, index: int) -> dict:
    """The summary's entry for CLAIMS[index]."""
    (entry,) = [c for c in summary["claims"] if c["claim"] == CLAIMS[index].text]
    return entry


def test_each_claims_share_is_the_draws_in_which_it_holds_the_right_way_round(tmp_path):
    """Per claim, the share of the paired draws in which it holds, counted by hand. Draw 3's tie and the
    claims that hold only one way fix the comparison's direction and strictness: a claim tested the wrong
    way round (b < a) gives 0.2 for the first, a <= b gives 0.8; the 'within 10 %' claim relative to the
    second law's value gives 0.5, with < for <= also 0.5; claims read from the true pose give 0 and 1."""
    summary = summarize_tank(*tank_store(tmp_path))
    by_hand = [
        (0, 3 / 5, 5),  # RPD < PD in depth: draws 0, 2, 4 (1 worse, 3 equal)
        (1, 4 / 5, 5),  # PD < RPD in yaw: all but draw 1
        (2, 3 / 5, 5),  # PD's INT below RPD's: draws 0, 2, 3 (4 equal)
        (3, 1.0, 5),  # s2: RPD < PD in depth in every draw
        (4, 0.0, 5),  # s2: RPD < PD in yaw in none
        (9, 2 / 4, 4),  # RBS < BS in depth over the 4 draws RBS finished: 0 and 2 (3 equal)
        (10, 2 / 3, 3),  # RBS < BS in yaw over draws 0-2 (BS's draw 3 is NaN): 0 and 2
        # |RBS - BS| <= 0.1 |BS| on INT: 10 <= 10 (at the bound), 9.5 <= 10, 12 > 10, 5 <= 10
        (11, 3 / 4, 4),
    ]
    assert [c["claim"] for c in summary["claims"]] == [CLAIMS[i].text for i, _, _ in by_hand]  # no data: no claim
    for i, p, n in by_hand:
        c = claim(summary, i)
        assert (c["p"], c["n"]) == (pytest.approx(p), n), CLAIMS[i].text
        assert 0.0 <= c["ci"][0] <= c["p"] <= c["ci"][1] <= 1.0
    assert claim(summary, 3)["ci"] == [1.0, 1.0] and claim(summary, 4)["ci"] == [0.0, 0.0]
    assert claim(summary, 0)["ci"][0] < claim(summary, 0)["ci"][1]  # draws that disagree: an interval


def test_the_claim_rule_itself_on_cases_that_hold_one_way_only():
    """``Claim.holds``: strictly below, or within the stated share of the first law's value."""
    below, within = CLAIMS[0], CLAIMS[11]
    assert below.holds(1.0, 2.0) and not below.holds(2.0, 1.0) and not below.holds(1.0, 1.0)
    assert within.within == 0.10
    assert within.holds(100.0, 110.0) and within.holds(100.0, 90.0) and within.holds(-100.0, -109.0)
    assert not within.holds(100.0, 110.5) and not within.holds(100.0, 89.5)
    assert within.holds(100.0, 90.5) and not within.holds(90.5, 100.0)  # relative to a, not b


def test_each_cells_band_is_numpys_linear_percentile_at_5_50_95(tmp_path):
    """np.percentile's default ('linear', numpy's method 7): the q-th percentile of n sorted values is at
    index q/100 (n - 1), interpolated. PD's depth values sorted are 1, 2, 4, 8, 16 mm: p5 at index 0.2 is
    1.2 mm, p50 4 mm, p95 at 3.8 is 14.4 mm (p2.5, p10, p90, p97.5 would be 1.1, 1.4, 12.8, 15.2 mm; the
    'lower', 'higher', 'nearest' and 'midpoint' methods give 1, 2, 1, 1.5 mm for p5). The true pose's
    band is its own: 50 mm throughout. The run beyond the requested samples (9.9) and the failed and NaN
    values are not in any band."""
    summary = summarize_tank(*tank_store(tmp_path))
    pd_ = summary["s1_nominal"]["PD"]
    assert pd_["rmse_measured"]["z"] == pytest.approx({"p5": 0.0012, "p50": 0.004, "p95": 0.0144})
    assert pd_["rmse_measured"]["psi"] == pytest.approx({"p5": 0.12, "p50": 0.4, "p95": 1.44})
    assert pd_["rmse"] == {"z": {"p5": 0.05, "p50": 0.05, "p95": 0.05}, "psi": {"p5": 3.0, "p50": 3.0, "p95": 3.0}}
    assert set(pd_) == {"rmse", "rmse_measured"}  # int is a claim's metric, not a band
    # RBS: 4 finished draws, 10, 30, 10, 20 mm -> 10, 10, 20, 30: p5 at 0.15 is 10, p50 at 1.5 is 15,
    # p95 at 2.85 is 28.5
    assert summary["s1_nominal"]["RBS"]["rmse_measured"]["z"] == pytest.approx({"p5": 0.01, "p50": 0.015,
                                                                                 "p95": 0.0285})
    # BS's yaw without its NaN: four values of 0.5
    assert summary["s1_nominal"]["BS"]["rmse_measured"]["psi"] == pytest.approx({"p5": 0.5, "p50": 0.5, "p95": 0.5})
    assert summary["samples"] == 5 and summary["_requested"] == 5


def test_cells_set_the_tank_against_the_measured_band_and_keep_the_true_pose_beside_it(tmp_path):
    """s1 PD: the tank's 0.0151 m is above our measured p95 (14.4 mm): outside; its 0.1418 deg is inside
    [0.12, 1.44]; ratios are our median over the tank's. s2 PD depth: a band of one value, 0.06 against
    0.0613: outside, ratio 0.06 / 0.0613. The true pose is shown, never judged."""
    summary = summarize_tank(*tank_store(tmp_path))
    cells = {(c["scenario"], c["law"], c["dof"]): c for c in summary["_cells"]}
    # every law of PAPER_RMSE that the stores hold, in the paper's order, both DOF
    assert list(cells) == [(sc, law, d) for sc, laws in (("s1_nominal", ("PD", "PID", "RPD", "BS", "RBS")),
                                                         ("s2_parametric", ("PD", "RPD")))
                           for law in laws for d in ("z", "psi")]
    z, psi = cells[("s1_nominal", "PD", "z")], cells[("s1_nominal", "PD", "psi")]
    assert z["tank"] == 0.0151 and z["inside"] is False and z["ratio"] == pytest.approx(0.004 / 0.0151)
    assert psi["tank"] == 0.1418 and psi["inside"] is True and psi["ratio"] == pytest.approx(0.4 / 0.1418)
    assert z["measured"] == pytest.approx({"p5": 0.0012, "p50": 0.004, "p95": 0.0144})
    assert z["true"] == pytest.approx({"p5": 0.05, "p50": 0.05, "p95": 0.05})
    s2 = cells[("s2_parametric", "PD", "z")]
    assert s2["inside"] is False and s2["ratio"] == pytest.approx(0.06 / 0.0613)
    assert cells[("s2_parametric", "RPD", "psi")]["inside"] is False  # 3.0 deg against 0.0479
    # a band whose edges are the tank's value is inside: PID's depth is 0.0083 m throughout, as the tank's
    assert cells[("s1_nominal", "PID", "z")]["inside"] is True and cells[("s1_nominal", "PID", "z")]["ratio"] == 1.0
    assert cells[("s1_nominal", "BS", "psi")]["inside"] is False  # 0.5 against 0.3422
    per_sample = {s: v for s, v in enumerate(CELLS[("s1_nominal", "PD")]["rmse_measured.z"])}
    draws = {s: {"plant.trim.B": TRIM[s], "plant.latency.measurement": LATENCY[s]} for s in range(5)}
    assert z["drivers"] == drivers(per_sample, draws)  # what moves the measured cell, not the true one


def test_the_winners_are_the_lowest_measured_medians(tmp_path):
    """Medians of the measured pose: s1 depth PD 4, PID 8.3, RPD 3 mm -> RPD (the paper's too); yaw PD 0.4,
    PID 0.45, RPD 0.5 deg -> PD; BS/RBS depth 20 against 15 mm -> RBS; yaw 0.5 against 0.4 deg -> RBS, where
    the paper has BS. The highest median would give PID, RPD, BS, BS; the true pose PID, PID, BS, BS.
    Comparisons whose laws the stores lack (s2 without PID, s3) are left out.
    Per paired draw (a tank table is one run per cell), the share with no law below the paper's: depth RPD in
    draws 0, 2, 3 (a tie with PD) and 4 of 5; yaw PD in draws 0 and 3; BS/RBS depth RBS in 0, 2 and 3 (a tie) of
    the 4 both finished; yaw BS in draw 1 of the 3 (BS's NaN in draw 3, RBS's failure in 4)."""
    summary = summarize_tank(*tank_store(tmp_path))
    assert summary["_winners"] == [
        {"scenario": "s1_nominal", "dof": "z", "laws": ["PD", "PID", "RPD"], "paper": "RPD", "ours": "RPD",
         "p_paper": 0.8, "n": 5},
        {"scenario": "s1_nominal", "dof": "psi", "laws": ["PD", "PID", "RPD"], "paper": "PD", "ours": "PD",
         "p_paper": 0.4, "n": 5},
        {"scenario": "s1_nominal", "dof": "z", "laws": ["BS", "RBS"], "paper": "RBS", "ours": "RBS",
         "p_paper": 0.75, "n": 4},
        {"scenario": "s1_nominal", "dof": "psi", "laws": ["BS", "RBS"], "paper": "BS", "ours": "RBS",
         "p_paper": pytest.approx(1 / 3), "n": 3},
    ]
    lines = winner_lines(summary["_winners"])
    assert lines[2] == "| s1_nominal | z | PD, PID, RPD | RPD | RPD | 0.80 (5 draws) |"
    assert lines[-1] == "Agreements to expect of one paired draw: 2.3 of 4 (the sum of the last column)."


def test_a_law_whose_depth_is_finite_in_no_draw_still_gets_its_yaw_cell_and_winner(tmp_path):
    """BS's measured depth RMSE is NaN in both draws, its yaw 0.5 deg against RBS's 0.4. The report leaves
    out BS's depth cell and the depth comparison, and keeps the rest: BS's yaw cell, and RBS the lowest in
    yaw. PD's true pose is NaN throughout: its measured cells have no true band beside them and are left
    out too. (The cells read the depth band of every law that had any band, so the summary failed on a
    KeyError; a comparison skipped with break for continue loses the yaw winner too.)"""
    tank = Tank("hand", {"s1_nominal": ["PD", "BS", "RBS"]},
                [Uncertain("plant.trim.B", "uniform", low=-2.0, high=2.0, source="by hand")])
    with Store(tmp_path / "s1_nominal", identity={"name": "hand_s1_nominal"}) as store:
        store.set_meta("samples", 2)
        for s in range(2):
            for law, z, psi, true in (("PD", 0.01, 0.1, NAN), ("BS", NAN, 0.5, 1.0), ("RBS", 0.01, 0.4, 1.0)):
                store.add({"sample": s, "law": law, "status": "ok", "error": "", "plant.trim.B": float(s),
                           "rmse_measured.z": z, "rmse_measured.psi": psi, "rmse.z": true, "rmse.psi": true})
    summary = summarize_tank(tank, tmp_path)
    assert [(c["law"], c["dof"]) for c in summary["_cells"]] == [("BS", "psi"), ("RBS", "z"), ("RBS", "psi")]
    assert summary["_winners"] == [{"scenario": "s1_nominal", "dof": "psi", "laws": ["BS", "RBS"], "paper": "BS",
                                    "ours": "RBS", "p_paper": 0.0, "n": 2}]


def test_the_inference_subset_is_the_draws_strictly_above_its_bound(tmp_path):
    """plant.trim.B > 0 keeps draws 1 and 2 (draw 4's 0.0 is not above). Over them: RPD < PD in depth
    holds in draw 2 only (1/2); PD's yaw below RPD's in draw 2 only (1/2); PD's INT below RPD's in draw 2
    (1/2); and the s2 claims as before (1 and 0). PD's depth band is 16 and 1 mm's: p5 1.75, p50 8.5,
    p95 15.25 mm."""
    tank, out = tank_store(tmp_path)
    summary = summarize_tank(tank, out, {1, 2})
    assert summary["samples"] == 2
    assert [(claim(summary, i)["p"], claim(summary, i)["n"]) for i in (0, 1, 2, 3, 4)] == \
        [(0.5, 2), (0.5, 2), (0.5, 2), (1.0, 2), (0.0, 2)]
    assert claim(summary, 11)["p"] == 0.5  # within 10 %: draw 1 (9.5 <= 10) yes, draw 2 (12) no
    assert summary["s1_nominal"]["PD"]["rmse_measured"]["z"] == pytest.approx({"p5": 0.00175, "p50": 0.0085,
                                                                               "p95": 0.01525})


def test_the_written_report_holds_the_same_numbers_and_the_subset_of_the_tank_file(tmp_path):
    """tank.json is the summary without its private keys; tank.md shows the counts, the claims' shares, the
    inference's 2 draws, and the per-run medians over the 34 finished runs (7 laws x 5 draws, less RBS's
    failed one; draw s's runs take 1 + s s, 0.5 s loading, s / 4 s stepping): 3 s, 0.5 s, 0.5 s and the
    rest 2 s. By hand, of the 14 cells the tank's value is inside our band in 5 (s1 PD yaw, PID depth at
    the band's edge, RPD both, RBS yaw: its band 0.4-0.57 deg); our median is within 3x of it in all but
    s1 PD depth (0.26x), RBS depth (4.4x) and s2 RPD yaw (63x): 11; the winners agree in 3 of 4."""
    tank, out = tank_store(tmp_path, timing=True)
    path = write_tank_report(tank, out)
    public = json.loads(path.read_text())
    assert set(public) == {"s1_nominal", "s2_parametric", "claims", "samples"}
    assert public["samples"] == 5 and public["s1_nominal"]["PD"]["rmse_measured"]["z"]["p95"] == pytest.approx(0.0144)
    md = (out / "tank.md").read_text()
    whole = md.split("## An inference")[0]  # the subset's counts follow, of other draws
    assert "inside our 5-95 % band in **5 of 14** cells" in whole
    assert "within a factor of 3 of it in **11 of 14**" in whole
    assert "reproduced by our medians in **3 of 4** comparisons" in whole
    assert f"| {CLAIMS[0].text} | 0.60 |" in md and f"| {CLAIMS[10].text} | 0.67 |" in md
    assert "| s1_nominal | psi | BS, RBS | BS | RBS (**differs**) |" in md
    header = "| claim | p (share of paired draws where it holds) | 95 % bootstrap interval | draws |"
    assert header + "\n|---|---|---|---|\n" in md
    low, high = summarize_tank(tank, out)["claims"][0]["ci"]
    assert f"| {CLAIMS[0].text} | 0.60 | [{low:.2f}, {high:.2f}] | 5 |" in md and f"{low:.2f}" != f"{high:.2f}"
    assert "The 2 draws that meet it:" in md and "plant.trim.B > 0" in md
    conditioned = md.split("## An inference")[1]
    assert f"| {CLAIMS[0].text} | 0.50 |" in conditioned
    assert "Per run (median of 34): 3.000 s in a worker, of which 0.500 s loading" in md
    assert "0.500 s stepping, 2.000 s analysis" in md
    assert (out / "figures" / "tank_cells.png").stat().st_size > 0


def test_drivers_are_the_parameters_whose_rank_correlation_is_at_least_the_bound_strongest_first():
    """Five draws; metric ranks 1-5. Parameter a has the same ranks (rho 1), b 5 4 3 1 2 (sum of squared
    rank differences 38: rho = 1 - 6 * 38 / 120 = -0.9), c 1 4 2 5 3 (10: 0.5), e 2 5 1 3 4 (16: 0.2, below
    0.3) and f is constant. Sorted by |rho|: a, b, c."""
    metric = {s: float(s + 1) for s in range(5)}
    # named so that their alphabetical order is not their order by |rho|
    ranks = {"c": [1, 2, 3, 4, 5], "a": [5, 4, 3, 1, 2], "b": [1, 4, 2, 5, 3], "e": [2, 5, 1, 3, 4],
             "f": [7, 7, 7, 7, 7]}
    draws = {s: {name: float(r[s]) for name, r in ranks.items()} for s in range(5)}
    found = drivers(metric, draws)
    assert [name for name, _ in found] == ["c", "a", "b"]
    assert [rho for _, rho in found] == pytest.approx([1.0, -0.9, 0.5])
    assert [name for name, _ in drivers(metric, draws, least=0.1)] == ["c", "a", "b", "e"]
    assert drivers({s: 1.0 for s in range(5)}, draws) == []  # a metric that does not move
    # two values are enough to move together: ranks 2, 2, 2, 4.5, 4.5 against 1-5 give rho = 0.866
    two = {s: {"g": float(s >= 3)} for s in range(5)}
    assert [name for name, _ in drivers(metric, two)] == ["g"]
    assert [name for name, _ in drivers({s: float(s >= 3) for s in range(5)}, draws)] == ["c", "a", "b"]
    # another experiment's own condition moves nothing here, however it correlates; this one's and the pool's do
    scoped = {s: {"c@s4_pushes": d["c"], "a@s1_nominal": d["a"], "b": d["b"]} for s, d in draws.items()}
    assert [name for name, _ in drivers(metric, scoped, scenario="s1_nominal")] == ["a@s1_nominal", "b"]
    assert [name for name, _ in drivers(metric, scoped)] == ["c@s4_pushes", "a@s1_nominal", "b"]
    # and another law's own gain moves nothing in this law's cell
    by_law = {s: {"c@PID": d["c"], "a@PD": d["a"], "b": d["b"]} for s, d in draws.items()}
    assert [name for name, _ in drivers(metric, by_law, scenario="s1_nominal", law="PD")] == ["a@PD", "b"]


def test_a_rank_correlation_of_exactly_the_bound_is_a_driver_either_sign():
    """The bound is 'at least 0.3 in size': against metric ranks 1-5, ranks 1 3 5 4 2 have squared
    differences 0 + 1 + 4 + 0 + 9 = 14, rho = 1 - 6 * 14 / 120 = 0.3 exactly (scipy's float too), and
    2 4 5 3 1 have 1 + 4 + 4 + 1 + 16 = 26, rho = -0.3. Both are drivers; '>' for '>=' drops both."""
    metric = {s: float(s + 1) for s in range(5)}
    ranks = {"up": [1, 3, 5, 4, 2], "down": [2, 4, 5, 3, 1]}
    draws = {s: {name: float(r[s]) for name, r in ranks.items()} for s in range(5)}
    assert drivers(metric, draws) == [("up", 0.3), ("down", -0.3)]  # equal |rho|: the parameters' order
    assert drivers({}, {}) == []  # a cell with no draws has nothing that moves it


def test_the_factor_of_3_count_takes_both_ends_and_nothing_beyond():
    """Our median over the tank's at 1/3 and 3 exactly is within a factor of 3; 0.3 and 3.5 are not, nor is
    4 (a bound of 4 would count 3.5). Of five cells: 1/3, 1, 3 -> 3 of 5; inside 2 of 5; the paper's winner
    in 1 of 2 comparisons."""
    ratios, inside = [1 / 3, 0.3, 1.0, 3.0, 3.5], [True, False, True, False, False]
    summary = {"_cells": [{"ratio": r, "inside": i} for r, i in zip(ratios, inside)],
               "_winners": [{"paper": "RPD", "ours": "RPD"}, {"paper": "BS", "ours": "RBS"}]}
    assert _counts(summary, numbers=True) == ("2 of 5", "3 of 5", "1 of 2")
    assert _counts(summary) == ("the tank's value inside our 5-95 % band in **2 of 5** cells; our median within a "
                                "factor of 3 of it in **3 of 5**; the paper's lowest-RMSE law reproduced by our "
                                "medians in **1 of 2** comparisons")
    summary["_cells"] = [{"ratio": 4.0, "inside": False}]
    assert _counts(summary, numbers=True)[1] == "0 of 1"


def test_the_tanks_cell_table_rounds_depth_to_4_digits_and_yaw_to_3_and_names_the_three_strongest_drivers():
    """One line per cell: the tank's value, our measured median [p5, p95], inside or **no**, the ratio to 2
    digits, the true pose's band, and up to three drivers with the component's prefix dropped and the sign
    shown; a cell moved by nothing gets a dash."""
    band = {"p5": 0.00123456, "p50": 0.0045, "p95": 0.0161}
    cells = [{"scenario": "s1_nominal", "law": "PD", "dof": "z", "tank": 0.0151, "measured": band,
              "true": {"p5": 0.01, "p50": 0.02, "p95": 0.03}, "inside": True, "ratio": 0.298,
              "drivers": [("plant.trim.B", -0.91234), ("sensors.depth.sigma", 0.5), ("plant.a.b", 0.4),
                          ("plant.c", 0.3)]},
             {"scenario": "s2_parametric", "law": "RPD", "dof": "psi", "tank": 0.0479,
              "measured": {"p5": 1.0, "p50": 2.0, "p95": 3.0}, "true": {"p5": 0.5, "p50": 0.75, "p95": 1.0},
              "inside": False, "ratio": 41.7536, "drivers": []}]
    assert _cell_lines({"_cells": cells}) == [
        "| scenario | law | DOF | tank | ours, measured: median [5 %, 95 %] | inside | median / tank | "
        "ours, true pose: median [5 %, 95 %] | what moves it (Spearman rho over the draws) |",
        "|---|---|---|---|---|---|---|---|---|",
        "| s1_nominal | PD | z | 0.0151 | 0.0045 [0.0012, 0.0161] | yes | 0.30 | 0.0200 [0.0100, 0.0300] | "
        "trim.B -0.91, depth.sigma +0.50, a.b +0.40 |",
        "| s2_parametric | RPD | psi | 0.048 | 2.000 [1.000, 3.000] | **no** | 41.75 | 0.750 [0.500, 1.000] | – |"]


def test_a_claims_interval_is_the_percentile_bootstrap_of_the_share_by_the_binomial():
    """1 draw of 10 holds: p = 0.1. A resample's share is K / 10, K ~ Binomial(10, 0.1). P(K = 0) = 0.349,
    so the 2.5 % point is 0; P(K <= 2) = 0.930 and P(K <= 3) = 0.987, so the 97.5 % point is 0.3. Over 2,000
    resamples the 50th-51st and the 1,950th values sit far inside those runs of zeros and of 0.3 (expected counts
    698 and 1,860 and 1,974, sd 21, 11 and 5), whatever the seed. The basic interval is [-0.1, 0.2], BCa's
    upper end 0.47 (scipy's default method)."""
    for seed in (0, 1, 2):
        assert probability_interval(np.arange(10) == 0, seed=seed) == (0.1, [0.0, 0.3])
        assert probability_interval(np.arange(10) != 0, seed=seed) == (0.9, [0.7, 1.0])  # the mirror image


def test_a_claims_interval_is_scipys_with_the_stated_method_resamples_and_seed():
    """6 draws of 8 hold. With seed 0 the 2.5 % point falls between two different resample means, so it
    depends on the resamples themselves: scipy's percentile bootstrap with RESAMPLES (2,000) resamples from
    default_rng(seed) gives a lower end of 0.497, its default 9,999 resamples 0.375. The same call gives the
    same interval (an unseeded generator would not), and the seed is the one asked for."""
    from scipy.stats import bootstrap

    holds = np.arange(8) < 6

    def scipys(seed, resamples=RESAMPLES):
        ci = bootstrap((holds.astype(float),), np.mean, confidence_level=0.95, n_resamples=resamples,
                       method="percentile", random_state=np.random.default_rng(seed)).confidence_interval
        return [float(ci.low), float(ci.high)]

    assert RESAMPLES == 2000
    p, ci = probability_interval(holds)
    assert p == 0.75 and ci == scipys(0) and ci[0] == pytest.approx(0.496875) and ci[1] == 1.0
    assert scipys(0, 9999)[0] == 0.375  # the count matters on this case
    assert probability_interval(holds) == (p, ci)
    assert probability_interval(holds, seed=3)[1] == scipys(3) != ci
    assert probability_interval(holds, level=0.5)[1] == pytest.approx([0.625, 0.875])


def test_the_store_hands_back_every_run_in_sample_and_law_order_or_the_first_samples(tmp_path):
    with Store(tmp_path, identity={"name": "s"}) as store:
        for s, law in ((2, "PD"), (0, "RPD"), (1, "PD"), (0, "PD")):
            store.add({"sample": s, "law": law, "status": "ok"})
        store.set_meta("samples", 2)
        assert [(r["sample"], r["law"]) for r in store.rows()] == [(0, "PD"), (0, "RPD"), (1, "PD"), (2, "PD")]
        assert [(r["sample"], r["law"]) for r in store.rows(1)] == [(0, "PD"), (0, "RPD")]
        assert store.meta("samples") == 2 and store.meta("absent") is None and store.count() == 4


# -- campaign reports -----------------------------------------------------------------------------------
def report_store(folder, rows, laws=("PD", "RPD"), metrics=("rmse.z", "int.z"), samples=4):
    identity = {"name": "hand", "laws": list(laws), "metrics": list(metrics),
                "parameters": [{"target": "plant.floater.B"}]}
    with Store(folder, identity=identity) as store:
        store.set_meta("samples", samples)
        for row in rows:
            store.add({"status": "ok", "error": "", **row})
    return folder


def test_a_campaign_reports_paired_differences_as_later_law_minus_the_first_and_the_share_it_is_lower(tmp_path):
    """Five draws. RMSE: RPD below PD in draws 0, 1, 2 by 1, 2, 3 mm, above in 3 by 2 mm, equal in 4: RPD - PD
    is -1, -2, -3, +2, 0 mm, mean -0.8 mm, lower in 3 of 5. INT: RPD 5 N s above PD in every draw: mean +5,
    lower in none, the bootstrap's interval a point. A mutant that takes PD - RPD, or counts d > 0 or
    d <= 0, gives other numbers."""
    pd_z, rpd_z = [0.010, 0.020, 0.030, 0.040, 0.050], [0.009, 0.018, 0.027, 0.042, 0.050]
    rows = []
    for s in range(5):
        rows.append({"sample": s, "law": "PD", "rmse.z": pd_z[s], "int.z": 100.0 + s, "plant.floater.B": float(s)})
        rows.append({"sample": s, "law": "RPD", "rmse.z": rpd_z[s], "int.z": 105.0 + s, "plant.floater.B": float(s)})
    summary = summarize(report_store(tmp_path / "c", rows, samples=5))
    assert summary["campaign"] == "hand" and list(summary["paired"]) == ["RPD - PD"]
    z, energy = summary["paired"]["RPD - PD"]["rmse.z"], summary["paired"]["RPD - PD"]["int.z"]
    assert z["n"] == 5 and z["mean"] == pytest.approx(-0.0008) and z["better_fraction"] == 0.6
    assert z["ci95"][0] < z["mean"] < z["ci95"][1]
    assert energy["mean"] == pytest.approx(5.0) and energy["better_fraction"] == 0.0
    assert energy["ci95"] == pytest.approx([5.0, 5.0])
    stats = summary["laws"]["PD"]["rmse.z"]
    # 10, 20, 30, 40, 50 mm: median 30, p5 at index 0.2 is 12, p95 at 3.8 is 48, worst 50, mean 30
    assert stats == pytest.approx({"n": 5, "median": 0.03, "p5": 0.012, "p95": 0.048, "worst": 0.05,
                                   "mean": 0.03})
    assert (summary["runs"], summary["ok"], summary["failed"]) == (10, 10, [])
    assert summarize(tmp_path / "c") == summary  # the bootstrap's intervals too: the same rows, the same report


def test_a_campaign_report_leaves_out_failed_runs_and_nan_and_ranks_the_worst_draws(tmp_path):
    """Five draws, PD and RPD; RPD failed in draw 4 and gave no RMSE (NaN) in draw 3. RPD's statistics are
    over draws 0-2; the pairs over draws 0-2 (draw 3's NaN difference dropped); the worst three by the first
    metric are each law's largest, largest first, with their draw's parameters."""
    pd_z, rpd_z = [0.05, 0.01, 0.04, 0.02, 0.03], [0.01, 0.02, 0.005, NAN, 0.0]
    rows = []
    for s in range(5):
        rows.append({"sample": s, "law": "PD", "rmse.z": pd_z[s], "plant.floater.B": 10.0 + s})
        if s < 4:
            rows.append({"sample": s, "law": "RPD", "rmse.z": rpd_z[s], "plant.floater.B": 10.0 + s})
    rows.append({"sample": 4, "law": "RPD", "status": "failed", "error": "diverged", "plant.floater.B": 14.0})
    rows.append({"sample": 5, "law": "PD", "rmse.z": 9.0, "plant.floater.B": 15.0})  # beyond the 5 samples
    summary = summarize(report_store(tmp_path / "c", rows, metrics=("rmse.z",), samples=5))
    assert (summary["runs"], summary["ok"]) == (10, 9)
    assert summary["failed"] == [{"sample": 4, "law": "RPD", "error": "diverged"}]
    assert summary["laws"]["RPD"]["rmse.z"]["n"] == 3 and summary["laws"]["PD"]["rmse.z"]["n"] == 5
    assert summary["laws"]["RPD"]["rmse.z"]["worst"] == 0.02
    paired = summary["paired"]["RPD - PD"]["rmse.z"]
    # draws 0-2: -0.04, +0.01, -0.035; mean -0.065 / 3, lower in 2 of 3
    assert paired["n"] == 3 and paired["mean"] == pytest.approx(-0.065 / 3) and paired["better_fraction"] == \
        pytest.approx(2 / 3)
    assert [(w["law"], w["sample"], w["rmse.z"]) for w in summary["worst"]] == [
        ("PD", 0, 0.05), ("PD", 2, 0.04), ("PD", 4, 0.03), ("RPD", 1, 0.02), ("RPD", 0, 0.01), ("RPD", 2, 0.005)]
    assert summary["worst"][0]["parameters"] == {"plant.floater.B": 10.0}


def test_the_bootstrap_of_the_mean_is_a_point_on_equal_values_and_brackets_the_mean_otherwise():
    assert bootstrap_ci(np.full(7, 2.5)) == (2.5, 2.5)
    low, high = bootstrap_ci(np.array([0.0, 1.0]), resamples=4000)
    # resamples of two values: means 0, 0.5, 1 with odds 1:2:1; the 2.5 % and 97.5 % quantiles are 0 and 1
    assert (low, high) == (0.0, 1.0)
    low, high = bootstrap_ci(np.array([0.0, 1.0]), level=0.4)
    assert (low, high) == (0.5, 0.5)  # the central 40 % of that distribution is all 0.5


# -- tuning ----------------------------------------------------------------------------------------------
def test_the_pareto_front_keeps_ties_and_equal_points_and_drops_weakly_dominated_and_failed_trials():
    """Minimisation. (1, 2) twice: equal points dominate neither each other, both stay. (2, 1) and
    (0.5, inf) trade off against them. (2, 2) and (1, 3) are weakly dominated by (1, 2) (equal in one
    objective, worse in the other): a strict-in-every-objective dominance would keep them. Failed trials
    (inf, inf) are dominated by any finite one."""
    inf = math.inf
    points = [(1.0, 2.0), (2.0, 2.0), (1.0, 2.0), (2.0, 1.0), (1.0, 3.0), (inf, inf), (0.5, inf), (inf, inf)]
    assert front(points) == [0, 2, 3, 6]
    assert dominates((1.0, 2.0), (2.0, 2.0)) and dominates((1.0, 2.0), (1.0, 3.0))
    assert not dominates((1.0, 2.0), (1.0, 2.0)) and not dominates((1.0, 2.0), (2.0, 1.0))
    assert dominates((1.0, 1.0), (inf, inf)) and not dominates((inf, inf), (inf, inf))
    assert front([(inf, inf), (inf, inf)]) == [0, 1]  # every trial failed: nothing to prefer
    assert front([(3.0,), (1.0,), (1.0,), (2.0,)]) == [1, 2]  # one objective: the ties at the minimum


def tuning(draws: int, held_out: int, seed: int) -> Tuning:
    return Tuning("t", None, "RPD", {"K2.z": (0.5, 16.0)}, [Objective("rmse.z", "p95")], draws, held_out, 1,
                  seed, "<memory>")


@pytest.mark.parametrize("draws, held_out", [(16, 4), (10, 1), (9, 8), (2, 1)])
def test_the_held_out_draws_are_disjoint_from_the_tuning_draws_and_of_the_stated_size(draws, held_out):
    """For several seeds: the two sets are sorted, disjoint, together every draw, the held-out set of the
    stated size; the same seed gives the same split, and the seeds do not all give one split."""
    splits = set()
    for seed in range(8):
        tune, held = tuning(draws, held_out, seed).split()
        assert len(held) == held_out and len(tune) == draws - held_out
        assert not set(tune) & set(held) and sorted(tune + held) == list(range(draws))
        assert tune == sorted(tune) and held == sorted(held)
        assert tuning(draws, held_out, seed).split() == (tune, held)
        splits.add(tuple(held))
    assert len(splits) > 1


def test_a_failed_or_missing_run_counts_as_infinitely_bad_in_the_objective():
    ok = [{"status": "ok", "rmse.z": v} for v in (1.0, 2.0, 3.0, 4.0)]
    assert aggregate(ok, Objective("rmse.z", "median")) == 2.5
    assert aggregate(ok, Objective("rmse.z", "mean")) == 2.5
    assert aggregate(ok, Objective("rmse.z", "worst")) == 4.0
    assert aggregate(ok, Objective("rmse.z", "p95")) == pytest.approx(3.85)  # index 2.85
    # a failed run keeps the metrics of its partial log (campaign.run_one): they must not count
    failed = ok[:3] + [{"status": "failed", "rmse.z": 0.5}]
    assert aggregate(failed, Objective("rmse.z", "worst")) == math.inf
    assert aggregate(failed, Objective("rmse.z", "median")) == 2.5  # one bad run of four moves the median only
    nan = ok[:3] + [{"status": "ok", "rmse.z": NAN}]
    assert aggregate(nan, Objective("rmse.z", "median")) == 2.5  # NaN counts as inf, not as NaN
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the interpolation's inf - inf stays quiet
        assert aggregate(nan, Objective("rmse.z", "p95")) == math.inf
    assert aggregate(ok[:3] + [{"status": "ok"}], Objective("rmse.z", "worst")) == math.inf
    assert aggregate([], Objective("rmse.z", "median")) == math.inf


def test_best_toml_is_the_front_point_no_worse_than_the_defaults_with_the_smallest_relative_sum():
    """Defaults (2, 10). Point 0 (1, 12) is worse in the second objective; points 1 (1.8, 9) and 2 (1.9, 6)
    are no worse anywhere: relative sums 0.9 + 0.9 = 1.8 and 0.95 + 0.6 = 1.55, so point 2. With no point
    no worse than the defaults, the smallest relative sum of all."""
    assert choose([[1.0, 12.0], [1.8, 9.0], [1.9, 6.0]], [2.0, 10.0]) == 2
    assert choose([[1.0, 12.0], [3.0, 11.0]], [2.0, 10.0]) == 0  # 0.5 + 1.2 = 1.7 against 1.5 + 1.1 = 2.6
    assert choose([[2.0, 10.0], [2.0, 10.5]], [2.0, 10.0]) == 0  # equal to the defaults counts as no worse
    # the defaults' equal (relative sum 2) is chosen over (1, 10.5) (1.55), which is worse in one objective
    assert choose([[2.0, 10.0], [1.0, 10.5]], [2.0, 10.0]) == 0
    assert choose([[1.0, 12.0], [1.9, 9.9]], [2.0, 10.0]) == 1  # 1.7 is smaller, but worse than the defaults
    # relative, not raw: (0.5, 100) is 0.5 + 1 = 1.5 against (1, 60)'s 1 + 0.6 = 1.6 (raw 100.5 against 61)
    assert choose([[0.5, 100.0], [1.0, 60.0]], [1.0, 100.0]) == 0
    # and below 1 too: (0.25, 10) 0.5 + 1 = 1.5 against (0.5, 6) 1 + 0.6 = 1.6
    assert choose([[0.25, 10.0], [0.5, 6.0]], [0.5, 10.0]) == 0
    # a default of 0 or inf is not divided by: the raw value counts
    assert choose([[1.0, 3.0], [2.0, 1.0]], [0.0, math.inf]) == 1


# -- the fault report ------------------------------------------------------------------------------------
def fault_campaign(laws=("PD", "RPD"), sets=((), (1,), (2,)), per_set=2) -> FaultCampaign:
    return FaultCampaign("hand", None, list(laws), [], len(sets) * per_set, failures=list(sets), per_set=per_set,
                         criterion={"rmse.z": 0.02, "emax.z": 0.1}, ranks=[6, 6, 5][:len(sets)])


def fault_rows(outcomes: dict) -> list[dict]:
    """Rows from {law: [True/False/'failed' per sample]}: a success is well inside the bounds, a miss is
    above the depth bound."""
    rows = []
    for law, per_sample in outcomes.items():
        for s, o in enumerate(per_sample):
            if o == "failed":
                rows.append({"sample": s, "law": law, "status": "failed", "rmse.z": "", "emax.z": ""})
            else:
                rows.append({"sample": s, "law": law, "status": "ok", "rmse.z": 0.01 if o else 0.03, "emax.z": 0.05})
    return rows


def test_fault_success_counts_the_exact_mcnemar_p_and_the_failure_sets_by_hand():
    """Six paired samples (3 sets x 2 draws). PD succeeds in 0, 1, 3; RPD in 0, 1, 2, 4, 5. Discordant:
    only PD in 3, only RPD in 2, 4, 5. The exact McNemar p is the two-sided binomial of 1 in 4 at 1/2:
    P(X <= 1) + P(X >= 3) = (1 + 4 + 4 + 1) / 16 = 0.625. RPD - PD success rate (5 - 3) / 6. The set
    (1,) (samples 2, 3) is survived once by each law; (2,) (4, 5) by RPD twice, PD never."""
    result = analyse(fault_campaign(), fault_rows({"PD": [True, True, False, True, False, "failed"],
                                                   "RPD": [True, True, True, False, True, True]}))
    assert result["laws"]["PD"]["success"] == 3 and result["laws"]["PD"]["n"] == 6
    assert result["laws"]["PD"]["rate"] == 0.5 and result["laws"]["RPD"]["rate"] == pytest.approx(5 / 6)
    m = result["mcnemar"]
    assert (m["laws"], m["only_PD"], m["only_RPD"]) == (["PD", "RPD"], 1, 3)
    assert m["p"] == pytest.approx(10 / 16)
    assert m["difference"] == pytest.approx(2 / 6)
    assert result["sets"] == [{"failed": [], "rank": 6, "survived": {"PD": 2, "RPD": 2}},
                              {"failed": [1], "rank": 6, "survived": {"PD": 1, "RPD": 1}},
                              {"failed": [2], "rank": 5, "survived": {"PD": 0, "RPD": 2}}]
    assert result["no_law_survives"] == [] and result["failure_sets"] == 2
    assert (result["runs"], result["failed_runs"], result["draws"]) == (12, 1, 2)
    assert result["campaign"] == "hand" and result["criterion"] == {"rmse.z": 0.02, "emax.z": 0.1}
    again = analyse(fault_campaign(), fault_rows({"PD": [True, True, False, True, False, "failed"],
                                                  "RPD": [True, True, True, False, True, True]}))
    assert again == result  # the bootstrap's intervals too: the same rows give the same report


def test_a_one_sided_table_of_discordant_pairs_gives_the_binomial_tail_and_a_set_no_law_survives():
    """Only RPD succeeds in the 3 discordant pairs (samples 1-3): p = 2 / 2^3 = 0.25. Set (2,) (samples 4, 5)
    is survived by neither; PD's run of sample 5 is missing, which counts as not survived and leaves that
    sample out of the pairs. With no discordant pair, p = 1."""
    rows = fault_rows({"PD": [True, False, False, False, False, False],
                       "RPD": [True, True, True, True, False, False]})
    rows = [r for r in rows if (r["sample"], r["law"]) != (5, "PD")]  # a run missing from the store
    result = analyse(fault_campaign(), rows)
    assert (result["mcnemar"]["only_PD"], result["mcnemar"]["only_RPD"]) == (0, 3)
    assert result["mcnemar"]["p"] == pytest.approx(2 / 8)
    assert result["no_law_survives"] == [[2]]  # the missing run counts as not survived
    assert result["laws"]["PD"]["n"] == 5  # and the pairs leave its sample out
    same = analyse(fault_campaign(), fault_rows({"PD": [True, False] * 3, "RPD": [True, False] * 3}))
    assert same["mcnemar"]["p"] == 1.0 and same["mcnemar"]["difference"] == 0.0
    assert same["mcnemar"]["difference_ci95"] == (0.0, 0.0)


def test_the_success_rates_bootstrap_interval_is_a_point_when_every_run_agrees():
    """All successes: every resample's mean is 1; all failures: 0. One law alone: no McNemar."""
    result = analyse(fault_campaign(laws=("RPD",)), fault_rows({"RPD": [True] * 6}))
    assert result["laws"]["RPD"]["ci95"] == (1.0, 1.0) and "mcnemar" not in result
    result = analyse(fault_campaign(laws=("RPD",)), fault_rows({"RPD": [False] * 6}))
    assert result["laws"]["RPD"]["ci95"] == (0.0, 0.0) and result["no_law_survives"] == [[], [1], [2]]
    # two values, 0 and 1: the resampled means' 2.5 % and 97.5 % quantiles are 0 and 1
    assert bootstrap_rate(np.array([0.0, 1.0]), np.random.default_rng(0)) == (0.0, 1.0)
    low, high = bootstrap_rate(np.array([0.0, 1.0, 1.0, 1.0]), np.random.default_rng(0))
    assert low < 0.75 < high and high == 1.0


def test_a_run_succeeds_when_every_criterion_metric_is_at_or_below_its_bound():
    criterion = {"rmse.z": 0.02, "emax.z": 0.1}
    assert success({"status": "ok", "rmse.z": 0.02, "emax.z": 0.1}, criterion)  # at the bounds
    assert not success({"status": "ok", "rmse.z": 0.0200001, "emax.z": 0.1}, criterion)
    assert not success({"status": "ok", "rmse.z": 0.01, "emax.z": 0.11}, criterion)
    assert not success({"status": "failed", "rmse.z": 0.01, "emax.z": 0.01}, criterion)
    assert not success({"status": "ok", "rmse.z": "", "emax.z": 0.01}, criterion)  # not computed
    assert not success({"status": "ok", "rmse.z": None, "emax.z": 0.01}, criterion)
    assert not success({"status": "ok", "rmse.z": NAN, "emax.z": 0.01}, criterion)


def test_the_reports_bootstraps_are_seeded_so_the_same_rows_give_the_same_report(monkeypatch, tmp_path):
    """On few draws the bootstrap's quantiles fall on the same discrete means whatever the seed, so equal
    reports alone would not show an unseeded generator: every generator the reports make is asked for with a
    seed."""
    seeds = []

    class Numpy:
        """numpy as the two report modules see it, with its generator's constructor recording the seed."""

        class random:
            @staticmethod
            def default_rng(seed=None):
                seeds.append(seed)
                return np.random.default_rng(seed)

        def __getattr__(self, name):
            return getattr(np, name)

    monkeypatch.setattr(faults_module, "np", Numpy())
    monkeypatch.setattr(report_module, "np", Numpy())
    analyse(fault_campaign(), fault_rows({"PD": [True, False] * 3, "RPD": [True] * 6}))
    rows = [{"sample": s, "law": law, "rmse.z": 0.01 * (s + 1) + (0.001 if law == "RPD" else 0.0), "int.z": 1.0,
             "plant.floater.B": 0.0} for s in range(4) for law in ("PD", "RPD")]
    summarize(report_store(tmp_path / "c", rows))
    assert len(seeds) == 3 and None not in seeds  # the fault analysis, and each paired metric's interval
