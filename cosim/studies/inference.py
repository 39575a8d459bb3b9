"""The paper's unknowns inferred from its baselines, the observer tuned on them, its cells predicted out of sample.

The tank's baseline cells (PD, PID and BS in Tables 2 and 4: 16 measured-pose RMSE values) are evidence about
the pool's conditions and the baseline laws' gains; the observer laws' cells (RPD and RBS: 12 values, the
paper's contribution) are held out and predicted. Four stages, each durable (campaign stores and the tuning's
study), so a rerun resumes where the last one stopped:

1. **prior draws**: the pool's conditions (the tank file's) and the gains (the inference file's), drawn from the
   prior (scrambled Sobol), each run with every baseline law in scenarios 1-3;
2. **posterior**: approximate Bayesian computation through a surrogate. Per baseline cell a Gaussian process of
   log RMSE over the prior's unit cube is trained on the prior draws but the last ``check`` share, and checked on
   those: its error there, added to the tolerance, widens that cell's kernel. A large prior sample is weighed by
   a Gaussian kernel on the log-RMSE distance to the tank's baselines; the tolerance is the smallest of a fixed
   schedule whose effective sample size reaches ``ess_min``. Why a surrogate: a cell's log RMSE is a smooth
   function of a few of the unknowns, so a few hundred simulations learn it, where rejection in 16
   summaries needs tens of thousands and ABC-SMC's generations would be runs on the critical path;
3. **tuning**: the observer's two gains per DOF, shared by RPD and RBS, tuned on each draw as its authors tuned
   theirs on their pool's day: on every posterior (and prior-view) draw the same candidates (today's gains, then
   points spread over the file's box) and then rounds that move one gain at a time around that draw's best so
   far, ``auv-cosim tune``'s objectives and rule (``cosim/studies/tune.py``) judging each round and picking the
   draw's gains at the end. A pool day is known only to the posterior, and so are the gains a tuner found on it:
   the predictions carry that;
4. **prediction**: posterior draws (and, for the prior predictive, prior draws) run with every law, each draw
   with the observer gains tuned on it; the bands of the observer's cells are out-of-sample predictions.

Nothing here reads an observer law's tank value before stage 4 is done: :func:`observed` takes the baselines'.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.laws import ROBUST

from ..errors import CosimWarning
from ..paper import PAPER_RMSE
from ..scenario import read_toml
from .campaign import (
    CampaignError,
    Pool,
    Uncertain,
    _plain,
    acts_in,
    check_parameters,
    parse_parameters,
    run_campaign,
)
from .store import Store, write_atomically
from .tank import (
    DOF,
    RESAMPLES,
    TANK_FILE,
    Tank,
    _percentiles,
    cell_panels,
    load_tank,
    run_values,
    save_figure,
    summarize_tank,
    winner_lines,
)
from .tune import STATISTICS, Objective, aggregate, box_points, choose, compass, default_gains, front

INFERENCE_FILE = TANK_FILE.parent / "leonard_inference.toml"
KEYS = {"tank", "prior_draws", "check", "surrogate_draws", "ess_min", "tolerances", "posterior_draws",
        "prior_view", "seed", "parameters", "tuning", "envelope"}
TUNING_KEYS = {"scenario", "law", "trials", "refine", "objectives", "gains"}
NOISE = "plant.seed"  # the sensors' noise realisation: drawn, but not a condition a surrogate can learn
STAGES = 4


@dataclass
class ObserverTuning:
    scenario: str
    law: str
    trials: int  # candidate gain sets spread over the box, beside today's, each run on every draw
    objectives: list[Objective]
    gains: dict[str, tuple[float, float]]
    refine: tuple[float, ...] = ()  # a round per step: each gain moved up and down by that share of its log range


def gains_on(point, i: int) -> dict:
    """An observer point's gains on draw ``i``: a point is gains, or a list of gains, one per draw."""
    return point[i] if isinstance(point, list) else point


@dataclass
class Inference:
    tank: Tank
    gains: list[Uncertain]
    tuning: ObserverTuning
    prior_draws: int = 256
    check: float = 0.2
    surrogate_draws: int = 40000
    ess_min: float = 200.0
    tolerances: tuple = (2.0, 1.41, 1.0, 0.71, 0.5, 0.35, 0.25, 0.18, 0.125)
    posterior_draws: int = 64
    prior_view: int = 32
    seed: int = 0
    source: str = "<memory>"
    envelope: tuple = (32, 16)  # observer points and posterior draws of the bound (cosim/studies/envelope.py)

    @property
    def prior(self) -> list[Uncertain]:
        return self.tank.parameters + self.gains

    def _tank(self, name: str, scenarios: dict, samples: int) -> Tank:
        fixed = {c: dict(v) for c, v in self.tank.fixed.items()}
        return Tank(f"{self.tank.name}_{name}", scenarios, self.prior, fixed, samples, "sobol", self.seed,
                    self.tank.algorithm, self.tank.stop_time, self.tank.title, None, self.source)

    def prior_tank(self) -> Tank:
        """The baseline laws of every scenario, over the prior."""
        scenarios = {sc: [law for law in laws if law not in ROBUST] for sc, laws in self.tank.scenarios.items()}
        return self._tank("prior", {sc: laws for sc, laws in scenarios.items() if laws}, self.prior_draws)

    def view_tank(self, name: str, samples: int) -> Tank:
        """Every scenario and law (the observer's gains come with each draw)."""
        return self._tank(name, dict(self.tank.scenarios), samples)

    def grid(self, name: str, scenarios: dict, draws: list[dict], points: list) -> dict:
        """Campaigns of ``scenarios`` that run each of ``draws`` at every observer point of ``points`` (a point:
        gains, or a list of gains, one per draw): draw i at point k is sample k * len(draws) + i. The tuning's
        scenario also measures the tuning's objectives."""
        given = [{**d, **{f"controller.{g}": v for g, v in gains_on(p, i).items()}}
                 for p in points for i, d in enumerate(draws)]
        campaigns = self._tank(name, scenarios, len(given)).campaigns(given)
        if self.tuning.scenario in campaigns:
            tuned = campaigns[self.tuning.scenario]
            tuned.metrics = sorted(set(tuned.metrics) | {o.metric for o in self.tuning.objectives})
        return campaigns

    def predictions(self, posterior: list[dict], prior: list[dict], picks: list[dict]) -> dict:
        """Stage 4's campaigns: every scenario and law on the posterior draws and on the prior view's, each draw
        with the gains tuned on it (``picks``: the posterior draws' first, as the tuning ran them)."""
        n, scenarios = len(posterior), dict(self.tank.scenarios)
        return {"posterior": self.grid("posterior", scenarios, posterior, [picks[:n]]),
                "prior_view": self.grid("prior_view", scenarios, prior, [picks[n:]])}

    def held_out(self) -> list[list[str]]:
        return [[sc, law] for sc, laws in self.tank.scenarios.items() for law in laws if law in ROBUST]


