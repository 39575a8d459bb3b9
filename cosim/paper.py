"""The paper reproduction: every scenario and law, Figures 6-12 and Tables 2-4 beside the paper's values."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from .api import run
from .errors import CosimWarning
from .master import DEFAULT_ALGORITHM
from .plots import disturbance_figure, tracking_figure
from .results import read_csv, read_summary
from .scenario import PAPER_SCENARIOS, load_scenario

# The paper's values: RMSE (z m, psi deg) and INT (depth, yaw), scenarios 1-4.
PAPER_RMSE = {
    "s1_nominal": {"PD": (0.0151, 0.1418), "PID": (0.0083, 0.2964), "RPD": (0.0027, 0.2062),
                   "BS": (0.0136, 0.3422), "RBS": (0.0034, 0.5486)},
    "s2_parametric": {"PD": (0.0613, 2.1718), "PID": (0.0319, 0.2747), "RPD": (0.0173, 0.0479),
                      "BS": (0.0565, 1.1641), "RBS": (0.0018, 0.4423)},
    "s3_payload": {"PD": (0.0074, 1.0053), "PID": (0.0058, 0.3607), "RPD": (0.0068, 0.1003)},
    "s4_pushes": {"RPD": (0.0047, 0.1444)},
}
PAPER_INT = {
    "s1_nominal": {"PD": (3221, 414), "PID": (2977, 388), "RPD": (3570, 323)},
    "s2_parametric": {"PD": (7634, 731), "PID": (7605, 540), "RPD": (6545, 479)},
    "s3_payload": {"PD": (1902, 509), "PID": (2103, 567), "RPD": (2338, 573)},
    "s4_pushes": {"RPD": (3711, 558)},
}
FIGURES = {"s1_nominal": 6, "s2_parametric": 7, "s3_payload": 8, "s4_pushes": 9}
DOF = ("z", "psi")


def _cell(value, digits):
    return "–" if value is None else f"{value:.{digits}f}"



def _table(title, metric, paper, ours, laws, scenarios, digits, units):
    """A table of ``metric`` per scenario, law and DOF, ours beside the paper's; ours alone if ``paper`` is
    empty (a measure the paper does not report)."""
    sides = ("ours", "paper") if paper else ("ours",)
    head = ["case"] + [f"{law} {d} {side}" if paper else f"{law} {d}" for law in laws for d in DOF for side in sides]
    lines = [f"### {title}", "", f"({units})", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, sc in enumerate(scenarios, start=1):
        row = [f"{i} ({sc})"]
        for law in laws:
            for j, d in enumerate(DOF):
                got = ours.get(sc, {}).get(law, {}).get(metric, {}).get(d)
                ref = paper.get(sc, {}).get(law)
                row += [_cell(got, digits)] + ([_cell(ref[j] if ref else None, digits)] if paper else [])
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _orderings(metric, paper, ours, pairs, scenarios):
    """For each (better, worse) pair: does the paper's ordering hold in ours?"""
    lines = ["", f"Does the paper's ordering of {metric.upper()} hold here? ('<': lower is better)", "",
             "| case | DOF | comparison | paper | ours | verdict |", "|---|---|---|---|---|---|"]
    for sc in scenarios:
        for a, b in pairs:
            for j, d in enumerate(DOF):
                pa, pb = paper.get(sc, {}).get(a), paper.get(sc, {}).get(b)
                oa = ours.get(sc, {}).get(a, {}).get(metric, {}).get(d)
                ob = ours.get(sc, {}).get(b, {}).get(metric, {}).get(d)
                if None in (pa, pb, oa, ob):
                    continue
                paper_says = f"{a} {'<' if pa[j] < pb[j] else '>'} {b}"
                ours_says = f"{a} {'<' if oa < ob else '>'} {b}"
                mark = "holds" if (pa[j] < pb[j]) == (oa < ob) else "**fails**"
                lines.append(f"| {sc} | {d} | {a} vs {b} | {paper_says} | {ours_says} | {mark} |")
    return lines


NOISE_FREE = "_noise_free"  # suffix of the paper scenarios rerun with RPD and the sensors' noise off
REALISTIC = {"sensors": 1, "thrusters": 1}  # Leonard's sensor chain and thrusters (plant/sensors.py, thrusters.py)


