"""Monte-Carlo robustness campaigns: many co-simulations over uncertain parameters, on Dask.

A campaign file (TOML) names a base scenario, the laws to compare, the uncertain parameters with
their distributions, the sample count and method, and the metrics to collect. Every sample runs
every law on the same draw, so the comparisons are paired. Rows stream to ``results.csv`` as runs
finish; rerunning the same command keeps the rows already there and runs only the rest.

    name = "buoyancy_damping"
    scenario = "s1_nominal"
    laws = ["PD", "RPD"]
    samples = 200
    method = "lhs"              # or "random"
    seed = 7
    metrics = ["rmse.z", "rmse.psi", "int.z"]

    [parameters."plant.floater.B"]
    distribution = "uniform"    # uniform (low, high) | normal (mean, std[, low, high])
    low = 0.0                   # | lognormal (mu, sigma[, low, high]) | choice (values)
    high = 18.0
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from statistics import NormalDist

import numpy as np

from controller.laws import LAWS

from .scenario import COMPONENTS, Scenario, ScenarioError, _variables, load_scenario, read_toml

DISTRIBUTIONS = ("uniform", "normal", "lognormal", "choice")
METHODS = ("random", "lhs")
METRICS = ("rmse", "int")
KEYS = {"name", "scenario", "laws", "samples", "method", "seed", "metrics", "stop_time", "parameters"}
FIXED = ["sample", "law", "status", "error", "wall_s"]


class CampaignError(ValueError):
    """A campaign file or option is wrong; raised before any simulation starts."""


@dataclass(frozen=True)
class Uncertain:
    """One uncertain parameter ``component.parameter`` and its distribution."""

    target: str
    distribution: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    mu: float | None = None
    sigma: float | None = None
    values: tuple = ()

    @property
    def component(self) -> str:
        return self.target.split(".", 1)[0]

    @property
    def parameter(self) -> str:
        return self.target.split(".", 1)[1]

    def validate(self, where: str) -> Uncertain:
        field_ = f"{where}: parameters.{self.target}"
        if self.distribution not in DISTRIBUTIONS:
            raise CampaignError(f"{field_}: distribution {self.distribution!r} is not one of {DISTRIBUTIONS}")
        need = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mu", "sigma"),
                "choice": ("values",)}[self.distribution]
        for name in need:
            if getattr(self, name) in (None, ()):
                raise CampaignError(f"{field_}: a {self.distribution} distribution needs {name!r}")
        for name in ("low", "high", "mean", "std", "mu", "sigma"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise CampaignError(f"{field_}: {name} = {value!r} is not a finite number")
        for name in ("std", "sigma"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise CampaignError(f"{field_}: {name} = {getattr(self, name)!r} must be > 0")
        if self.low is not None and self.high is not None and not self.low < self.high:
            raise CampaignError(f"{field_}: low = {self.low!r} must be below high = {self.high!r}")
        if self.distribution == "lognormal" and self.low is not None and self.low < 0:
            raise CampaignError(f"{field_}: a lognormal value is positive; low = {self.low!r} < 0")
        return self

    def quantile(self, u: float):
        """The value at cumulative probability u in (0, 1), truncated to [low, high] where given."""
        if self.distribution == "choice":
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        if self.distribution == "uniform":
            return self.low + u * (self.high - self.low)
        if self.distribution == "normal":
            base, transform = NormalDist(self.mean, self.std), float
            lo, hi = self.low, self.high
        else:
            base, transform = NormalDist(self.mu, self.sigma), math.exp
            lo = math.log(self.low) if self.low else None
            hi = math.log(self.high) if self.high is not None else None
        p_lo = base.cdf(lo) if lo is not None else 0.0
        p_hi = base.cdf(hi) if hi is not None else 1.0
        return transform(base.inv_cdf(p_lo + u * (p_hi - p_lo)))


@dataclass
class Campaign:
    name: str
    scenario: Scenario
    laws: list[str]
    parameters: list[Uncertain]
    samples: int = 100
    method: str = "lhs"
    seed: int = 0
    metrics: list[str] = field(default_factory=lambda: ["rmse.z", "rmse.psi"])
    source: str = "<memory>"

    def columns(self) -> list[str]:
        return FIXED + [p.target for p in self.parameters] + self.metrics

    def draws(self) -> list[dict]:
        """The parameter values of every sample: the same for a given seed, whoever runs them."""
        rng = np.random.default_rng(self.seed)
        n, d = self.samples, len(self.parameters)
        if self.method == "lhs":  # one draw in each of n equal-probability strata, per dimension
            u = (np.array([rng.permutation(n) for _ in range(d)]).T + rng.random((n, d))) / n
        else:
            u = rng.random((n, d))
        return [{p.target: _plain(p.quantile(float(u[i, j]))) for j, p in enumerate(self.parameters)}
                for i in range(n)]


def _plain(value):
    return value.item() if hasattr(value, "item") else value


def load_campaign(path: str | Path, samples: int | None = None) -> Campaign:
    """Read and check a campaign file: every name, distribution and law, before anything runs."""
    path = Path(path)
    if not path.exists():
        raise CampaignError(f"{path}: no such campaign file")
    data = read_toml(path, KEYS, ("name", "scenario", "parameters"), CampaignError)
    scenario_ref = Path(data["scenario"])
    if scenario_ref.suffix == ".toml" and not scenario_ref.is_absolute():
        scenario_ref = path.parent / scenario_ref
    try:
        scenario = load_scenario(scenario_ref if scenario_ref.suffix == ".toml" else data["scenario"])
    except ScenarioError as err:
        raise CampaignError(f"{path}: scenario: {err}") from None
    if "stop_time" in data:
        scenario.stop_time = data["stop_time"]
    laws = list(data.get("laws", scenario.laws))
    for law in laws:
        if law not in LAWS:
            raise CampaignError(f"{path}: laws: unknown law {law!r}; known laws: {', '.join(LAWS)}")
    n = samples if samples is not None else data.get("samples", 100)
    if not (isinstance(n, int) and n >= 1):
        raise CampaignError(f"{path}: samples = {n!r} must be a whole number >= 1")
    method = data.get("method", "lhs")
    if method not in METHODS:
        raise CampaignError(f"{path}: method {method!r} is not one of {METHODS}")
    metrics = list(data.get("metrics", ["rmse.z", "rmse.psi"]))
    for m in metrics:
        kind, _, dof = m.partition(".")
        if kind not in METRICS or dof not in ("x", "y", "z", "phi", "theta", "psi"):
            raise CampaignError(f"{path}: metrics: {m!r} is not <rmse|int>.<dof>")
    params = []
    for target, spec in data["parameters"].items():
        if not isinstance(spec, dict):
            raise CampaignError(f"{path}: parameters.{target} must be a table with a distribution")
        component, _, name = target.partition(".")
        if component not in COMPONENTS:
            raise CampaignError(f"{path}: parameters.{target}: unknown component {component!r}; "
                                f"components are {', '.join(COMPONENTS)}")
        extra = set(spec) - {"distribution", "low", "high", "mean", "std", "mu", "sigma", "values"}
        if extra:
            raise CampaignError(f"{path}: parameters.{target}: unknown field {sorted(extra)}")
        params.append(Uncertain(target, spec.get("distribution", ""), spec.get("low"), spec.get("high"),
                                spec.get("mean"), spec.get("std"), spec.get("mu"), spec.get("sigma"),
                                tuple(spec.get("values", ()))).validate(str(path)))
    campaign = Campaign(str(data["name"]), scenario, laws, params, n, method, int(data.get("seed", 0)), metrics,
                        str(path))
    return campaign


def check_parameters(campaign: Campaign, fmu_dir: Path) -> None:
    """Every uncertain name must be a parameter of its FMU, of a type its draws fit."""
    for p in campaign.parameters:
        known = _variables(str(Path(fmu_dir) / f"{COMPONENTS[p.component]}.fmu"))
        if p.parameter not in known or known[p.parameter][0] != "parameter":
            raise CampaignError(f"{campaign.source}: parameters.{p.target}: {p.parameter!r} is not a parameter of "
                                f"{COMPONENTS[p.component]}.fmu")
        kind = known[p.parameter][1]
        if kind in ("Integer", "Boolean") and p.distribution != "choice":
            raise CampaignError(f"{campaign.source}: parameters.{p.target} is {kind}: use a choice distribution")


# -- one task: a co-simulation in a worker process --------------------------------------------------
def run_one(scenario_text: str, stop_time: float, law: str, sample: int, values: dict, metrics: list,
            fmus: dict[str, bytes]) -> dict:
    """Run one sample with one law; never raises: a failure is a row with its error. The scenario and
    the FMUs arrive as data, so a worker needs no file system shared with the client."""
    from .fmu import materialize
    from .master import CosimError, run_system
    from .metrics import integral_abs_input, rmse
    from .scenario import build_system, parse_scenario

    start = time.perf_counter()
    row = {"sample": sample, "law": law, "status": "ok", "error": "", **values}
    try:
        fmu_dir = materialize(fmus)
        scenario = parse_scenario(scenario_text, "campaign scenario")
        scenario.stop_time = stop_time
        overrides: dict[str, dict] = {}
        for target, value in values.items():
            component, _, name = target.partition(".")
            overrides.setdefault(component, {})[name] = value
        result = run_system(build_system(scenario, law, fmu_dir, overrides=overrides))
        if not result.complete:
            row.update(status="failed", error=result.error)
        if len(result.data) > 1:
            for m in metrics:
                kind, _, dof = m.partition(".")
                row[m] = (rmse if kind == "rmse" else integral_abs_input)(result.data, dof)
    except (CosimError, ScenarioError, ValueError) as err:
        row.update(status="failed", error=str(err))
    row["wall_s"] = round(time.perf_counter() - start, 4)
    return row


# -- the campaign ------------------------------------------------------------------------------------
def _read_rows(path: Path, columns: list[str]) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames != columns:
            raise CampaignError(f"{path} was written by a different campaign (columns {reader.fieldnames}); "
                                "choose another --out")
        return list(reader)


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.total, self.done, self.enabled = total, 0, enabled
        self.start = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self.last = 0.0

    def tick(self, row: dict) -> None:
        self.done += 1
        now = time.perf_counter()
        if not self.enabled or (not self.tty and now - self.last < 5.0 and self.done < self.total):
            return
        self.last = now
        rate = self.done / max(now - self.start, 1e-9)
        eta = (self.total - self.done) / rate if rate else float("inf")
        text = (f"[campaign] {self.done}/{self.total} runs ({100 * self.done / self.total:.0f} %), "
                f"{rate:.2f} runs/s, ETA {eta:.0f} s; last: sample {row['sample']} {row['law']} {row['status']}")
        print(("\r" + text) if self.tty else text, end="" if self.tty else "\n", file=sys.stderr, flush=True)


def run_campaign(campaign: Campaign, out: str | Path, fmu_dir: str | Path | None = None, workers: int | None = None,
                 scheduler: str | None = None, serial: bool = False, progress: bool = True) -> Path:
    """Run what ``out/results.csv`` does not hold yet; returns its path."""
    from .api import ensure_fmus

    fmu_dir = ensure_fmus(fmu_dir)
    check_parameters(campaign, fmu_dir)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    draws = campaign.draws()
    spec = {"name": campaign.name, "source": campaign.source, "laws": campaign.laws, "samples": campaign.samples,
            "method": campaign.method, "seed": campaign.seed, "metrics": campaign.metrics, "draws": draws}
    spec_path = out / "campaign.json"
    if spec_path.exists():
        earlier = json.loads(spec_path.read_text())
        if earlier["draws"][: len(draws)] != draws[: len(earlier["draws"])]:
            raise CampaignError(f"{out} holds a campaign with other draws (seed or parameters changed); "
                                "choose another --out")
    spec_path.write_text(json.dumps(spec, indent=1) + "\n")
    # the scenario as it will run, kept with the results (the workers get it as text)
    from .scenario import dump_scenario

    scenario_text = dump_scenario(campaign.scenario)
    (out / "scenario.toml").write_text(scenario_text)
    results = out / "results.csv"
    columns = campaign.columns()
    done = {(int(r["sample"]), r["law"]) for r in _read_rows(results, columns)}
    todo = [(i, law) for i in range(campaign.samples) for law in campaign.laws if (i, law) not in done]
    if progress:
        print(f"[campaign] {campaign.name}: {len(done)} runs kept from {results}, {len(todo)} to run", file=sys.stderr)
    if not todo:
        return results
    new_file = not results.exists()
    with results.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        if new_file:
            writer.writeheader()
            f.flush()
        bar = _Progress(len(todo), progress)

        def record(row):
            writer.writerow(row)
            f.flush()
            bar.tick(row)

        fmus = {p.name: p.read_bytes() for p in sorted(Path(fmu_dir).glob("*.fmu"))}
        args = [(scenario_text, float(campaign.scenario.stop_time), law, i, draws[i], campaign.metrics)
                for i, law in todo]
        try:
            if serial:
                for a in args:
                    record(run_one(*a, fmus))
            else:
                _run_on_dask(args, fmus, record, workers, scheduler)
        except KeyboardInterrupt:
            print(f"\n[campaign] interrupted: {bar.done} new runs are in {results}; rerun the same command to go on",
                  file=sys.stderr)
            raise
    if progress and sys.stderr.isatty():
        print(file=sys.stderr)
    return results


def _run_on_dask(args, fmus, record, workers, scheduler) -> None:
    import dask
    from distributed import Client, LocalCluster, as_completed

    with dask.config.set({"distributed.scheduler.allowed-failures": 1, "distributed.worker.daemon": False}):
        if scheduler:
            try:
                client = Client(scheduler, timeout="5s")
            except (OSError, TimeoutError) as err:
                raise CampaignError(f"cannot reach the Dask scheduler at {scheduler}: {err}") from None
            cluster = None
        else:
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=40)
            client = Client(cluster)
        try:
            [shared] = client.scatter([fmus], broadcast=True)  # sent to every worker once
            futures = {client.submit(run_one, *a, shared, pure=False): a for a in args}
            for future in as_completed(futures):
                try:
                    row = future.result()
                except Exception as err:  # the worker died (a crashed FMU) or the task could not run
                    _, _, law, sample, values, _ = futures[future]
                    row = {"sample": sample, "law": law, "status": "failed", "wall_s": "",
                           "error": f"{type(err).__name__}: {err}", **values}
                record(row)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