def load_inference(path: str | Path = INFERENCE_FILE, samples: int | None = None) -> Inference:
    """Read and check an inference file (and the tank file it names) before anything runs."""
    path = Path(path)
    if not path.is_file():
        raise CampaignError(f"{path}: no such inference file")
    data = read_toml(path, KEYS, ("tank", "parameters", "tuning"), CampaignError)
    tank = load_tank(path.parent / data["tank"])
    gains = parse_parameters(path, data["parameters"])
    for p in gains:
        if not p.source.strip():
            raise CampaignError(f"{path}: parameters.{p.target}: a prior's range needs its source")
    clash = {p.target for p in gains} & {p.target for p in tank.parameters}
    if clash:
        raise CampaignError(f"{path}: parameters {sorted(clash)} are already drawn by {tank.source}")

    def whole(key, default, low=1):
        value = data.get(key, default) if key != "prior_draws" or samples is None else samples
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
            raise CampaignError(f"{path}: {key} = {value!r} must be a whole number >= {low}")
        return value

    check = data.get("check", 0.2)
    if not (isinstance(check, float) and 0.0 < check < 1.0):
        raise CampaignError(f"{path}: check = {check!r} must be a share between 0 and 1")
    tolerances = data.get("tolerances", list(Inference.tolerances))
    if not (isinstance(tolerances, list) and tolerances and all(isinstance(t, (int, float)) and t > 0
                                                                for t in tolerances)):
        raise CampaignError(f"{path}: tolerances = {tolerances!r} must be a list of positive numbers")
    spec = data["tuning"]
    if not isinstance(spec, dict) or "gains" not in spec:
        raise CampaignError(f"{path}: tuning must be a table with gains, of {sorted(TUNING_KEYS)}")
    if set(spec) - TUNING_KEYS:
        raise CampaignError(f"{path}: tuning: unknown {sorted(set(spec) - TUNING_KEYS)} (a tuning table has "
                            f"{', '.join(sorted(TUNING_KEYS))}; each draw is tuned on its own, so there are no tuning "
                            "draws to set)")
    objectives = []
    for text in spec.get("objectives", []):
        statistic, _, metric = str(text).partition(" ")
        if statistic not in STATISTICS or not metric:
            raise CampaignError(f"{path}: tuning.objectives: {text!r} must be '<{'|'.join(STATISTICS)}> <metric>'")
        objectives.append(Objective(metric, statistic))
    if not objectives:
        raise CampaignError(f"{path}: tuning.objectives must name at least one objective")
    bounds = {}
    for name, value in spec["gains"].items():
        if not (isinstance(value, list) and len(value) == 2 and 0 < value[0] < value[1]):
            raise CampaignError(f"{path}: tuning.gains.{name} = {value!r} must be [low, high] with 0 < low < high")
        bounds[name] = (float(value[0]), float(value[1]))
    if spec.get("scenario") not in tank.scenarios or spec.get("law") not in ROBUST:
        raise CampaignError(f"{path}: tuning: scenario = {spec.get('scenario')!r} must be one of the tank's and "
                            f"law = {spec.get('law')!r} one of {ROBUST}")
    trials = spec.get("trials", 24)
    if not (isinstance(trials, int) and not isinstance(trials, bool) and trials >= 1):
        raise CampaignError(f"{path}: tuning.trials = {trials!r} must be a whole number >= 1")
    refine = spec.get("refine", [])
    if not (isinstance(refine, list) and all(isinstance(r, (int, float)) and not isinstance(r, bool) and 0 < r <= 1
                                             for r in refine)):
        raise CampaignError(f"{path}: tuning.refine = {refine!r} must be a list of steps, each a share of a gain's log "
                            "range in (0, 1]")
    tuning = ObserverTuning(spec["scenario"], spec["law"], trials, objectives, bounds, tuple(float(r) for r in refine))
    inference = Inference(tank, gains, tuning, whole("prior_draws", 256, 4), check,
                          whole("surrogate_draws", 40000, 16), float(data.get("ess_min", 200.0)),
                          tuple(float(t) for t in tolerances), whole("posterior_draws", 64, 2),
                          whole("prior_view", 32, 2), whole("seed", 0, 0), str(path))
    envelope = data.get("envelope", {})
    if not (isinstance(envelope, dict) and set(envelope) <= {"points", "draws"}
            and all(isinstance(v, int) and not isinstance(v, bool) for v in envelope.values())):
        raise CampaignError(f"{path}: envelope = {envelope!r} must be a table of whole numbers points and draws")
    inference.envelope = (envelope.get("points", Inference.envelope[0]), envelope.get("draws", Inference.envelope[1]))
    if not (inference.envelope[0] >= 1 and 2 <= inference.envelope[1] <= inference.posterior_draws):
        raise CampaignError(f"{path}: envelope: points = {inference.envelope[0]} must be at least 1 and draws = "
                            f"{inference.envelope[1]} between 2 and posterior_draws = {inference.posterior_draws}")
    inference.prior_tank().campaigns()  # every scenario and law checked now
    return inference


def tank_of(path: str | Path) -> Path | None:
    """The tank file an inference file names; None when ``path`` is a tank file itself."""
    from ..scenario import tomllib

    path = Path(path)
    try:
        name = tomllib.loads(path.read_text()).get("tank")
    except (OSError, tomllib.TOMLDecodeError):
        return None  # load_tank says what is wrong with it
    return path.parent / name if isinstance(name, str) else None