def _observer_table(summary: dict, scenarios) -> list[str]:
    """Table 5 (ours): the observer against the true disturbance, with and without sensor noise."""
    head = ["case", "sensor noise"] + [f"{m} {d}" for d in DOF for m in ("converge s", "RMS", "max", "outside")]
    lines = ["### Table 5 (this simulation only): the STA observer against the true lumped disturbance", "",
             "(RPD; error of d_hat in m/s2 for z, rad/s2 for psi, after the first convergence; convergence: the "
             "0.5 s mean error within 0.05 for 1 s, from the start and, in brackets, the longest after a push or "
             "a payload event; outside: share of samples the estimate moved at its maximum rate h K2/2)", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, sc in enumerate(scenarios, start=1):
        for noisy, key in ((True, sc), (False, sc + NOISE_FREE)):
            obs = summary.get(key, {}).get("RPD", {}).get("observer")
            if not obs:
                continue
            row = [f"{i} ({sc})", "yes" if noisy else "no"]
            for d in DOF:
                converge = _cell(obs["converge"][d], 2)
                if obs["events"][d] and obs["events"][d] > 1:
                    converge += f" ({_cell(obs['converge_events'][d], 2)})"
                outside = obs["outside"][d]
                row += [converge, _cell(obs["rms"][d], 3), _cell(obs["max"][d], 3),
                        "–" if outside is None else f"{100 * outside:.0f} %"]
            lines.append("| " + " | ".join(row) + " |")
    return lines


def agreement(summary: dict) -> tuple[list[str], list[str]]:
    """The RMSE entries of Tables 2 and 4 within a factor of 3 of the paper's, and those outside."""
    inside, outside = [], []
    for sc, laws in PAPER_RMSE.items():
        for law, values in laws.items():
            for j, d in enumerate(DOF):
                ours = summary.get(sc, {}).get(law, {}).get("rmse", {}).get(d)
                if ours is None:
                    continue
                ratio = ours / values[j]
                (inside if 1 / 3 <= ratio <= 3 else outside).append(f"{sc} {law} {d} ({ratio:.2g}x)")
    return inside, outside


def _agreement_line(summary: dict, prefix: str = "") -> list[str]:
    inside, outside = agreement(summary)
    return [f"{prefix}{len(inside)} of {len(inside) + len(outside)} RMSE entries of Tables 2 and 4 are within a "
            f"factor of 3 of the paper's; outside: {', '.join(outside) or 'none'}.", ""]


def _table2(summary: dict, label: str = "") -> list[str]:
    sc = list(PAPER_SCENARIOS)
    return _table(f"Table 2{label}: RMSE, PD, PID and RPD", "rmse", PAPER_RMSE, summary, ("PD", "PID", "RPD"), sc, 4,
                  "z in m, psi in deg") + _orderings("rmse", PAPER_RMSE, summary, [("RPD", "PD"), ("RPD", "PID")], sc)


def _table4(summary: dict, label: str = "") -> list[str]:
    sc = list(PAPER_SCENARIOS)[:2]
    return [""] + _table(f"Table 4{label}: RMSE, BS and RBS", "rmse", PAPER_RMSE, summary, ("BS", "RBS"), sc, 4,
                         "z in m, psi in deg") + _orderings("rmse", PAPER_RMSE, summary, [("RBS", "BS")], sc)


def tables_markdown(summary: dict, realistic: dict | None = None, sweep: str | None = None) -> str:
    sc = list(PAPER_SCENARIOS)
    lines = ["# Tables 2-5: this simulation beside the paper's experiments", ""] + _agreement_line(summary)
    lines += _table2(summary)
    lines += [""] + _table("Table 3: INT, integral of |tau|", "int", PAPER_INT, summary, ("PD", "PID", "RPD"), sc,
                           0, "depth in N s, yaw in N m s; ours integrate the applied body-frame Z and N")
    lines += _orderings("int", PAPER_INT, summary, [("RPD", "PD")], sc)
    lines += [""] + _table("Table 3b (this simulation only): chatter, the RMS of the applied force's change per "
                           "sample", "chatter", {}, summary, ("PD", "PID", "RPD", "BS", "RBS"), sc, 3,
                           "depth in N, yaw in N m; the paper reports no such measure")
    lines += _table4(summary)
    lines += [""] + _observer_table(summary, sc)
    if sweep:
        lines += ["", sweep]
    if realistic:
        setting = "sensor chain and thrusters"
        lines += ["", "## Leonard's sensor chain and thrusters (plant sensors = 1, thrusters = 1)", ""]
        lines += _agreement_line(realistic, f"{setting}: ") + _table2(realistic, f" ({setting})")
        lines += _table4(realistic, f" ({setting})") + [""]
    return "\n".join(lines) + "\n"


def paper_figures(out: Path) -> list[Path]:
    written, estimates = [], {}
    for sc in PAPER_SCENARIOS:
        title = load_scenario(sc).title
        csvs = {law: out / sc / f"{law}.csv" for law in ("PD", "PID", "RPD")}
        logs = {law: read_csv(path) for law, path in csvs.items() if path.exists()}
        if logs:
            written.append(tracking_figure(f"Figure {FIGURES[sc]} - {title}", logs,
                                           out / "figures" / f"figure{FIGURES[sc]}_{sc}.png"))
        if "RPD" in logs:
            estimates[title] = logs["RPD"]
    written.append(disturbance_figure(estimates, out / "figures" / "figure10_disturbance_estimates.png"))
    for number, sc in ((11, "s1_nominal"), (12, "s2_parametric")):
        logs = {law: read_csv(out / sc / f"{law}.csv") for law in ("BS", "RBS")}
        written.append(tracking_figure(f"Figure {number} - {load_scenario(sc).title}: BS and RBS", logs,
                                       out / "figures" / f"figure{number}_{sc}_bs_rbs.png"))
    return written


GAIN_FACTORS = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0, 2.0, 4.0)  # times the declared L behind the default gains


