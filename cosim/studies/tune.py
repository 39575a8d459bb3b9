"""Robust gain tuning: choose controller and observer gains over a campaign's uncertainty.

A tuning file names a campaign (its scenario and uncertain parameters), the law, the free gains with
their bounds, the objectives (a campaign metric aggregated over the draws), a trial budget and a
seed. The draws are split by the seed into a tuning set and a held-out set. Each trial is one gain
set, run on every tuning draw; the search is multi-objective, so its result is the trade-off (the
Pareto front), which is then run on the held-out draws beside the hand-picked defaults.

    name = "rpd_depth_yaw"
    campaign = "buoyancy_damping.toml"     # the uncertainty (relative to this file)
    law = "RPD"
    draws = 16                             # from the campaign's distribution
    held_out = 4                           # of them, fixed by the seed
    stop_time = 40.0
    trials = 24
    seed = 1

    [gains]                                # any Real controller parameter: [low, high]
    "K2.z" = [0.5, 16.0]

    [[objectives]]
    metric = "rmse.z"                      # a campaign metric
    statistic = "p95"                      # median | mean | p95 | worst

The search is optuna's NSGA-II sampler: multi-objective without scalarisation, seeded, and with an
ask-and-tell interface, so each trial's runs go to the same Dask pool the campaigns use. Trials are
kept in an SQLite study (``study.db``) beside the runs' own store: rerunning continues the search,
and a trial interrupted midway is asked again with the same gains.
"""

from __future__ import annotations

import json
import math
import sys
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.laws import LAWS

from ..metrics import METRIC_KINDS, unit
from ..scenario import DOFS, ScenarioError, _variables, check_name, dump_scenario, parameter_starts, read_toml
from .campaign import Campaign, CampaignError, Pool, load_campaign
from .store import write_atomically

KEYS = {"name", "campaign", "law", "draws", "held_out", "stop_time", "trials", "seed", "gains", "objectives"}
STATISTICS = {"median": np.median, "mean": np.mean, "p95": lambda x: np.percentile(x, 95), "worst": np.max}
# gains that must stay positive (the laws' and the observer's validity); K1/K2 may be 0 (derive from L)
POSITIVE = ("Kp.", "Kd.", "Ki.", "Lambda.", "Upsilon.", "Gamma.", "L.", "K1.", "K2.", "nominal.")


class TuneError(CampaignError):
    """A tuning file is wrong; raised before anything runs."""


@dataclass(frozen=True)
class Objective:
    metric: str
    statistic: str

    @property
    def name(self) -> str:
        return f"{self.statistic} {self.metric}"


@dataclass
class Tuning:
    name: str
    campaign: Campaign
    law: str
    gains: dict[str, tuple[float, float]]
    objectives: list[Objective]
    draws: int
    held_out: int
    trials: int
    seed: int
    source: str

    def split(self) -> tuple[list[int], list[int]]:
        """(tuning, held-out) sample indices, fixed by the seed."""
        order = np.random.default_rng(self.seed).permutation(self.draws).tolist()
        return sorted(order[self.held_out:]), sorted(order[: self.held_out])