# -- the ABC step: weights, their effective size, the tolerance schedule --------------------------------
def abc_weights(simulated: np.ndarray, observed: np.ndarray, tolerance: float, spread=0.0) -> np.ndarray:
    """Gaussian-kernel ABC weights of the simulated summaries (n x k) against the observed (k): exp(-d^2 / 2),
    with d^2 the sum over summaries of the squared difference over tolerance^2 + spread^2 (``spread``: a
    summary's own error, the surrogate's, per summary). An infinite tolerance weighs every draw alike."""
    scale = np.asarray(tolerance, dtype=float) ** 2 + np.asarray(spread, dtype=float) ** 2
    d2 = (((np.asarray(simulated, dtype=float) - np.asarray(observed, dtype=float)) ** 2) / scale).sum(axis=-1)
    return np.exp(-0.5 * (d2 - d2.min()))  # relative to the best draw: the kernel's constant cancels


def effective_sample_size(weights: np.ndarray) -> float:
    """Kish's (sum w)^2 / sum w^2: how many equally weighted draws the weighted ones are worth."""
    w = np.asarray(weights, dtype=float)
    return float(w.sum() ** 2 / (w ** 2).sum())


def schedule(simulated, observed, spread, tolerances, ess_min: float) -> tuple[float, np.ndarray, float]:
    """(tolerance, weights, ESS) at the smallest tolerance of the schedule whose ESS reaches ``ess_min``, or at
    the widest when none does: fixed before any weight is seen."""
    chosen = None
    for tolerance in sorted(tolerances, reverse=True):
        w = abc_weights(simulated, observed, tolerance, spread)
        ess = effective_sample_size(w)
        if chosen is not None and ess < ess_min:
            break
        chosen = (float(tolerance), w, ess)
    return chosen


def resample(weights: np.ndarray, n: int, seed: int) -> np.ndarray:
    """n indices drawn in proportion to ``weights`` (systematic resampling: one uniform, n even steps)."""
    cdf = np.cumsum(weights) / np.sum(weights)
    steps = (np.random.default_rng(seed).random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, steps), len(cdf) - 1)


def weighted_percentiles(x: np.ndarray, weights: np.ndarray, q=(5, 50, 95)) -> dict:
    order = np.argsort(x)
    cdf = np.cumsum(weights[order]) / np.sum(weights)
    return {f"p{p}": float(x[order][min(np.searchsorted(cdf, p / 100.0), len(x) - 1)]) for p in q}


# -- the evidence ----------------------------------------------------------------------------------------
def baseline_cells(scenarios: dict) -> list[tuple[str, str, str]]:
    """The (scenario, law, DOF) of the tank's baseline cells that the scenarios run: the evidence."""
    return [(sc, law, d) for sc, laws in PAPER_RMSE.items() for law in laws
            if law not in ROBUST and law in scenarios.get(sc, ()) for d in DOF]


def observed(cells) -> np.ndarray:
    """log of the tank's values of baseline cells; an observer law's value is refused, so none can leak in."""
    if any(law in ROBUST for _, law, _ in cells):
        raise ValueError("the observer laws' tank values are held out: they are predicted, never evidence")
    return np.log([PAPER_RMSE[sc][law][DOF.index(d)] for sc, law, d in cells])


def features(prior: list[Uncertain], u: np.ndarray, scenarios) -> np.ndarray:
    """The surrogate's inputs: each unknown's position in its prior (0 to 1; a choice by its index), leaving out
    the noise realisation and what acts only in a scenario without baseline runs (``scenarios``: those with):
    it moves no cell the surrogate learns, and the posterior keeps its prior. A law's own unknown (``@<law>``)
    stays when that law has baseline runs."""
    acting = {*scenarios, *(law for laws in scenarios.values() for law in laws)}
    cols = []
    for j, p in enumerate(prior):
        if p.target == NOISE or not acts_in(p.target, *acting):
            continue
        if p.distribution == "choice":
            k = len(p.values)
            cols.append(np.minimum((u[:, j] * k).astype(int), k - 1) / max(k - 1, 1))
        else:
            cols.append(u[:, j])
    return np.column_stack(cols)


def prior_table(inference: Inference, out: Path) -> tuple[np.ndarray, np.ndarray, list]:
    """(unit draws, log RMSE per baseline cell, cells) of the prior draws whose every baseline run finished."""
    tank = inference.prior_tank()
    cells = baseline_cells(tank.scenarios)
    values: dict = {}
    for sc in tank.scenarios:
        with Store(out / sc) as store:
            for row in store.rows(tank.samples):
                for d in DOF:
                    x = row.get(f"rmse_measured.{d}") if row["status"] == "ok" else None
                    if x is not None and math.isfinite(float(x)) and float(x) > 0:
                        values.setdefault((sc, row["law"], d), {})[row["sample"]] = math.log(float(x))
    samples = [s for s in range(tank.samples) if all(s in values.get(c, {}) for c in cells)]
    u = next(iter(tank.campaigns().values())).unit_draws(tank.samples)[samples]
    return u, np.array([[values[c][s] for c in cells] for s in samples]), cells


@dataclass
class Surrogate:
    """One Gaussian process per cell, with its error on the draws kept out of its training."""

    models: list
    error: np.ndarray  # RMS of (predicted - simulated) log RMSE on the check draws, per cell
    r2: np.ndarray
    trained: int
    checked: int

    def predict(self, x: np.ndarray) -> np.ndarray:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):  # as fit_cell: the same numbers on any machine
            return np.column_stack([m.predict(x) for m in self.models])