def gain_tradeoff(out: Path, algorithm: str, fmu_dir=None, progress: bool = True, fmi=2) -> Path:
    """The observer's noise/convergence trade-off: its RMS error against the true disturbance in
    scenario 4 (RPD) for gains derived from L scaled by GAIN_FACTORS, with and without sensor noise."""
    from controller.observer import DEFAULT_L, levant_gains

    from .plots import tradeoff_figure

    errors: dict[tuple, list] = {}
    below = set()
    for noise in (True, False):
        for factor in GAIN_FACTORS:
            sc = load_scenario("s4_pushes")
            sc.name = f"gains_{factor:g}_{'noise' if noise else 'quiet'}"
            sc.parameters["plant"]["noise"] = noise
            gains = {}
            for d, L in zip(("z", "psi"), (DEFAULT_L[2], DEFAULT_L[5])):
                gains[f"K1.{d}"], gains[f"K2.{d}"] = levant_gains(L * factor)
            sc.parameters.setdefault("controller", {}).update(gains)
            with warnings.catch_warnings(record=True) as said:  # points below Levant's bound are the sweep's aim
                warnings.simplefilter("always", CosimWarning)
                entry = run(sc, laws=["RPD"], out=out / "gain_tradeoff", algorithm=algorithm, fmu_dir=fmu_dir,
                            progress=progress, fmi=fmi)["RPD"]
            for w in said:
                if "convergence is not guaranteed" in str(w.message):
                    below.add((str(w.message).partition(" ")[0], factor))  # "K2.z" and the point
                else:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            for d in DOF:
                errors.setdefault((d, noise), []).append((gains[f"K2.{d}"], entry["observer"]["rms"][d]))
    figure = tradeoff_figure(errors, 4.0 * np.array((DEFAULT_L[2], DEFAULT_L[5])),
                             out / "figures" / "observer_gain_tradeoff.png")
    points = sorted({factor for _, factor in below})
    note = (f"The gain sweep ({figure.name}) ran K2 at {', '.join(f'{f:g}' for f in GAIN_FACTORS)} x the default; "
            f"{len(points)} of those points ({', '.join(f'{f:g}' for f in points) or 'none'} x) are below Levant's "
            "bound K2 > 2 L on purpose, to show what convergence they lose; the controller's warnings about them "
            "are not repeated.")
    return figure, note


def reproduce(out: str | Path = "results/paper", algorithm: str = DEFAULT_ALGORITHM, fmu_dir=None,
              progress: bool = True, stop_time: float | None = None, fmi=2) -> Path:
    """Run every paper scenario with its laws, then write the figures and ``tables.md``. The default is
    the loop the paper ran: read, compute, send within one sample (Gauss-Seidel, controller first)."""
    out = Path(out)
    for sc in PAPER_SCENARIOS:
        run(sc, out=out, algorithm=algorithm, fmu_dir=fmu_dir, progress=progress, stop_time=stop_time, fmi=fmi)
        quiet = load_scenario(sc)
        quiet.name += NOISE_FREE
        quiet.parameters.setdefault("plant", {})["noise"] = False
        run(quiet, laws=["RPD"], out=out, algorithm=algorithm, fmu_dir=fmu_dir, progress=progress,
            stop_time=stop_time, fmi=fmi)
        real = load_scenario(sc)
        real.parameters.setdefault("plant", {}).update(REALISTIC)
        run(real, out=out / "realistic", algorithm=algorithm, fmu_dir=fmu_dir, progress=progress,
            stop_time=stop_time, fmi=fmi)
    _, sweep = gain_tradeoff(out, algorithm, fmu_dir, progress, fmi)
    summary = read_summary(out)
    paper_figures(out)
    tables = out / "tables.md"
    tables.write_text(tables_markdown(summary, read_summary(out / "realistic"), sweep))
    (out / "paper_values.json").write_text(json.dumps({"rmse": PAPER_RMSE, "int": PAPER_INT}, indent=2) + "\n")
    return tables
