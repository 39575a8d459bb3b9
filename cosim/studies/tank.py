"""The tank as a distribution: the paper's scenarios over the conditions a real pool has, and a verdict on
each of the paper's claims.

A tank file (``cosim/scenarios/tank/leonard_pool.toml``) names the paper's scenarios with the laws its
tables compare, what is fixed (the vehicle's hardware), and the conditions known only to a range, each
with its source. Every draw runs every scenario and law under the same conditions and noise, a day in
the same pool, so comparisons are paired across laws and scenarios. Each scenario is a campaign of its
own (``cosim/studies/campaign.py``: a durable store, resumed by rerunning), all served by one pool.

The tank computed its RMSE from its own sensors, so the tank's value is set against our RMSE of the
measured pose (``rmse_measured``); the true pose's RMSE is shown beside it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.laws import LAWS

from ..master import ALGORITHMS
from ..paper import PAPER_RMSE
from ..scenario import COMPONENTS, SCENARIO_DIR, ScenarioError, load_scenario, read_toml
from .campaign import (
    METHODS,
    Campaign,
    CampaignError,
    Given,
    Pool,
    Uncertain,
    acts_in,
    check_parameters,
    parse_parameters,
)
from .store import Store, write_atomically

TANK_FILE = SCENARIO_DIR / "tank" / "leonard_pool.toml"
KEYS = {"name", "title", "samples", "method", "seed", "algorithm", "stop_time", "scenarios", "fixed", "parameters",
        "inference"}
DOF = ("z", "psi")
METRICS = ["rmse.z", "rmse.psi", "rmse_measured.z", "rmse_measured.psi", "int.z", "int.psi"]
RESAMPLES = 2000  # bootstrap resamples per claim


@dataclass
class Inference:
    """A condition read from the tank's own data, shown beside the distribution as a subset of its draws."""

    parameter: str
    above: float
    reason: str


@dataclass
class Tank:
    name: str
    scenarios: dict[str, list[str]]
    parameters: list[Uncertain]
    fixed: dict[str, dict] = field(default_factory=dict)
    samples: int = 64
    method: str = "sobol"
    seed: int = 0
    algorithm: str = "gauss-seidel"
    stop_time: float | None = None
    title: str = ""
    inference: Inference | None = None
    source: str = "<memory>"

    def campaigns(self, draws: list[dict] | None = None) -> dict[str, Campaign]:
        """One campaign per scenario, all with the same draws, the fixed values on top of the scenario's own
        (each run's system is built for the tank's coupling, which tells the controller its delay); with
        ``draws``, those draws instead of the parameters' distributions."""
        out = {}
        for name, laws in self.scenarios.items():
            scenario = load_scenario(name)
            for component, values in self.fixed.items():
                scenario.parameters.setdefault(component, {}).update(values)
            if self.stop_time is not None:
                scenario.stop_time = self.stop_time
            scenario.validate()
            args = (f"{self.name}_{name}", scenario, list(laws), self.parameters,
                    self.samples if draws is None else len(draws), self.method, self.seed, METRICS, self.source,
                    self.algorithm)
            out[name] = Campaign(*args) if draws is None else Given(*args, given=list(draws))
        return out