def fit_cell(x: np.ndarray, y: np.ndarray, trained: int, seed: int) -> tuple:
    """One cell's Gaussian process of log RMSE, trained on the first ``trained`` draws and checked on the rest:
    (model, RMS error, R^2). On one BLAS thread: the fit is then the same on any machine, in the client or in
    a worker (the thread count changes the order of a sum, and so the optimiser's path), and a Cholesky of a
    few hundred rows is faster on one thread than on two, by 80 times when another process holds a core."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
    from threadpoolctl import threadpool_limits

    kernel = ConstantKernel(1.0, (1e-2, 1e2)) * RBF(np.ones(x.shape[1]), (0.05, 100.0)) + \
        WhiteKernel(0.05, (1e-5, 1.0))
    gp = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=0, random_state=seed)
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # a length scale at its bound: an input the cell ignores
        gp.fit(x[:trained], y[:trained])
        residual = gp.predict(x[trained:]) - y[trained:]
    spread = float(np.var(y[trained:]))
    mse = float(np.mean(residual ** 2))
    return gp, math.sqrt(mse), 1.0 - mse / spread if spread > 0 else math.nan


def fit_surrogate(x: np.ndarray, y: np.ndarray, check: float, seed: int, pool: Pool | None = None) -> Surrogate:
    """Train on all but the last ``check`` share of the draws, check on those (fresh to the surrogate); one
    cell a task on ``pool``'s workers when given."""
    n_check = max(1, round(check * len(x)))
    if len(x) - n_check < 2:
        raise CampaignError(f"{len(x)} finished prior draws leave too few to train a surrogate on")
    tasks = [(x, y[:, k], len(x) - n_check, seed) for k in range(y.shape[1])]
    fits = pool.map(fit_cell, tasks) if pool is not None else [fit_cell(*t) for t in tasks]
    models, errors, r2 = zip(*fits)
    return Surrogate(list(models), np.array(errors), np.array(r2), len(x) - n_check, n_check)


def infer(inference: Inference, out: Path, pool: Pool | None = None) -> dict:
    """Stage 2: the posterior over the prior's unknowns from the baselines' cells (kept in posterior.json, and
    taken from there while the prior draws and the file are what they were); the surrogate's cells are fitted
    on ``pool``'s workers when given."""
    from scipy.stats import qmc

    u, y, cells = prior_table(inference, out / "prior")
    settings = {"check": inference.check, "surrogate_draws": inference.surrogate_draws, "ess_min": inference.ess_min,
                "tolerances": list(inference.tolerances), "posterior_draws": inference.posterior_draws,
                "seed": inference.seed, "prior": [p.spec() for p in inference.prior], "cells": cells,
                "observed": observed(cells).tolist()}
    key = hashlib.sha256(json.dumps([settings, u.tolist(), y.tolist()]).encode()).hexdigest()
    path = out / "posterior.json"
    if path.exists():
        held = json.loads(path.read_text())
        if held.get("key") == key:
            return held
    scenarios = inference.prior_tank().scenarios
    surrogate = fit_surrogate(features(inference.prior, u, scenarios), y, inference.check, inference.seed, pool)
    with warnings.catch_warnings():  # balance needs a power of 2; the file's count is what it asks for
        warnings.simplefilter("ignore", UserWarning)
        points = qmc.Sobol(len(inference.prior), scramble=True, seed=inference.seed + 1).random(
            inference.surrogate_draws)
    predicted = surrogate.predict(features(inference.prior, points, scenarios))
    tolerance, w, ess = schedule(predicted, observed(cells), surrogate.error, inference.tolerances,
                                 inference.ess_min)
    picks = resample(w, inference.posterior_draws, inference.seed)
    draws = [{p.target: _plain(p.quantile(float(points[i, j]))) for j, p in enumerate(inference.prior)}
             for i in picks]
    marginals = {}
    for j, p in enumerate(inference.prior):
        if p.target == NOISE:
            continue
        values = np.array([float(p.quantile(float(v))) for v in points[:, j]])
        marginals[p.target] = {"prior": weighted_percentiles(values, np.ones_like(w)),
                               "posterior": weighted_percentiles(values, w),
                               "range": [float(p.quantile(0.0)), float(p.quantile(1.0 - 1e-12))],
                               "log": p.distribution == "loguniform"}
    fit = predicted[np.argmax(w)]
    result = {"key": key, "ess": ess, "tolerance": tolerance, "draws": draws, "distinct": int(len(set(picks))),
              "marginals": marginals, "prior_runs": int(len(u)),
              "surrogate": {"trained": surrogate.trained, "checked": surrogate.checked,
                            "cells": [{"scenario": sc, "law": law, "dof": d, "error": float(e), "r2": float(r)}
                                      for (sc, law, d), e, r in zip(cells, surrogate.error, surrogate.r2)]},
              "best_fit": [{"scenario": sc, "law": law, "dof": d, "predicted": float(math.exp(v))}
                           for (sc, law, d), v in zip(cells, fit)]}
    write_atomically(path, json.dumps(result, indent=1) + "\n")
    return result


# -- the observer's tuning, one pool day at a time ------------------------------------------------------
RULE = ("on each draw, among the candidates no worse than today's gains in every objective, the smallest sum of "
        "objectives relative to today's; if none is, the smallest sum (auv-cosim tune's rule, "
        "cosim.studies.tune.choose)")


def tuning_points(inference: Inference, fmu_dir: Path) -> list[dict]:
    """The candidates: today's gains (the tuning scenario's, else the FMU's Levant values) first, then the
    file's ``trials`` points spread over its log box."""
    spec = inference.tuning
    scenario = inference._tank("observer", {spec.scenario: [spec.law]}, 1).campaigns()[spec.scenario].scenario
    return [default_gains(scenario, spec.gains, fmu_dir)] + box_points(spec.gains, spec.trials, inference.seed + 3)


def tune_per_draw(inference: Inference, rounds: list[tuple[Path, list]], n_draws: int) -> dict:
    """The rule applied to each draw's own runs of every round so far (``rounds``: each round's store, of
    :meth:`Inference.grid`, and its points; today's gains are the first round's first point): per draw the pick,
    whether a candidate was no worse than today's in every objective, and how many candidates were on that
    draw's front."""
    spec = inference.tuning
    scores, gains = [[] for _ in range(n_draws)], [[] for _ in range(n_draws)]
    for folder, points in rounds:
        with Store(folder) as store:
            rows = {row["sample"]: row for row in store.rows(len(points) * n_draws)}
        for i in range(n_draws):
            for k, point in enumerate(points):
                run = [rows[k * n_draws + i]] if k * n_draws + i in rows else []
                scores[i].append([aggregate(run, o) for o in spec.objectives])
                gains[i].append(gains_on(point, i))
    picks = []
    for i in range(n_draws):
        today, candidates = scores[i][0], scores[i][1:]
        k = choose(candidates, today)
        picks.append({"candidate": k + 1, "gains": gains[i][k + 1], "objectives": candidates[k],
                      "accepted": all(x <= b for x, b in zip(candidates[k], today)),
                      "front": len(front([tuple(c) for c in candidates]))})
    return {"points": rounds[0][1], "refined": [points for _, points in rounds[1:]], "today": dict(rounds[0][1][0]),
            "picks": picks}


