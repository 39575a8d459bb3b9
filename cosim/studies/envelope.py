"""How far the observer's gains alone move its cells: a bound on what any tuning of this model could cover.

The held-out cover counts the tank's observer cells inside the posterior predictive band of the tuning, which
picks gains on each draw. Here the first posterior draws run with the observer laws at many points spread over
the tuning's whole search box (scrambled Sobol over its log bounds), after the tuning's own picks (point 0: a
gain set per draw, the prediction's runs) and today's gains:

- **reach**: a cell whose tank value lies outside every run, over every point and draw, is out of reach of any
  tuning: what keeps it out is the plant, the pool or the laws, not the observer's gains;
- **one point**: no single point covers more cells than the best depth count plus the best yaw count over the
  points (a point's cover is its depth cells' plus its yaw cells'), so that sum bounds any rule that picks
  one point for every draw, on these draws (a rule that picks per draw, as the tuning does, mixes points and
  is not bound by it). Counted twice: over every point, and over the points a tuner in the pool could
  accept, those no worse than today's gains in any of the tuning's objectives on its scenario (the tuning rule's
  own test; today's gains run as the second point). A point that loses control covers much with its wide band;
  the second count is the one a tuning can reach;
- **one observer**: RPD and RBS share it, so the ratio RBS / RPD of a scenario's cell, run by run, says
  whether one observer can give both tank values at once.

An oracle: it counts against the observer's tank values, so nothing here feeds the inference. It runs after it
(``auv-cosim paper --tank --envelope``), on its posterior draws and tuned gains, into ``OUT/tank/envelope``.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from controller.laws import ROBUST

from ..paper import PAPER_RMSE
from .campaign import run_campaign
from .store import FILE, Store, write_atomically
from .tank import COMPARISONS, DOF, _percentiles, cell_panels, save_figure
from .tune import box_points

BASELINES = ("PD", "PID", "BS")


def _values(out: Path, scenarios, n_draws: int) -> tuple[dict, dict]:
    """{(scenario, law, dof): {(point, draw): measured-pose RMSE}} of the runs that finished, and
    {(scenario, law, point): [rows]} of every run."""
    values: dict = {}
    rows: dict = {}
    for sc in scenarios:
        with Store(out / sc) as store:
            for row in store.rows(store.meta("samples")):
                k, i = divmod(row["sample"], n_draws)
                rows.setdefault((sc, row["law"], k), []).append(row)
                if row["status"] != "ok":
                    continue
                for d in DOF:
                    x = row.get(f"rmse_measured.{d}")
                    if x is not None and math.isfinite(float(x)):
                        values.setdefault((sc, row["law"], d), {})[(k, i)] = float(x)
    return values, rows


def admissible(rows: dict, scenario: str, law: str, objectives, n_points: int, reference: int = 1) -> list:
    """Per point, whether it is no worse than point ``reference`` (today's gains) in every objective over its
    runs of the tuning's scenario: the test the tuning's rule puts to its front."""
    from .tune import aggregate

    score = [[aggregate(rows.get((scenario, law, k), []), o) for o in objectives] for k in range(n_points)]
    return [all(a <= b for a, b in zip(score[k], score[reference])) for k in range(n_points)]


def _baselines(folder: Path, n_draws: int) -> dict:
    """{(scenario, law, dof): median over the first draws} of the baselines in the posterior's own runs."""
    values: dict = {}
    for store_dir in sorted(p for p in folder.iterdir() if (p / FILE).exists()):
        with Store(store_dir) as store:
            for row in store.rows(store.meta("samples")):
                if row["status"] == "ok" and row["law"] in BASELINES and row["sample"] < n_draws:
                    for d in DOF:
                        values.setdefault((store_dir.name, row["law"], d), []).append(float(row[f"rmse_measured.{d}"]))
    return {k: float(np.median(v)) for k, v in values.items()}


def summarize(values: dict, baselines: dict, points: list[dict], n_draws: int, accepted: list | None = None) -> dict:
    """The bound's numbers: per held-out cell its reach and the points whose band holds the tank; per point
    its cover and its agreement with the paper's winners; the one-point bound, over every point after the first
    (point 0 is the tuning's, a gain set per draw) and over the ``accepted`` ones (every point when not given);
    the RBS / RPD ratios."""
    cells = sorted(values, key=lambda c: (c[0], ROBUST.index(c[1]), DOF.index(c[2])))
    accepted = [True] * len(points) if accepted is None else list(accepted)
    per_point = [{"gains": p, "inside": [], "winners": 0, "accepted": a} for p, a in zip(points, accepted)]
    rows = []
    for sc, law, d in cells:
        tank = PAPER_RMSE[sc][law][DOF.index(d)]
        runs = values[(sc, law, d)]
        covering = []
        for k in range(len(points)):
            x = [v for (kk, _), v in runs.items() if kk == k]
            if len(x) == n_draws:  # a band only where every draw finished
                band = _percentiles(x)
                if band["p5"] <= tank <= band["p95"]:
                    covering.append(k)
                    per_point[k]["inside"].append([sc, law, d])
        low, high = min(runs.values()), max(runs.values())
        kept = [v for (k, _), v in runs.items() if accepted[k]]
        rows.append({"scenario": sc, "law": law, "dof": d, "tank": tank, "low": low, "high": high,
                     "reach": low <= tank <= high, "covering": covering,
                     "accepted_low": min(kept, default=math.nan), "accepted_high": max(kept, default=math.nan),
                     "tuned": _percentiles([v for (k, _), v in runs.items() if k == 0])})
    comparisons = []
    for sc, laws in COMPARISONS:
        for j, d in enumerate(DOF):
            paper = min(laws, key=lambda law: PAPER_RMSE[sc][law][j])
            comparisons.append((sc, laws, d, paper))
    for k, point in enumerate(per_point):
        for sc, laws, d, paper in comparisons:
            medians = {}
            for law in laws:
                if law in ROBUST:
                    x = [v for (kk, _), v in values.get((sc, law, d), {}).items() if kk == k]
                    medians[law] = float(np.median(x)) if len(x) == n_draws else None
                else:
                    medians[law] = baselines.get((sc, law, d))
            if None not in medians.values():
                point["winners"] += min(laws, key=medians.get) == paper

    def bound(chosen: list[int]) -> dict:
        by_dof = {d: max((sum(c[2] == d for c in per_point[k]["inside"]) for k in chosen), default=0) for d in DOF}
        best = max(chosen, key=lambda k: (len(per_point[k]["inside"]), -k), default=None)
        return {"best_point": best, "best_cover": 0 if best is None else len(per_point[best]["inside"]),
                "best_winners": max((per_point[k]["winners"] for k in chosen), default=0),
                "one_point_bound": sum(by_dof.values()), "one_point_bound_by_dof": by_dof, "points": len(chosen)}

    ratios = []
    for sc in sorted({c[0] for c in cells}):
        for d in DOF:
            a, b = values.get((sc, "RBS", d)), values.get((sc, "RPD", d))
            if a and b:
                r = [a[key] / b[key] for key in set(a) & set(b) if b[key] > 0]
                tank = PAPER_RMSE[sc]["RBS"][DOF.index(d)] / PAPER_RMSE[sc]["RPD"][DOF.index(d)]
                ratios.append({"scenario": sc, "dof": d, "tank": tank, "low": min(r), "p50": float(np.median(r)),
                               "high": max(r), "runs": len(r)})
    return {"draws": n_draws, "points": per_point, "cells": rows, "ratios": ratios,
            "tuned_cover": len(per_point[0]["inside"]), "tuned_winners": per_point[0]["winners"],
            "every": bound(list(range(1, len(points)))),  # point 0, the tuning's picks, is a point per draw
            "accepted": bound([k for k, a in enumerate(accepted) if a and k > 0]),
            "reachable": sum(r["reach"] for r in rows), "cells_total": len(rows), "comparisons": len(comparisons)}


def run_envelope(inference, out: str | Path, fmu_dir=None, workers=None, scheduler=None, serial=False,
                 progress=True, fmi=2) -> Path:
    """The inference (run or resumed) into ``out``, then the bound into ``out/envelope``; returns envelope.json."""
    from ..api import ensure_fmus
    from .campaign import Pool
    from .inference import run_inference

    out = Path(out)
    fmu_dir = ensure_fmus(fmu_dir, fmi)
    tank = json.loads(run_inference(inference, out, fmu_dir, workers, scheduler, serial, progress, fmi).read_text())
    posterior = json.loads((out / "posterior.json").read_text())["draws"]
    points, draws = inference.envelope
    observer = tank["observer_gains"]
    grid = [observer["per_draw"][:draws], observer["today"]] + box_points(inference.tuning.gains, points,
                                                                          inference.seed + 2)
    scenarios = {sc: [law for law in laws if law in ROBUST] for sc, laws in inference.tank.scenarios.items()}
    campaigns = inference.grid("envelope", {sc: laws for sc, laws in scenarios.items() if laws}, posterior[:draws],
                               grid)
    folder = out / "envelope"
    if progress:
        print(f"[envelope] {len(grid)} observer points (the tuning's picks, today's, then the box's) x {draws} "
              "posterior draws, "
              f"{sum(len(c.laws) for c in campaigns.values()) * len(grid) * draws} runs", file=sys.stderr, flush=True)
    with Pool(fmu_dir, workers, scheduler, serial) as pool, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*convergence is not guaranteed")  # the box reaches below it
        for name, campaign in campaigns.items():
            run_campaign(campaign, folder / name, fmu_dir=fmu_dir, progress=progress, pool=pool)
    values, rows = _values(folder, campaigns, draws)
    spec = inference.tuning
    summary = summarize(values, _baselines(out / "posterior", draws), grid, draws,
                        admissible(rows, spec.scenario, spec.law, spec.objectives, len(grid)))
    path = write_atomically(folder / "envelope.json", json.dumps(summary, indent=1) + "\n")
    figure = envelope_figure(summary, folder / "envelope.png")
    write_atomically(folder / "envelope.md", "\n".join(report_lines(summary, figure.name)) + "\n")
    return path


def report_lines(s: dict, figure: str) -> list[str]:
    n, total = len(s["points"]), s["cells_total"]
    today = s["points"][1]
    lines = ["# How far the observer's gains alone move its cells", "",
             f"The first {s['draws']} posterior draws, each run with RPD and RBS at {n} observer points: the "
             f"tuning's (the gains it picked on each draw), today's gains, and {n - 2} spread over the tuning's search "
             "box. An oracle: nothing here feeds the inference.", "",
             f"- the tuning, on these draws: **{s['tuned_cover']} of {total}** cells inside its 5-95 % band, the "
             f"paper's winner in {s['tuned_winners']} of {s['comparisons']}; today's gains: {len(today['inside'])} "
             f"and {today['winners']};",
             f"- within reach of some run (the tank between the lowest and the highest over every point and draw): "
             f"**{s['reachable']} of {total}**;"]
    for key, what in (("accepted", "the fixed points a tuner could accept (no worse than today's gains in every "
                       "tuning objective)"), ("every", "every fixed point")):
        b = s[key]
        per_dof = ", ".join(f"{d} {v}" for d, v in b["one_point_bound_by_dof"].items())
        lines.append(f"- {what}, {b['points']} of {n - 1}: the best covers **{b['best_cover']} of {total}** (point "
                     f"{b['best_point']}), and none more than the best depth count plus the best yaw count, "
                     f"**{b['one_point_bound']}** ({per_dof}); the most winners: {b['best_winners']} of "
                     f"{s['comparisons']};")
    lines[-1] = lines[-1][:-1] + "."
    lines += ["",
             "| cell | tank | the tuning: median [5 %, 95 %] | every run: lowest – highest | runs of the points a "
             "tuner would accept | reach | points whose band holds the tank (accepted ones) |",
             "|---|---|---|---|---|---|---|"]
    for c in s["cells"]:
        f = "{:.4f}" if c["dof"] == "z" else "{:.3f}"
        t = c["tuned"]
        lines.append(f"| {c['scenario']} {c['law']} {c['dof']} | {f.format(c['tank'])} | {f.format(t['p50'])} "
                     f"[{f.format(t['p5'])}, {f.format(t['p95'])}] | {f.format(c['low'])} – {f.format(c['high'])} | "
                     f"{f.format(c['accepted_low'])} – {f.format(c['accepted_high'])} | "
                     f"{'yes' if c['reach'] else '**no**'} | {len(c['covering'])} of {n} "
                     f"({sum(s['points'][k]['accepted'] for k in c['covering'])}) |")
    lines += ["", "One observer for both laws: RBS / RPD, run by run (the same draw and point):", "",
              "| scenario | DOF | tank | runs: lowest, median, highest |", "|---|---|---|---|"]
    lines += [f"| {r['scenario']} | {r['dof']} | {r['tank']:.3g} | {r['low']:.3g}, {r['p50']:.3g}, {r['high']:.3g} |"
              for r in s["ratios"]]
    return lines + ["", f"![the envelope]({figure})"]


def envelope_figure(s: dict, path: Path) -> Path:
    """Per held-out cell: every run's range, the accepted points' runs' range, the tuning's band, the tank."""
    def draw(ax, i, c):
        ax.plot([c["low"], c["high"]], [i] * 2, color="0.85", lw=8, solid_capstyle="butt")
        ax.plot([c["accepted_low"], c["accepted_high"]], [i] * 2, color="0.55", lw=8, solid_capstyle="butt")
        t = c["tuned"]
        ax.plot([t["p5"], t["p95"]], [i + 0.2] * 2, color="tab:blue", lw=3)
        ax.plot(c["tank"], i, "kx", ms=9, mew=2)

    fig, axes = cell_panels(s["cells"], (11, 5.2), draw, xlabel="RMSE {dof}, measured pose ({unit})")
    axes[0].plot([], [], color="0.85", lw=8, label="every run, every observer point")
    axes[0].plot([], [], color="0.55", lw=8, label="every run of the points a tuner would accept")
    axes[0].plot([], [], color="tab:blue", lw=3, label="the tuning (a pick per draw): 5-95 %")
    axes[0].plot([], [], "kx", mew=2, label="the tank (paper)")
    fig.legend(loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(f"The observer's cells over its gains: {s['reachable']} of {s['cells_total']} within reach; one "
                 f"point a tuner could accept covers at most {s['accepted']['one_point_bound']}", fontsize=10)
    return save_figure(fig, path, 0.06)