def load_tank(path: str | Path = TANK_FILE, samples: int | None = None) -> Tank:
    """Read and check a tank file before anything runs; every range must say where it comes from."""
    path = Path(path)
    if not path.is_file():
        raise CampaignError(f"{path}: no such tank file")
    data = read_toml(path, KEYS, ("name", "scenarios", "parameters"), CampaignError)

    def need(key, ok, rule, default=None):
        value = data.get(key, default)
        if not ok(value):
            raise CampaignError(f"{path}: {key} = {value!r} must be {rule}")
        return value

    whole = lambda v: isinstance(v, int) and not isinstance(v, bool)  # noqa: E731
    name = need("name", lambda v: isinstance(v, str) and v, "a name")
    scenarios = need("scenarios", lambda v: isinstance(v, dict) and v and all(
        isinstance(laws, list) and laws and all(isinstance(law, str) for law in laws) for laws in v.values()),
        "a table of scenario = [laws]")
    for sc, laws in scenarios.items():
        for law in laws:
            if law not in LAWS:
                raise CampaignError(f"{path}: scenarios.{sc}: unknown law {law!r}; known laws: {', '.join(LAWS)}")
    fixed = need("fixed", lambda v: isinstance(v, dict) and all(isinstance(t, dict) for t in v.values()),
                 "tables [fixed.<component>]", {})
    unknown = set(fixed) - set(COMPONENTS)
    if unknown:
        raise CampaignError(f"{path}: fixed: unknown component {sorted(unknown)}; components are "
                            f"{', '.join(COMPONENTS)}")
    params = parse_parameters(path, data["parameters"], tuple(scenarios))
    for p in params:
        if not p.source.strip():
            raise CampaignError(f"{path}: parameters.{p.target}: a tank's range needs its source (where it comes "
                                "from: a datasheet, a measurement or the physics), never the tables it is judged by")
    n = samples if samples is not None else need("samples", lambda v: whole(v) and v >= 1, "a whole number >= 1", 64)
    if not (whole(n) and n >= 1):
        raise CampaignError(f"{path}: samples = {n!r} must be a whole number >= 1")
    method = need("method", lambda v: v in METHODS, f"one of {METHODS}", "sobol")
    seed = need("seed", lambda v: whole(v) and v >= 0, "a whole number >= 0", 0)
    algorithm = need("algorithm", lambda v: v in ALGORITHMS, f"one of {ALGORITHMS}", "gauss-seidel")
    stop = need("stop_time", lambda v: v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)
                                                     and v > 0), "a positive number of seconds", None)
    inference = None
    if "inference" in data:
        spec = data["inference"]
        if not (isinstance(spec, dict) and set(spec) == {"parameter", "above", "reason"}
                and spec["parameter"] in {p.target for p in params} and isinstance(spec["above"], (int, float))):
            raise CampaignError(f"{path}: inference = {spec!r} must be a table of parameter (one of the drawn "
                                "parameters), above (a number) and reason")
        inference = Inference(spec["parameter"], float(spec["above"]), str(spec["reason"]))
    tank = Tank(name, {k: list(v) for k, v in scenarios.items()}, params, fixed, n, method, seed, algorithm,
                None if stop is None else float(stop), str(data.get("title", "")), inference, str(path))
    try:
        tank.campaigns()  # every scenario, law and horizon checked now
    except ScenarioError as err:
        raise CampaignError(f"{path}: {err}") from None
    return tank


def run_tank(tank: Tank, out: str | Path, fmu_dir=None, workers: int | None = None, scheduler: str | None = None,
             serial: bool = False, progress: bool = True, fmi=2) -> Path:
    """Run (or resume) every scenario's campaign into ``out/<scenario>``, then write the report; returns
    the path of ``tank.json``."""
    from ..api import ensure_fmus
    from .campaign import run_campaign

    out = Path(out)
    fmu_dir = ensure_fmus(fmu_dir, fmi)
    campaigns = tank.campaigns()
    for campaign in campaigns.values():
        check_parameters(campaign, fmu_dir)
    with Pool(fmu_dir, workers, scheduler, serial) as pool:
        for name, campaign in campaigns.items():
            run_campaign(campaign, out / name, fmu_dir=fmu_dir, progress=progress, pool=pool)
    return write_tank_report(tank, out)


# -- the verdict ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Claim:
    """A claim the paper's text makes from its tables: ``metric`` of ``lower`` below that of ``higher``
    in ``scenario``; or, with ``within``, the two within that relative difference of each other."""

    text: str
    scenario: str
    metric: str
    lower: str
    higher: str
    within: float | None = None

    def holds(self, a: float, b: float) -> bool:
        return abs(b - a) <= self.within * abs(a) if self.within is not None else a < b