def refine_points(inference: Inference, picks: list[dict], step: float) -> list[list[dict]]:
    """One round around each draw's pick so far: a point per move (:func:`cosim.studies.tune.compass`), each a list
    of per-draw gains."""
    moves = [compass(p["gains"], inference.tuning.gains, step) for p in picks]
    return [[m[j] for m in moves] for j in range(len(moves[0]))]


def observer_summary(inference: Inference, tuning: dict, n_posterior: int) -> dict:
    """tank.json's ``observer_gains``: the gains that ran (per posterior draw, and their percentiles), today's,
    the objectives, the rule and the command."""
    spec = inference.tuning
    picks = tuning["picks"][:n_posterior]
    names = list(spec.gains)
    return {"gains": {g: _percentiles([p["gains"][g] for p in picks]) for g in names},
            "per_draw": [p["gains"] for p in picks], "prior_view_per_draw": [p["gains"] for p in
                                                                            tuning["picks"][n_posterior:]],
            "today": tuning["today"], "accepted": sum(p["accepted"] for p in picks) / len(picks),
            "front_median": float(np.median([p["front"] for p in picks])),
            "command": "auv-cosim paper --tank (stage 3: a campaign per round, tuning/"
                       f"{spec.scenario} then tuning/{spec.scenario}_refine<k>; the rule of auv-cosim tune picks "
                       "per draw, tuning/tuning.json)",
            "scenario": spec.scenario, "law": spec.law, "objectives": [o.name for o in spec.objectives],
            "candidates": len(tuning["points"]) + sum(len(r) for r in tuning["refined"]), "draws": len(picks),
            "spread": len(tuning["points"]) - 1, "refine": list(spec.refine), "rule": RULE}


# -- the whole run ---------------------------------------------------------------------------------------
class _Stages:
    def __init__(self, enabled: bool):
        self.enabled, self.times = enabled, {}
        self.start = time.perf_counter()

    def begin(self, k: int, name: str, what: str) -> None:
        self.name, self.t0 = name, time.perf_counter()
        if self.enabled:
            print(f"[inference] stage {k}/{STAGES} {name}: {what}", file=sys.stderr, flush=True)

    def end(self, what: str) -> None:
        self.times[self.name] = round(time.perf_counter() - self.t0, 1)
        if self.enabled:
            print(f"[inference] {self.name} done in {self.times[self.name]:.0f} s: {what}", file=sys.stderr,
                  flush=True)


def run_inference(inference: Inference, out: str | Path, fmu_dir=None, workers: int | None = None,
                  scheduler: str | None = None, serial: bool = False, progress: bool = True, fmi=2) -> Path:
    """Run (or resume) the four stages into ``out``; returns the path of ``tank.json``."""
    from ..api import ensure_fmus

    out = Path(out)
    fmu_dir = ensure_fmus(fmu_dir, fmi)
    prior = inference.prior_tank()
    for campaign in prior.campaigns().values():
        check_parameters(campaign, fmu_dir)
    stages = _Stages(progress)
    with Pool(fmu_dir, workers, scheduler, serial) as pool, warnings.catch_warnings():
        # the tuning searches below Levant's condition on purpose (it is sufficient, not necessary), and the
        # prediction runs what it picked: a warning per run would bury the progress lines
        warnings.filterwarnings("ignore", message=".*convergence is not guaranteed", category=CosimWarning)
        campaigns = prior.campaigns()
        stages.begin(1, "prior draws", f"{prior.samples} draws x {sum(len(c.laws) for c in campaigns.values())} "
                     "baseline runs")
        for name, campaign in campaigns.items():
            run_campaign(campaign, out / "prior" / name, fmu_dir=fmu_dir, progress=progress, pool=pool)
        stages.end(f"stores in {out / 'prior'}")
        stages.begin(2, "posterior", f"surrogate ABC on the {len(baseline_cells(prior.scenarios))} baseline cells")
        posterior = infer(inference, out, pool)
        stages.end(f"tolerance {posterior['tolerance']:g}, ESS {posterior['ess']:.0f} of "
                   f"{inference.surrogate_draws}, {posterior['distinct']} distinct of "
                   f"{inference.posterior_draws} resampled draws")
        spec = inference.tuning
        views = {"posterior": posterior["draws"],
                 "prior_view": prior.campaigns()[next(iter(prior.scenarios))].draws(inference.prior_view)}
        days = views["posterior"] + views["prior_view"]
        points = tuning_points(inference, fmu_dir)
        stages.begin(3, "tuning", f"today's {spec.law} observer gains and {spec.trials} candidates of "
                     f"{', '.join(spec.gains)}, then {len(spec.refine)} rounds of one gain at a time, on each of "
                     f"{len(views['posterior'])} posterior and {len(views['prior_view'])} prior draws of "
                     f"{spec.scenario}, each draw tuned on its own")
        rounds, tuning = [], {}
        for r, step in enumerate((None, *spec.refine)):
            if step is not None:  # a round around each draw's pick so far
                points = refine_points(inference, tuning["picks"], step)
            suffix = f"_refine{r}" if r else ""
            grid = inference.grid(f"tuning{suffix}", {spec.scenario: [spec.law]}, days, points)[spec.scenario]
            folder = out / "tuning" / f"{spec.scenario}{suffix}"
            run_campaign(grid, folder, fmu_dir=fmu_dir, progress=progress, pool=pool)
            rounds.append((folder, points))
            tuning = tune_per_draw(inference, rounds, len(days))
        write_atomically(out / "tuning" / "tuning.json", json.dumps(tuning, indent=1) + "\n")
        observer = observer_summary(inference, tuning, len(views["posterior"]))
        stages.end(f"{observer['accepted']:.0%} of the posterior draws with a candidate no worse than today's; "
                   + ", ".join(f"{g} {b['p50']:.3g} [{b['p5']:.3g}, {b['p95']:.3g}]"
                               for g, b in observer["gains"].items()))
        stages.begin(4, "prediction", f"{len(views['posterior'])} posterior and {inference.prior_view} prior "
                     "draws, every scenario and law, each draw with the observer gains tuned on it")
        picked = [p["gains"] for p in tuning["picks"]]
        for folder, view in inference.predictions(views["posterior"], views["prior_view"], picked).items():
            for name, campaign in view.items():
                if folder == "prior_view" and (out / "prior" / name).is_dir():
                    _reuse(out / "prior" / name, campaign, out / folder / name, fmu_dir)
                run_campaign(campaign, out / folder / name, fmu_dir=fmu_dir, progress=progress, pool=pool)
        stages.end(f"runs in {out / 'posterior'} and {out / 'prior_view'}")
    return write_inference_report(inference, out, posterior, observer, stages.times)