def load_tuning(path: str | Path, trials: int | None = None) -> Tuning:
    """Read and check a tuning file: every gain, bound and objective, before anything runs."""
    path = Path(path)
    if not path.is_file():
        raise TuneError(f"{path}: no such tuning file")
    data = read_toml(path, KEYS, ("name", "campaign", "gains", "objectives"), TuneError)
    try:
        check_name(data["name"])
    except ValueError as err:
        raise TuneError(f"{path}: name: {err}") from None
    ref = data["campaign"]
    if not isinstance(ref, str):
        raise TuneError(f"{path}: campaign = {ref!r} must be a campaign file")
    try:
        campaign = load_campaign(path.parent / ref if not Path(ref).is_absolute() else ref,
                                 samples=_whole(path, data, "draws", 16, 2))
    except CampaignError as err:
        raise TuneError(f"{path}: campaign: {err}") from None
    if "stop_time" in data:
        campaign.scenario.stop_time = data["stop_time"]
        try:
            campaign.scenario.validate()
        except ScenarioError as err:
            raise TuneError(f"{path}: stop_time: {err}") from None
    law = data.get("law", "RPD")
    if law not in LAWS:
        raise TuneError(f"{path}: law = {law!r} is not one of {', '.join(LAWS)}")
    gains = data["gains"]
    if not isinstance(gains, dict) or not gains:
        raise TuneError(f"{path}: gains = {gains!r} must be a table of \"<parameter>\" = [low, high]")
    bounds = {}
    for name, value in gains.items():
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) and
                                                                    not isinstance(v, bool) for v in value)):
            raise TuneError(f"{path}: gains.{name} = {value!r} must be [low, high]")
        low, high = map(float, value)
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise TuneError(f"{path}: gains.{name} = {value!r}: low must be below high")
        if name.startswith(POSITIVE) and low <= 0.0:
            raise TuneError(f"{path}: gains.{name} = {value!r}: {name} must stay > 0, so low must be > 0")
        bounds[name] = (low, high)
    objectives = data["objectives"]
    if not isinstance(objectives, list) or not objectives:
        raise TuneError(f"{path}: objectives must be a non-empty list of [[objectives]] tables")
    parsed = []
    for i, obj in enumerate(objectives):
        if not isinstance(obj, dict) or set(obj) - {"metric", "statistic"}:
            raise TuneError(f"{path}: objectives[{i}] = {obj!r} must have a metric and a statistic")
        metric, statistic = obj.get("metric"), obj.get("statistic", "p95")
        kind, _, dof = str(metric).partition(".")
        if kind not in METRIC_KINDS or dof not in DOFS:
            raise TuneError(f"{path}: objectives[{i}].metric = {metric!r} is not <{'|'.join(METRIC_KINDS)}>.<dof>")
        if statistic not in STATISTICS:
            raise TuneError(f"{path}: objectives[{i}].statistic = {statistic!r} is not one of {list(STATISTICS)}")
        parsed.append(Objective(metric, statistic))
    draws = _whole(path, data, "draws", 16, 2)
    held_out = _whole(path, data, "held_out", max(1, draws // 4), 1)
    if held_out >= draws:
        raise TuneError(f"{path}: held_out = {held_out} must leave draws = {draws} some to tune on")
    budget = trials if trials is not None else _whole(path, data, "trials", 24, 1)
    if not (isinstance(budget, int) and budget >= 1):
        raise TuneError(f"{path}: trials = {budget!r} must be a whole number >= 1")
    campaign.laws, campaign.metrics = [law], sorted({o.metric for o in parsed})
    return Tuning(data["name"], campaign, law, bounds, parsed, draws, held_out, budget,
                  _whole(path, data, "seed", 0, 0), str(path))


def _whole(path, data, key, default, minimum) -> int:
    value = data.get(key, default)
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
        raise TuneError(f"{path}: {key} = {value!r} must be a whole number >= {minimum}")
    return value


def check_gains(tuning: Tuning, fmu_dir: Path) -> None:
    known = _variables(str(Path(fmu_dir) / "StaController.fmu"))
    for name in tuning.gains:
        if name not in known or known[name][0] != "parameter" or known[name][1] != "Real":
            raise TuneError(f"{tuning.source}: gains.{name}: not a Real parameter of StaController.fmu")


# -- evaluating gain sets -----------------------------------------------------------------------------
def evaluate(tuning: Tuning, pool: Pool, sets: list[tuple[dict, list[int]]], draws: list[dict],
             finished=None) -> list[tuple[list, list]]:
    """Run each gain set of ``sets`` (gains, samples) on its samples, every run through ``pool`` at once so no
    worker waits for another set's last run; returns (objective values, rows) per set, and hands each to
    ``finished(k, values, rows)`` as soon as it and the sets before it are complete. A run two sets share (the
    same gains on the same draw) runs once: a run is deterministic."""
    text = dump_scenario(tuning.campaign.scenario)
    stop = float(tuning.campaign.scenario.stop_time)
    keys = [[(i, tuple(sorted(gains.items()))) for i in samples] for gains, samples in sets]
    args = {}
    for i, gains in (k for ks in keys for k in ks):
        args.setdefault((i, gains), (text, stop, tuning.law, i, {**draws[i], **{f"controller.{g}": v for g, v in
                                                                                gains}}, tuning.campaign.metrics))
    runs: dict = {}
    results: list[tuple[list, list]] = []

    def complete() -> None:
        while len(results) < len(sets) and all(k in runs for k in keys[len(results)]):
            rows = [runs[k] for k in keys[len(results)]]
            results.append(([aggregate(rows, o) for o in tuning.objectives], rows))
            if finished is not None:
                finished(len(results) - 1, *results[-1])

    def record(row: dict) -> None:  # a row names its sample and its gains: its key
        runs[(row["sample"], tuple(sorted((g, row[f"controller.{g}"]) for g in tuning.gains)))] = row
        complete()

    pool.run(list(args.values()), record)
    complete()
    return results


def aggregate(rows: list[dict], objective: Objective) -> float:
    """The objective's statistic over the rows; a failed run or a missing value counts as infinitely bad."""
    x = [float(r.get(objective.metric, math.nan)) if r["status"] == "ok" else math.inf for r in rows]
    x = [v if math.isfinite(v) else math.inf for v in x]
    if not x:
        return math.inf
    # a percentile between a value and inf is inf, but numpy's interpolation computes inf - inf there: NaN
    with np.errstate(invalid="ignore"):
        value = float(STATISTICS[objective.statistic](np.array(x)))
    return math.inf if math.isnan(value) else value


def box_points(bounds: dict[str, tuple[float, float]], n: int, seed: int) -> list[dict[str, float]]:
    """n points log-uniform over ``bounds`` (scrambled Sobol: spread over the box, reproducible)."""
    import warnings

    from scipy.stats import qmc

    with warnings.catch_warnings():  # balance needs a power of 2; n is what the caller asks for
        warnings.simplefilter("ignore", UserWarning)
        u = qmc.Sobol(len(bounds), scramble=True, seed=seed).random(n)
    return [{g: float(lo * (hi / lo) ** x) for (g, (lo, hi)), x in zip(bounds.items(), row)} for row in u]


def compass(center: dict[str, float], bounds: dict[str, tuple[float, float]], step: float) -> list[dict[str, float]]:
    """Each gain of ``center`` moved up, then down, by ``step`` of its log range, one gain at a time, clipped to
    ``bounds``: what a tuner tries around the best point so far."""
    moved = []
    for g, (lo, hi) in bounds.items():
        for sign in (1.0, -1.0):
            moved.append({**center, g: float(min(max(center[g] * (hi / lo) ** (sign * step), lo), hi))})
    return moved


def dominates(a, b) -> bool:
    return all(x <= y for x, y in zip(a, b)) and any(x < y for x, y in zip(a, b))


def front(points: list[tuple]) -> list[int]:
    """Indices of the non-dominated points (minimisation)."""
    return [i for i, p in enumerate(points) if not any(dominates(q, p) for j, q in enumerate(points) if j != i)]


def default_gains(scenario, gains, fmu_dir: Path) -> dict:
    """The hand-picked values of the free ``gains`` in ``scenario``: the scenario's, else the FMU's (0 = derived
    from L, resolved here so the defaults are numbers a front can be compared with)."""
    from controller.observer import levant_gains

    starts = parameter_starts(Path(fmu_dir) / "StaController.fmu")
    given = scenario.parameters.get("controller", {})
    values = {}
    for name in gains:
        value = float(given.get(name, starts[name]))
        if name[:3] in ("K1.", "K2.") and value == 0.0:
            dof = name[3:]
            L = float(given.get(f"L.{dof}", starts[f"L.{dof}"]))
            value = levant_gains(L)[name.startswith("K2.")]
        values[name] = value
    return values


def run_tuning(tuning: Tuning, out: str | Path, fmu_dir=None, workers=None, scheduler=None, serial=False,
               progress: bool = True, fmi=2, pool: Pool | None = None) -> Path:
    """Search to the trial budget (continuing what ``out`` holds), then evaluate the front and the
    defaults on the held-out draws and write the outputs; returns report.md. ``pool``, an open
    :class:`Pool`, runs the trials (the other pool options are then its own)."""
    import optuna

    from ..api import ensure_fmus
    from .campaign import check_parameters

    fmu_dir = ensure_fmus(fmu_dir, fmi)
    check_parameters(tuning.campaign, fmu_dir)
    check_gains(tuning, fmu_dir)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    identity = {"campaign": tuning.campaign.identity({}), "law": tuning.law, "gains": tuning.gains,
                "objectives": [o.name for o in tuning.objectives], "draws": tuning.draws,
                "held_out": tuning.held_out, "seed": tuning.seed}
    spec = out / "tuning.json"
    if spec.exists() and json.loads(spec.read_text()) != json.loads(json.dumps(identity)):
        raise TuneError(f"{out} holds a different tuning (its file changed); choose another --out")
    write_atomically(spec, json.dumps(identity, indent=1) + "\n")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=tuning.name, storage=f"sqlite:///{out / 'study.db'}",
                                directions=["minimize"] * len(tuning.objectives), load_if_exists=True,
                                sampler=optuna.samplers.NSGAIISampler(seed=tuning.seed))
    distributions = {n: optuna.distributions.FloatDistribution(lo, hi, log=lo > 0) for n, (lo, hi) in
                     tuning.gains.items()}
    draws = tuning.campaign.draws()
    tune_set, held = tuning.split()
    # a trial interrupted midway: ask for it again, with its gains
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.enqueue_trial(t.params, skip_if_exists=False)
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    done = len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
    if progress:
        print(f"[tune] {tuning.name}: {done} trials kept in {out / 'study.db'}, {max(0, tuning.trials - done)} to "
              f"run on {len(tune_set)} draws each", file=sys.stderr)
    # NSGA-II draws a generation's trials from the generations before it alone: they are asked together, their
    # runs go to the pool at once, and each is told, in order, when its runs are in. The same trials as asking
    # and telling one by one (the sampler's random stream is drawn in the same order), without the workers
    # waiting on each trial's last run
    population = getattr(study.sampler, "population_size", None) or 1
    with nullcontext(pool) if pool is not None else Pool(fmu_dir, workers, scheduler, serial) as pool:
        while done < tuning.trials:
            batch = [study.ask(distributions) for _ in range(min(tuning.trials - done, population - done % population))]

            def tell(k: int, values: list, rows: list, batch=batch) -> None:
                nonlocal done
                study.tell(batch[k], values)
                done += 1
                if progress:
                    shown = ", ".join(f"{o.name} {v:.4g}" for o, v in zip(tuning.objectives, values))
                    print(f"[tune] trial {batch[k].number} ({done}/{tuning.trials}): {shown}", file=sys.stderr)

            evaluate(tuning, pool, [(t.params, tune_set) for t in batch], draws, tell)
        complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        pareto = [complete[i] for i in front([tuple(t.values) for t in complete])]
        defaults = default_gains(tuning.campaign.scenario, tuning.gains, fmu_dir)
        (base_tune, _), (base_held, _), *on_held = evaluate(
            tuning, pool, [(defaults, tune_set), (defaults, held)] + [(t.params, held) for t in pareto], draws)
        held_values = [values for values, _ in on_held]
    return write_outputs(tuning, out, complete, pareto, held_values, defaults, base_tune, base_held)


# -- outputs ---------------------------------------------------------------------------------------------
def choose(pareto_tune: list[list[float]], base: list[float]) -> int:
    """The best.toml rule: among the front points no worse than the defaults in any objective, the one
    with the smallest sum of its objectives relative to the defaults'; if none, the smallest sum. (Over any
    points, not the front alone, it picks the same: a point that dominates another has the smaller sum.)"""
    def score(v):
        return sum(x / b if b > 0 and math.isfinite(b) else x for x, b in zip(v, base))

    candidates = [i for i, v in enumerate(pareto_tune) if all(x <= b for x, b in zip(v, base))]
    return min(candidates or range(len(pareto_tune)), key=lambda i: score(pareto_tune[i]))


def write_outputs(tuning, out: Path, complete, pareto, held_values, defaults, base_tune, base_held) -> Path:
    from ..plots import pareto_figure
    from ..scenario import Scenario

    names = [o.name for o in tuning.objectives]
    gains = list(tuning.gains)
    header = ["point", "trial"] + gains + [f"tune {n}" for n in names] + [f"held-out {n}" for n in names]
    lines = [",".join(header)]
    rows = [("defaults", "", [defaults[g] for g in gains], base_tune, base_held)]
    rows += [(f"front{k}", str(t.number), [t.params[g] for g in gains], list(t.values), held_values[k])
             for k, t in enumerate(pareto)]
    for label, trial, g, tv, hv in rows:
        lines.append(",".join([label, trial] + [repr(float(x)) for x in list(g) + list(tv) + list(hv)]))
    write_atomically(out / "pareto.csv", "\n".join(lines) + "\n")
    folder = out / "front"
    folder.mkdir(exist_ok=True)
    base = tuning.campaign.scenario
    files = []
    for k, t in enumerate(pareto):
        params = {c: dict(v) for c, v in base.parameters.items()}
        params.setdefault("controller", {}).update(t.params)
        sc = Scenario(f"{tuning.name}_front{k}", f"{tuning.name}: front point {k} (trial {t.number})",
                      [tuning.law], base.stop_time, base.step_size, params, vehicle=base.vehicle)
        files.append(write_atomically(folder / f"front{k}.toml", dump_scenario(sc)))
    best = choose([list(t.values) for t in pareto], base_tune)
    write_atomically(out / "best.toml", files[best].read_text().replace(f"{tuning.name}_front{best}",
                                                                        f"{tuning.name}_best"))
    figure = pareto_figure([list(t.values) for t in complete], [list(t.values) for t in pareto], base_tune, names,
                           [unit(o.metric) for o in tuning.objectives], out / "pareto.png")
    report = [f"# Tuning {tuning.name}", "",
              f"{len(complete)} trials of {tuning.law} gains on {len(tuning.split()[0])} draws of "
              f"{tuning.campaign.source}; {len(pareto)} on the Pareto front; held-out draws: "
              f"{len(tuning.split()[1])}.", "",
              "| point | " + " | ".join(gains) + " | " + " | ".join(f"{n} tune / held-out" for n in names) + " |",
              "|" + "---|" * (1 + len(gains) + len(names))]
    for label, _, g, tv, hv in rows:
        cells = [f"{x:.4g}" for x in g] + [f"{a:.4g} / {b:.4g}" for a, b in zip(tv, hv)]
        report.append(f"| {label}{' (best)' if label == f'front{best}' else ''} | " + " | ".join(cells) + " |")
    better = [k for k, hv in enumerate(held_values) if all(x <= b for x, b in zip(hv, base_held))
              and any(x < b for x, b in zip(hv, base_held))]
    report += ["", f"On the held-out draws {len(better)} of {len(pareto)} front points are no worse than the "
               "defaults in every objective and better in at least one."
               + (f" The best of them by the rule below: front{best}." if better else ""), "",
               "best.toml: among the front points no worse than the defaults on the tuning draws, the one with "
               "the smallest sum of objectives relative to the defaults'.", "", f"![front]({figure.name})"]
    return write_atomically(out / "report.md", "\n".join(report) + "\n")