CLAIMS = (
    Claim("s1 (6.2.1): RPD tracks depth better than PD", "s1_nominal", "rmse_measured.z", "RPD", "PD"),
    Claim("s1 (6.2.1): PD tracks yaw slightly better than RPD", "s1_nominal", "rmse_measured.psi", "PD", "RPD"),
    Claim("s1 (6.2.1): RPD spends more energy than PD (INT, depth)", "s1_nominal", "int.z", "PD", "RPD"),
    Claim("s2 (6.2.2): RPD tracks depth better than PD", "s2_parametric", "rmse_measured.z", "RPD", "PD"),
    Claim("s2 (6.2.2): RPD tracks yaw better than PD", "s2_parametric", "rmse_measured.psi", "RPD", "PD"),
    Claim("s2 (6.2.2): PD spends more energy than RPD on its steady error (INT, depth)", "s2_parametric", "int.z",
          "RPD", "PD"),
    Claim("s3 (6.2.3): RPD tracks depth better than PD", "s3_payload", "rmse_measured.z", "RPD", "PD"),
    Claim("s3 (6.2.3): RPD tracks yaw better than PD", "s3_payload", "rmse_measured.psi", "RPD", "PD"),
    Claim("s3 (6.2.3): RPD spends slightly more energy than PD (INT, depth)", "s3_payload", "int.z", "PD", "RPD"),
    Claim("s1 (6.3): RBS tracks depth better than BS", "s1_nominal", "rmse_measured.z", "RBS", "BS"),
    Claim("s1 (6.3, text; Table 4 has BS ahead): RBS tracks yaw better than BS", "s1_nominal",
          "rmse_measured.psi", "RBS", "BS"),
    Claim("s1 (6.3): BS and RBS spend almost the same energy (INT, depth, within 10 %)", "s1_nominal", "int.z",
          "BS", "RBS", within=0.10),
    Claim("s2 (6.3): RBS tracks depth better than BS", "s2_parametric", "rmse_measured.z", "RBS", "BS"),
    Claim("s2 (6.3): RBS tracks yaw better than BS", "s2_parametric", "rmse_measured.psi", "RBS", "BS"),
)
# the paper's lowest-RMSE law per scenario and DOF: Table 2 among PD, PID and RPD (scenarios 1-3), Table 4
# between BS and RBS (scenarios 1-2)
COMPARISONS = (tuple((sc, ("PD", "PID", "RPD")) for sc in ("s1_nominal", "s2_parametric", "s3_payload"))
               + tuple((sc, ("BS", "RBS")) for sc in ("s1_nominal", "s2_parametric")))


def probability_interval(holds: np.ndarray, level: float = 0.95, seed: int = 0) -> tuple[float, list[float]]:
    """The share of draws in which a claim holds, with a percentile bootstrap interval over the draws (each
    draw is one pairing: the same conditions and noise for both laws)."""
    from scipy.stats import bootstrap

    holds = np.asarray(holds, dtype=float)
    p = float(holds.mean())
    if holds.min() == holds.max():  # every draw agrees: every resample gives p
        return p, [p, p]
    ci = bootstrap((holds,), np.mean, confidence_level=level, n_resamples=RESAMPLES, method="percentile",
                   random_state=np.random.default_rng(seed)).confidence_interval
    return p, [float(ci.low), float(ci.high)]


def run_values(out: Path, tank: Tank, subset=None) -> tuple[dict, dict, int]:
    """{(scenario, law, metric): {sample: value}} of the runs that finished, {sample: {parameter: value}},
    and the sample count."""
    values: dict = {}
    draws: dict = {}
    for name in tank.scenarios:
        with Store(out / name) as store:
            samples = store.meta("samples")
            for row in store.rows(samples):
                if row["status"] != "ok" or (subset is not None and row["sample"] not in subset):
                    continue
                draws[row["sample"]] = {p.target: row[p.target] for p in tank.parameters}
                for m in METRICS:
                    x = row.get(m)
                    if x is not None and math.isfinite(float(x)):
                        values.setdefault((name, row["law"], m), {})[row["sample"]] = float(x)
    return values, draws, samples


def drivers(per_sample: dict, draws: dict, least: float = 0.3, scenario: str | None = None,
            law: str | None = None) -> list[tuple[str, float]]:
    """The drawn parameters (acting in ``scenario``'s runs of ``law``, when given) whose rank correlation
    (Spearman) with a metric over the draws is at least ``least`` in size, strongest first: what moves that cell
    of the tables."""
    from scipy.stats import spearmanr

    samples = sorted(per_sample)
    y = [per_sample[s] for s in samples]
    found = []
    for target in next(iter(draws.values()), {}):
        if scenario is not None and not acts_in(target, scenario, law):
            continue  # another experiment's or another law's own: any correlation with this cell is chance
        x = [float(draws[s][target]) for s in samples]
        if len(set(x)) > 1 and len(set(y)) > 1:
            rho = float(spearmanr(x, y).statistic)
            if abs(rho) >= least:
                found.append((target, rho))
    return sorted(found, key=lambda item: -abs(item[1]))