def _reuse(prior: Path, campaign, folder: Path, fmu_dir: Path) -> None:
    """Copy into a prior view's store the baseline runs stage 1 made of the same draws: the same runs (the
    observer's gains, all the view adds, act in RPD and RBS only), so they are not made twice."""
    from .campaign import fmu_guids

    with Store(prior) as source:
        rows = [r for r in source.rows(campaign.samples) if r["status"] == "ok" and r["law"] in campaign.laws]
    with Store(folder, campaign.identity(fmu_guids(fmu_dir))) as store:
        held = {(r["sample"], r["law"]) for r in store.rows()}
        for row in rows:
            if (row["sample"], row["law"]) not in held:
                store.add(row)


def write_inference_report(inference: Inference, out: Path, posterior: dict, observer: dict,
                           times: dict | None = None) -> Path:
    """tank.json (binding keys), tank.md and the three figures."""
    prior_view = inference.view_tank("prior_view", inference.prior_view)
    post_view = inference.view_tank("posterior", len(posterior["draws"]))
    prior_s = summarize_tank(prior_view, out / "prior_view")
    post_s = summarize_tank(post_view, out / "posterior")
    held = inference.held_out()
    public = {k: v for k, v in prior_s.items() if not k.startswith("_")}
    public["posterior"] = {sc: {law: v["rmse_measured"] for law, v in laws.items()}
                           for sc, laws in post_s.items() if sc in inference.tank.scenarios}
    gains = {p.target for p in inference.gains}
    public.update(ess=posterior["ess"], held_out=held, claims_posterior=post_s["claims"], observer_gains=observer,
                  gains_posterior={t.split(".", 1)[1]: m["posterior"] for t, m in posterior["marginals"].items()
                                   if t in gains},
                  conditions_posterior={t: m["posterior"] for t, m in posterior["marginals"].items()
                                        if t not in gains},
                  abc={k: posterior[k] for k in ("tolerance", "distinct", "prior_runs", "surrogate", "best_fit")}
                  | {"surrogate_draws": inference.surrogate_draws, "posterior_draws": len(posterior["draws"])},
                  stage_s=times or {})
    cells = compare(prior_s, post_s, held)
    public["cover_bootstrap"] = cover_bootstrap(post_view, out / "posterior", cells)
    path = write_atomically(out / "tank.json", json.dumps(public, indent=2) + "\n")
    figures = [cells_figure(cells, out / "figures" / "inference_cells.png"),
               marginals_figure(posterior["marginals"], out / "figures" / "inference_parameters.png"),
               tuning_figure(json.loads((out / "tuning" / "tuning.json").read_text()), inference.tuning.gains,
                             len(posterior["draws"]), out / "figures" / "inference_tuning.png")]
    write_atomically(out / "tank.md", "\n".join(report_lines(inference, public, cells, prior_s, post_s, posterior,
                                                             figures, out)) + "\n")
    return path


def compare(prior_s: dict, post_s: dict, held: list) -> list[dict]:
    """Per cell of the tables: the prior and posterior bands, the tank's value, whether it is held out."""
    prior_cells = {(c["scenario"], c["law"], c["dof"]): c for c in prior_s["_cells"]}
    rows = []
    for c in post_s["_cells"]:
        p = prior_cells.get((c["scenario"], c["law"], c["dof"]))
        rows.append({"scenario": c["scenario"], "law": c["law"], "dof": c["dof"], "tank": c["tank"],
                     "posterior": c["measured"], "inside": c["inside"], "ratio": c["ratio"],
                     "drivers": c["drivers"], "prior": p["measured"] if p else None,
                     "inside_prior": p["inside"] if p else None,
                     "held_out": [c["scenario"], c["law"]] in held})
    return rows


def cover_counts(x: np.ndarray, tank: np.ndarray, held: np.ndarray, resamples: int = RESAMPLES,
                 seed: int = 0) -> dict:
    """How firm the cover counts are: the draws (the columns of ``x``, one row per cell) resampled with
    replacement, one resample for every cell as the draws are paired, and the cells whose 5-95 % band holds
    ``tank`` counted again; the counts' 5, 50 and 95 % points, of the ``held`` cells and of the others."""
    rng = np.random.default_rng(seed)
    counts = []
    for _ in range(resamples):
        picked = x[:, rng.integers(0, x.shape[1], x.shape[1])]
        lo, hi = np.nanpercentile(picked, (5, 95), axis=1)
        inside = (lo <= tank) & (tank <= hi)
        counts.append((inside[held].sum(), inside[~held].sum()))
    counts = np.array(counts)
    return {name: _percentiles(counts[:, k]) for k, name in enumerate(("held_out", "in_sample"))}


def cover_bootstrap(view: Tank, folder: Path, cells: list[dict]) -> dict:
    """:func:`cover_counts` of the report's cells over the draws run in ``folder``."""
    values = run_values(folder, view)[0]
    runs = [values[(c["scenario"], c["law"], f"rmse_measured.{c['dof']}")] for c in cells]
    samples = sorted(set().union(*runs))
    x = np.array([[r.get(s, np.nan) for s in samples] for r in runs])
    return cover_counts(x, np.array([c["tank"] for c in cells]), np.array([c["held_out"] for c in cells]))


def _band(b: dict, digits: int) -> str:
    return f"{b['p50']:.{digits}f} [{b['p5']:.{digits}f}, {b['p95']:.{digits}f}]"