def _percentiles(x) -> dict:
    return dict(zip(("p5", "p50", "p95"), (float(v) for v in np.percentile(list(x), (5, 50, 95)))))


def summarize_tank(tank: Tank, out: Path, subset=None) -> dict:
    """tank.json's content: scenario -> law -> rmse | rmse_measured -> dof -> {p5, p50, p95}; claims; samples;
    and, for the report, the cells against the tank and the winners of the medians."""
    values, draws, samples = run_values(out, tank, subset)
    result: dict = {}
    for (sc, law, m), per_sample in sorted(values.items()):
        kind, _, dof = m.partition(".")
        if kind.startswith("rmse"):
            result.setdefault(sc, {}).setdefault(law, {}).setdefault(kind, {})[dof] = _percentiles(per_sample.values())
    claims = []
    for c in CLAIMS:
        a, b = values.get((c.scenario, c.lower, c.metric), {}), values.get((c.scenario, c.higher, c.metric), {})
        paired = sorted(set(a) & set(b))
        if not paired:
            continue
        p, ci = probability_interval(np.array([c.holds(a[s], b[s]) for s in paired]))
        claims.append({"claim": c.text, "p": p, "ci": ci, "n": len(paired)})
    cells = []
    for sc, laws in PAPER_RMSE.items():
        for law, tank_values in laws.items():
            for j, d in enumerate(DOF):
                ours = result.get(sc, {}).get(law, {})
                if d not in ours.get("rmse_measured", {}) or d not in ours.get("rmse", {}):
                    continue  # this DOF finite in no draw of the law: no band to set the tank's value against
                band, true = ours["rmse_measured"][d], ours["rmse"][d]
                cells.append({"scenario": sc, "law": law, "dof": d, "tank": tank_values[j], "measured": band,
                              "true": true, "inside": band["p5"] <= tank_values[j] <= band["p95"],
                              "ratio": band["p50"] / tank_values[j],
                              "drivers": drivers(values[(sc, law, f"rmse_measured.{d}")], draws, scenario=sc, law=law)})
    winners = []
    for sc, laws in COMPARISONS:
        for j, d in enumerate(DOF):
            medians = {law: result.get(sc, {}).get(law, {}).get("rmse_measured", {}).get(d, {}).get("p50")
                       for law in laws}
            if None in medians.values():
                continue
            paper = min(laws, key=lambda law: PAPER_RMSE[sc][law][j])
            ours = min(laws, key=medians.get)
            runs = {law: values.get((sc, law, f"rmse_measured.{d}"), {}) for law in laws}
            paired = sorted(set.intersection(*(set(r) for r in runs.values())))
            # a tank table is one run per cell: how often one paired draw of ours has no law below the paper's
            lowest = [runs[paper][s] <= min(r[s] for r in runs.values()) for s in paired]
            winners.append({"scenario": sc, "dof": d, "laws": list(laws), "paper": paper, "ours": ours,
                            "p_paper": float(np.mean(lowest)) if lowest else math.nan, "n": len(paired)})
    n = len({s for per_sample in values.values() for s in per_sample})
    return {**result, "claims": claims, "samples": n, "_cells": cells, "_winners": winners,
            "_requested": samples}


def _subset(tank: Tank, out: Path) -> set[int] | None:
    """The draws meeting the tank file's inference, or None when it has none."""
    if tank.inference is None:
        return None
    name = next(iter(tank.scenarios))
    with Store(out / name) as store:
        rows = store.rows(store.meta("samples"))
    return {r["sample"] for r in rows if float(r[tank.inference.parameter]) > tank.inference.above}


def _timing(tank: Tank, out: Path) -> dict:
    walls, loads, loops = [], [], []
    for name in tank.scenarios:
        with Store(out / name) as store:
            for row in store.rows(store.meta("samples")):
                if row["status"] == "ok" and "loop_s" in row:
                    walls.append(float(row["wall_s"]))
                    loads.append(float(row["load_s"]))
                    loops.append(float(row["loop_s"]))
    if not walls:
        return {}
    return {"runs": len(walls), "wall_s": float(np.median(walls)), "load_s": float(np.median(loads)),
            "loop_s": float(np.median(loops)),
            "other_s": float(np.median(np.array(walls) - np.array(loads) - np.array(loops)))}


def _cell_lines(summary: dict) -> list[str]:
    lines = ["| scenario | law | DOF | tank | ours, measured: median [5 %, 95 %] | inside | median / tank | "
             "ours, true pose: median [5 %, 95 %] | what moves it (Spearman rho over the draws) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in summary["_cells"]:
        digits = 4 if c["dof"] == "z" else 3
        m, t = c["measured"], c["true"]
        lines.append(f"| {c['scenario']} | {c['law']} | {c['dof']} | {c['tank']:.{digits}f} | {m['p50']:.{digits}f} "
                     f"[{m['p5']:.{digits}f}, {m['p95']:.{digits}f}] | {'yes' if c['inside'] else '**no**'} | "
                     f"{c['ratio']:.2f} | {t['p50']:.{digits}f} [{t['p5']:.{digits}f}, {t['p95']:.{digits}f}] | "
                     + (", ".join(f"{p.split('.', 1)[1]} {rho:+.2f}" for p, rho in c["drivers"][:3]) or "–") + " |")
    return lines


def _counts(summary: dict, numbers: bool = False):
    cells, winners = summary["_cells"], summary["_winners"]
    inside = sum(c["inside"] for c in cells)
    within = sum(1 / 3 <= c["ratio"] <= 3 for c in cells)
    same = sum(w["paper"] == w["ours"] for w in winners)
    if numbers:
        return f"{inside} of {len(cells)}", f"{within} of {len(cells)}", f"{same} of {len(winners)}"
    return (f"the tank's value inside our 5-95 % band in **{inside} of {len(cells)}** cells; our median within a "
            f"factor of 3 of it in **{within} of {len(cells)}**; the paper's lowest-RMSE law reproduced by our "
            f"medians in **{same} of {len(winners)}** comparisons")


def winner_lines(winners: list[dict]) -> list[str]:
    """The comparisons' table: the paper's lowest-RMSE law, ours by medians, and the share of paired draws in
    which the paper's is lowest (a tank table is one run per cell); their sum is the agreements to expect of a
    tank that ran one of our draws."""
    lines = ["| scenario | DOF | laws | paper | ours (medians) | draws with the paper's law lowest |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {w['scenario']} | {w['dof']} | {', '.join(w['laws'])} | {w['paper']} | {w['ours']}"
              f"{'' if w['ours'] == w['paper'] else ' (**differs**)'} | {w['p_paper']:.2f} ({w['n']} draws) |"
              for w in winners]
    expected = sum(w["p_paper"] for w in winners if w["n"])
    return lines + ["", f"Agreements to expect of one paired draw: {expected:.1f} of {len(winners)} (the sum of the "
                        "last column)."]


def _claim_lines(summary: dict) -> list[str]:
    lines = ["| claim | p (share of paired draws where it holds) | 95 % bootstrap interval | draws |",
             "|---|---|---|---|"]
    for c in summary["claims"]:
        lines.append(f"| {c['claim']} | {c['p']:.2f} | [{c['ci'][0]:.2f}, {c['ci'][1]:.2f}] | {c['n']} |")
    return lines


def write_tank_report(tank: Tank, out: str | Path) -> Path:
    """tank.json (binding), tank.md and figures/tank_cells.png from the scenarios' stores."""
    out = Path(out)
    summary = summarize_tank(tank, out)
    public = {k: v for k, v in summary.items() if not k.startswith("_")}
    path = write_atomically(out / "tank.json", json.dumps(public, indent=2) + "\n")
    figure = tank_figure(summary, out / "figures" / "tank_cells.png")
    lines = [f"# {tank.title or tank.name}", "",
             f"{summary['samples']} paired draws of the conditions in `{tank.source}` (of {summary['_requested']} "
             f"requested), every scenario and law of Tables 2 and 4 on each, in the {tank.algorithm} loop. RMSE "
             "against the tank's: ours of the measured pose (what the tank could compute), and of the true pose.", "",
             _counts(summary) + ".", ""] + _cell_lines(summary)
    lines += ["", "Lowest median RMSE (measured) per scenario and DOF against the paper's lowest:", ""]
    lines += winner_lines(summary["_winners"])
    lines += ["", "The paper's claims, each over the draws in which both its runs finished:", ""] + \
        _claim_lines(summary)
    subset = _subset(tank, out)
    if subset is not None:
        inf = tank.inference
        conditioned = summarize_tank(tank, out, subset)
        lines += ["", "## An inference from the tank's own data (not built into the distribution)", "",
                  f"{inf.reason}; read as {inf.parameter} > {inf.above:g}. The {conditioned['samples']} draws "
                  f"that meet it: " + _counts(conditioned) + ".", ""] + _claim_lines(conditioned)
    timing = _timing(tank, out)
    if timing:
        lines += ["", f"Per run (median of {timing['runs']}): {timing['wall_s']:.3f} s in a worker, of which "
                  f"{timing['load_s']:.3f} s loading and instantiating the four FMUs, {timing['loop_s']:.3f} s "
                  f"stepping, {timing['other_s']:.3f} s analysis and metrics."]
    lines += ["", f"![Each cell's band against the tank's value]({figure.relative_to(out)})", ""]
    write_atomically(out / "tank.md", "\n".join(lines))
    return path


def cell_panels(cells: list[dict], figsize: tuple, draw, label=lambda c: f"{c['scenario'].split('_')[0]} {c['law']}",
                xlabel: str = "RMSE {dof} ({unit})"):
    """(figure, axes) of one log-axis panel per DOF with a row per table cell, the first on top: ``draw(ax, i,
    cell)`` marks row i, ``label(cell)`` names it. The tank's, the inference's and the bound's figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=figsize, sharey=True)
    for ax, dof, unit in zip(axes, DOF, ("m", "deg")):
        rows = [c for c in cells if c["dof"] == dof]
        for i, c in enumerate(rows):
            draw(ax, i, c)
        ax.set_yticks(range(len(rows)), [label(c) for c in rows])
        ax.set_xscale("log")
        ax.set_xlabel(xlabel.format(dof=dof, unit=unit))
        ax.grid(True, which="both", axis="x", alpha=0.3)
    axes[0].invert_yaxis()  # the axes share it: once, so the tables' first row is on top
    return fig, axes


def save_figure(fig, path: Path, bottom: float) -> Path:
    """Lay ``fig`` out above a legend strip of height ``bottom`` (a share of the figure) and write it."""
    import matplotlib.pyplot as plt

    fig.tight_layout(rect=(0, bottom, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def tank_figure(summary: dict, path: Path) -> Path:
    """Each cell's 5-95 % band (measured pose, and true pose in grey) and median, the tank's value marked,
    on a log axis: one panel per DOF."""
    def draw(ax, i, c):
        m, t = c["measured"], c["true"]
        ax.plot([t["p5"], t["p95"]], [i - 0.18] * 2, color="0.65", lw=2)
        ax.plot([m["p5"], m["p95"]], [i] * 2, color="tab:blue" if c["inside"] else "tab:red", lw=4)
        ax.plot(m["p50"], i, "o", color="white", mec="black", ms=5)
        ax.plot(c["tank"], i, "kx", ms=8, mew=2)

    fig, axes = cell_panels(summary["_cells"], (11, 7.2), draw)
    axes[0].plot([], [], color="tab:blue", lw=4, label="ours, measured pose, 5-95 % (tank inside)")
    axes[0].plot([], [], color="tab:red", lw=4, label="ours, measured pose, 5-95 % (tank outside)")
    axes[0].plot([], [], color="0.65", lw=2, label="ours, true pose, 5-95 %")
    axes[0].plot([], [], "o", color="white", mec="black", label="our median")
    axes[0].plot([], [], "kx", mew=2, label="the tank (paper)")
    fig.legend(loc="lower center", ncol=5, fontsize=8, frameon=False)
    inside, within, same = _counts(summary, numbers=True)
    fig.suptitle(f"Tables 2 and 4 over {summary['samples']} pool days: the tank inside our 5-95 % band in {inside}, "
                 f"our median within 3x in {within}; the paper's winner by our medians in {same}", fontsize=9)
    return save_figure(fig, path, 0.05)