def _firm(b: dict) -> str:
    return f"the posterior draws resampled: {b['p50']:g} [{b['p5']:g}, {b['p95']:g}]"


def report_lines(inference, public, cells, prior_s, post_s, posterior, figures, out) -> list[str]:
    held = [c for c in cells if c["held_out"]]
    base = [c for c in cells if not c["held_out"]]
    same = sum(w["paper"] == w["ours"] for w in post_s["_winners"])
    boot = public["cover_bootstrap"]
    lines = [f"# {inference.tank.title or inference.tank.name}: inferred from the baselines", "",
             f"Prior: {len(inference.prior)} unknowns ({len(inference.tank.parameters)} pool conditions of "
             f"`{inference.tank.source}`, {len(inference.gains)} baseline gains of `{inference.source}`); "
             f"{posterior['prior_runs']} prior draws with every baseline run finished.",
             f"Posterior: surrogate ABC, tolerance {posterior['tolerance']:g} (log RMSE), ESS "
             f"**{posterior['ess']:.1f}** of {inference.surrogate_draws} weighed points; {len(posterior['draws'])} "
             f"draws resampled ({posterior['distinct']} distinct) and run with every law.", "",
             f"Held out (the observer's cells, predicted): the tank inside the posterior predictive 5-95 % band in "
             f"**{sum(c['inside'] for c in held)} of {len(held)}** (prior: "
             f"{sum(bool(c['inside_prior']) for c in held)} of {len(held)}; {_firm(boot['held_out'])}).",
             f"In sample (the baselines, the evidence): **{sum(c['inside'] for c in base)} of {len(base)}** (prior: "
             f"{sum(bool(c['inside_prior']) for c in base)} of {len(base)}; {_firm(boot['in_sample'])}).",
             f"The paper's lowest-RMSE law by posterior medians: **{same} of {len(post_s['_winners'])}**.", "",
             "| scenario | law | DOF | tank | prior: median [5 %, 95 %] | posterior: median [5 %, 95 %] | inside "
             "| posterior median / tank | what moves it (Spearman rho over the posterior draws) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in cells:
        digits = 4 if c["dof"] == "z" else 3
        prior = _band(c["prior"], digits) if c["prior"] else "–"
        lines.append(f"| {c['scenario']} | {c['law']}{' (held out)' if c['held_out'] else ''} | {c['dof']} | "
                     f"{c['tank']:.{digits}f} | {prior} | {_band(c['posterior'], digits)} | "
                     f"{'yes' if c['inside'] else '**no**'} | {c['ratio']:.2f} | "
                     + (", ".join(f"{p.split('.', 1)[1]} {rho:+.2f}" for p, rho in c["drivers"][:3]) or "–") + " |")
    lines += ["", "The paper's claims under the prior and the posterior (share of paired draws; 95 % bootstrap "
              "interval):", "", "| claim | prior p [95 %] | posterior p [95 %] |", "|---|---|---|"]
    prior_claims = {c["claim"]: c for c in prior_s["claims"]}
    for c in post_s["claims"]:
        p = prior_claims.get(c["claim"])
        shown = f"{p['p']:.2f} [{p['ci'][0]:.2f}, {p['ci'][1]:.2f}]" if p else "–"
        lines.append(f"| {c['claim']} | {shown} | {c['p']:.2f} [{c['ci'][0]:.2f}, {c['ci'][1]:.2f}] |")
    lines += ["", "Lowest median RMSE (measured, posterior) per scenario and DOF:", ""]
    lines += winner_lines(post_s["_winners"])
    lines += ["", "Unknowns: prior and posterior (5 %, 50 %, 95 %):", "",
              "| unknown | prior range | prior [5 %, 50 %, 95 %] | posterior [5 %, 50 %, 95 %] |", "|---|---|---|---|"]
    for t, m in posterior["marginals"].items():
        pr, po = m["prior"], m["posterior"]
        lines.append(f"| {t} | {m['range'][0]:.4g} – {m['range'][1]:.4g} | {pr['p5']:.4g}, {pr['p50']:.4g}, "
                     f"{pr['p95']:.4g} | {po['p5']:.4g}, {po['p50']:.4g}, {po['p95']:.4g} |")
    lines += ["", "Surrogate check on the prior draws kept out of its training (RMS error of log RMSE; R^2):", "",
              "| cell | error | R^2 |", "|---|---|---|"]
    lines += [f"| {c['scenario']} {c['law']} {c['dof']} | {c['error']:.3f} | {c['r2']:.2f} |"
              for c in posterior["surrogate"]["cells"]]
    og = public["observer_gains"]
    steps = ", ".join(f"{r:g}" for r in og["refine"])
    rounds = f", then {len(og['refine'])} rounds that move one gain at a time (steps {steps} of its log range)" \
        if og["refine"] else ""
    lines += ["", f"Observer tuning, each draw on its own: {og['law']} on {og['scenario']}, today's gains and "
              f"{og['spread']} spread candidates{rounds}: {og['candidates'] - 1} candidates on each of the "
              f"{og['draws']} posterior draws (and the prior view's); objectives {', '.join(og['objectives'])}; "
              f"rule: {og['rule']}. On "
              f"{og['accepted']:.0%} of the posterior draws a candidate was no worse than today's in every "
              f"objective; a draw's front held {og['front_median']:g} candidates (median). Picked, median [5 %, "
              "95 %] over the posterior draws: " + ", ".join(f"{k} = {_band(v, 3)}" for k, v in og["gains"].items())
              + "; today's: " + ", ".join(f"{k} = {v:.4g}" for k, v in og["today"].items()) + ".", "",
              f"Stage times (this invocation, s): {public['stage_s']}.", ""]
    lines += [f"![{f.stem}]({f.relative_to(out)})" for f in figures]
    return lines


def cells_figure(cells: list[dict], path: Path) -> Path:
    """Per cell the prior band, the posterior band and the tank's value, held-out cells shaded."""
    def draw(ax, i, c):
        if c["held_out"]:
            ax.axhspan(i - 0.5, i + 0.5, color="gold", alpha=0.18, lw=0)
        if c["prior"]:
            ax.plot([c["prior"]["p5"], c["prior"]["p95"]], [i - 0.2] * 2, color="0.6", lw=2)
        b = c["posterior"]
        ax.plot([b["p5"], b["p95"]], [i + 0.05] * 2, color="tab:blue" if c["inside"] else "tab:red", lw=4)
        ax.plot(b["p50"], i + 0.05, "o", color="white", mec="black", ms=5)
        ax.plot(c["tank"], i, "kx", ms=8, mew=2)

    fig, axes = cell_panels(cells, (11, 7.6), draw,
                            lambda c: f"{c['scenario'].split('_')[0]} {c['law']}{' *' if c['held_out'] else ''}",
                            "RMSE {dof}, measured pose ({unit})")
    axes[0].plot([], [], color="0.6", lw=2, label="prior predictive 5-95 %")
    axes[0].plot([], [], color="tab:blue", lw=4, label="posterior predictive 5-95 % (tank inside)")
    axes[0].plot([], [], color="tab:red", lw=4, label="posterior predictive 5-95 % (tank outside)")
    axes[0].plot([], [], "kx", mew=2, label="the tank (paper)")
    axes[0].fill_between([], [], color="gold", alpha=0.3, label="held out (*): the observer's cells")
    fig.legend(loc="lower center", ncol=3, fontsize=8, frameon=False)
    held = [c for c in cells if c["held_out"]]
    base = [c for c in cells if not c["held_out"]]
    fig.suptitle(f"Tank inside the posterior band: held out {sum(c['inside'] for c in held)} of {len(held)}, "
                 f"in sample {sum(c['inside'] for c in base)} of {len(base)}", fontsize=10)
    return save_figure(fig, path, 0.07)


def marginals_figure(marginals: dict, path: Path) -> Path:
    """Each unknown's posterior 5-95 % and median beside its prior, on the prior's range (log where the prior
    is log-uniform), the range's ends printed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(marginals)
    fig, ax = plt.subplots(figsize=(9, 0.36 * len(names) + 1.4))
    for i, name in enumerate(names):
        m = marginals[name]
        lo, hi = m["range"]

        def pos(x, lo=lo, hi=hi, log=m["log"]):
            return (math.log(x / lo) / math.log(hi / lo)) if log else (x - lo) / (hi - lo)

        ax.plot([pos(m["prior"]["p5"]), pos(m["prior"]["p95"])], [i - 0.15] * 2, color="0.6", lw=2)
        ax.plot([pos(m["posterior"]["p5"]), pos(m["posterior"]["p95"])], [i + 0.1] * 2, color="tab:blue", lw=4)
        ax.plot(pos(m["posterior"]["p50"]), i + 0.1, "o", color="white", mec="black", ms=5)
        ax.text(-0.02, i, f"{lo:.3g}", ha="right", va="center", fontsize=7)
        ax.text(1.02, i, f"{hi:.3g}", ha="left", va="center", fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_xlim(-0.12, 1.12)
    ax.invert_yaxis()
    ax.set_xlabel("position in the prior's range (log scale where log-uniform)")
    ax.plot([], [], color="0.6", lw=2, label="prior 5-95 %")
    ax.plot([], [], color="tab:blue", lw=4, label="posterior 5-95 %")
    fig.legend(loc="lower center", ncol=2, fontsize=8, frameon=False)
    return save_figure(fig, path, 0.04)


def tuning_figure(tuning: dict, bounds: dict, n_posterior: int, path: Path) -> Path:
    """Per DOF the (K1, K2) plane over the search box: the spread candidates, the gains picked on each posterior
    and prior draw (most of them found by the rounds of one gain at a time) and today's gains."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points, picks = tuning["points"], tuning["picks"]
    refined = sum(p["candidate"] >= len(points) for p in picks[:n_posterior])
    dofs = sorted({g.split(".", 1)[1] for g in bounds}, key=lambda d: DOF.index(d) if d in DOF else len(DOF))
    fig, axes = plt.subplots(1, len(dofs), figsize=(5.2 * len(dofs), 4.6), squeeze=False)
    for ax, d in zip(axes[0], dofs):
        k1, k2 = (sorted(g for g in bounds if g.split(".", 1)[1] == d) * 2)[:2]  # one gain of a DOF: against itself
        ax.scatter([p[k1] for p in points[1:]], [p[k2] for p in points[1:]], s=14, color="0.6", zorder=1)
        for chosen, style in ((picks[n_posterior:], dict(facecolors="none", edgecolors="tab:orange", lw=1.1)),
                              (picks[:n_posterior], dict(color="tab:blue", alpha=0.5))):
            ax.scatter([p["gains"][k1] for p in chosen], [p["gains"][k2] for p in chosen], s=30, zorder=2, **style)
        ax.plot(points[0][k1], points[0][k2], "k*", ms=13, zorder=4)
        (x0, x1), (y0, y1) = bounds[k1], bounds[k2]
        ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "k--", lw=0.8, zorder=0)
        ax.set(xscale="log", yscale="log", xlim=(x0 / 1.4, x1 * 1.4), ylim=(y0 / 1.4, y1 * 1.4), xlabel=k1, ylabel=k2)
        ax.grid(True, which="both", alpha=0.2)
    axes[0][0].plot([], [], "k--", lw=0.8, label="the search box")
    axes[0][0].scatter([], [], s=14, color="0.6", label="spread candidate (every draw)")
    axes[0][0].scatter([], [], s=30, color="tab:blue", alpha=0.5, label="picked on a posterior draw")
    axes[0][0].scatter([], [], s=30, facecolors="none", edgecolors="tab:orange", label="picked on a prior draw")
    axes[0][0].plot([], [], "k*", ms=10, label="today's gains (the rule's reference)")
    fig.legend(loc="lower center", ncol=5, fontsize=8, frameon=False)
    rounds = len(tuning["refined"])
    fig.suptitle(f"The observer tuned on each draw: {n_posterior} posterior and {len(picks) - n_posterior} prior "
                 f"draws, {len(points) - 1} spread candidates\nthen {rounds} rounds of one gain at a time "
                 f"({refined} of the {n_posterior} posterior picks from those rounds)", fontsize=10)
    return save_figure(fig, path, 0.12)
