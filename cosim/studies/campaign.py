"""Monte-Carlo robustness campaigns: many co-simulations over uncertain parameters, on Dask.

A campaign file (TOML) names a base scenario, the laws to compare, the uncertain parameters with
their distributions, the sample count and method, and the metrics to collect. Every sample runs
every law on the same draw, so the comparisons are paired. Each finished run is committed to the
folder's store (``results.sqlite``) as it finishes; rerunning the same command keeps what is there,
retries failed runs and runs the rest. ``results.csv`` is exported from the store.

    name = "buoyancy_damping"
    scenario = "s1_nominal"
    laws = ["PD", "RPD"]
    samples = 200
    method = "sobol"            # or "random"; both extensible: more samples keep the first draws
    seed = 7
    metrics = ["rmse.z", "rmse.psi", "int.z"]

    [parameters."plant.floater.B"]
    distribution = "uniform"    # uniform (low, high) | loguniform (low, high) | normal (mean, std[, low, high])
    low = 0.0                   # | lognormal (mu, sigma[, low, high]) | choice (values)
    high = 18.0
"""

from __future__ import annotations

import atexit
import math
import os
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from statistics import NormalDist

import numpy as np

from controller.laws import LAWS

from ..errors import CosimWarning
from ..metrics import METRIC_KINDS, compute_metric, needs_observer_truth
from ..scenario import (
    COMPONENTS,
    DOFS,
    Scenario,
    ScenarioError,
    _model_description,
    _variables,
    check_name,
    dump_scenario,
    load_scenario,
    read_toml,
)
from .store import FIXED, Store, export_csv

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "lognormal", "choice")
METHODS = ("sobol", "random")
KEYS = {"name", "scenario", "laws", "samples", "method", "seed", "metrics", "stop_time", "parameters"}
SPEC_FIELDS = ("distribution", "low", "high", "mean", "std", "mu", "sigma", "values", "source", "each_scenario")


class CampaignError(ValueError):
    """A campaign file or option is wrong; raised before any simulation starts."""


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class Uncertain:
    """One uncertain parameter ``component.parameter`` and its distribution. A target ``component.parameter@scenario``
    is drawn for that scenario's runs alone (a condition of each experiment, not of the whole pool day)."""

    target: str
    distribution: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    mu: float | None = None
    sigma: float | None = None
    values: tuple = ()
    source: str = ""  # where the range comes from: a datasheet, a measurement, the reasoning

    @property
    def component(self) -> str:
        return self.target.split(".", 1)[0]

    @property
    def parameter(self) -> str:
        return self.target.split(".", 1)[1].partition("@")[0]

    def validate(self, where: str) -> Uncertain:
        field_ = f"{where}: parameters.{self.target}"
        if self.distribution not in DISTRIBUTIONS:
            raise CampaignError(f"{field_}: distribution {self.distribution!r} is not one of {DISTRIBUTIONS}")
        need = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "normal": ("mean", "std"),
                "lognormal": ("mu", "sigma"), "choice": ("values",)}[self.distribution]
        for name in need:
            if getattr(self, name) in (None, ()):
                raise CampaignError(f"{field_}: a {self.distribution} distribution needs {name!r}")
        for name in ("low", "high", "mean", "std", "mu", "sigma"):
            value = getattr(self, name)
            if value is not None and not _number(value):
                raise CampaignError(f"{field_}: {name} = {value!r} is not a finite number")
        for name in ("std", "sigma"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise CampaignError(f"{field_}: {name} = {getattr(self, name)!r} must be > 0")
        if self.low is not None and self.high is not None and not self.low < self.high:
            raise CampaignError(f"{field_}: low = {self.low!r} must be below high = {self.high!r}")
        if self.distribution == "loguniform" and not (self.low > 0 or self.high < 0):
            raise CampaignError(f"{field_}: a loguniform value keeps one sign; low = {self.low!r} and high = "
                                f"{self.high!r} must be both > 0 or both < 0")
        if self.distribution == "lognormal":
            for name in ("low", "high"):
                bound = getattr(self, name)
                if bound is not None and (bound < 0 or (name == "high" and bound == 0)):
                    raise CampaignError(f"{field_}: a lognormal value is positive; {name} = {bound!r} "
                                        f"must be {'>= 0' if name == 'low' else '> 0'}")
        if self.distribution == "choice":
            kinds = {type(v) for v in self.values}
            if not self.values or any(isinstance(v, (list, dict)) for v in self.values) or len(kinds) > 1 and \
                    kinds != {int, float}:
                raise CampaignError(f"{field_}: values = {list(self.values)!r} must be a list of numbers, or of "
                                    "booleans, or of strings")
        return self

    def quantile(self, u: float):
        """The value at cumulative probability u in [0, 1), truncated to [low, high] where given."""
        if self.distribution == "choice":
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        if self.distribution == "uniform":
            return self.low + u * (self.high - self.low)
        if self.distribution == "loguniform":  # uniform in log: a scale known to within factors (of either sign)
            return self.low * (self.high / self.low) ** u
        if self.distribution == "normal":
            base, transform = NormalDist(self.mean, self.std), float
            lo, hi = self.low, self.high
        else:
            base, transform = NormalDist(self.mu, self.sigma), math.exp
            lo = math.log(self.low) if self.low else None
            hi = math.log(self.high) if self.high is not None else None
        p_lo = base.cdf(lo) if lo is not None else 0.0
        p_hi = base.cdf(hi) if hi is not None else 1.0
        p = min(max(p_lo + u * (p_hi - p_lo), 1e-15), 1.0 - 1e-15)  # inv_cdf is infinite at 0 and 1
        return transform(base.inv_cdf(p))

    def spec(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()
                if v not in (None, (), "")}


@dataclass
class Campaign:
    name: str
    scenario: Scenario
    laws: list[str]
    parameters: list[Uncertain]
    samples: int = 100
    method: str = "sobol"
    seed: int = 0
    metrics: list[str] = field(default_factory=lambda: ["rmse.z", "rmse.psi"])
    source: str = "<memory>"
    algorithm: str = "jacobi"  # the coupling every run uses (cosim.master.ALGORITHMS)

    def columns(self) -> list[str]:
        return FIXED + [p.target for p in self.parameters] + self.metrics

    def unit_draws(self, n: int) -> np.ndarray:
        """n points in [0, 1)^d. Both methods extend: the first n of a longer campaign are these."""
        d = len(self.parameters)
        if self.method == "sobol":
            from scipy.stats import qmc

            with warnings.catch_warnings():  # balance needs n a power of 2; extensibility matters more here
                warnings.simplefilter("ignore", UserWarning)
                return qmc.Sobol(d, scramble=True, seed=self.seed).random(n)
        # a counter-based stream per sample: sample i's draw depends on (seed, i) alone
        return np.array([np.random.default_rng([self.seed, i]).random(d) for i in range(n)]).reshape(n, d)

    def draws(self, n: int | None = None) -> list[dict]:
        """The parameter values of every sample (or of the first n): the same for a given seed, whoever runs
        them."""
        n = self.samples if n is None else n
        u = self.unit_draws(n)
        return [{p.target: _plain(p.quantile(float(u[i, j]))) for j, p in enumerate(self.parameters)}
                for i in range(n)]

    def identity(self, fmu_guids: dict[str, str]) -> dict:
        """Everything that determines a row (the sample count does not: more samples extend)."""
        return {"name": self.name, "scenario": dump_scenario(self.scenario), "laws": list(self.laws),
                "metrics": list(self.metrics), "method": self.method, "seed": self.seed, "algorithm": self.algorithm,
                "parameters": [p.spec() for p in self.parameters], "fmus": fmu_guids}


@dataclass
class Given(Campaign):
    """A campaign over draws given one by one (a posterior's, resampled) instead of drawn from its parameters'
    distributions, which then only name the columns."""

    given: list = field(default_factory=list)

    def draws(self, n: int | None = None) -> list[dict]:
        return [dict(d) for d in self.given[: self.samples if n is None else n]]

    def identity(self, fmu_guids: dict[str, str]) -> dict:
        return {**super().identity(fmu_guids), "given": self.given}


def _plain(value):
    return value.item() if hasattr(value, "item") else value


def _typed(path: Path, data: dict, key: str, check, rule: str, default=None):
    value = data.get(key, default)
    if not check(value):
        raise CampaignError(f"{path}: {key} = {value!r} must be {rule}")
    return value


def load_campaign(path: str | Path, samples: int | None = None) -> Campaign:
    """Read and check a campaign file: every name, type, distribution and law, before anything runs."""
    path = Path(path)
    if not path.is_file():
        raise CampaignError(f"{path}: no such campaign file")
    data = read_toml(path, KEYS, ("name", "scenario", "parameters"), CampaignError)
    name = _typed(path, data, "name", lambda v: isinstance(v, str), "a string")
    try:
        check_name(name)
    except ScenarioError as err:
        raise CampaignError(f"{path}: name: {err}") from None
    ref = _typed(path, data, "scenario", lambda v: isinstance(v, str) and v, "a scenario name or TOML file")
    scenario_ref = Path(ref)
    if scenario_ref.suffix == ".toml" and not scenario_ref.is_absolute():
        scenario_ref = path.parent / scenario_ref
    try:
        scenario = load_scenario(scenario_ref if scenario_ref.suffix == ".toml" else ref)
        if "stop_time" in data:
            scenario.stop_time = data["stop_time"]
            scenario.validate()
    except ScenarioError as err:
        raise CampaignError(f"{path}: {'stop_time' if 'stop_time' in data else 'scenario'}: {err}") from None
    laws = _typed(path, data, "laws", lambda v: isinstance(v, list) and v and all(isinstance(x, str) for x in v),
                  "a non-empty list of law names", scenario.laws)
    for law in laws:
        if law not in LAWS:
            raise CampaignError(f"{path}: laws: unknown law {law!r}; known laws: {', '.join(LAWS)}")
    n = samples if samples is not None else data.get("samples", 100)
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        raise CampaignError(f"{path}: samples = {n!r} must be a whole number >= 1")
    method = _typed(path, data, "method", lambda v: isinstance(v, str), "a string", "sobol")
    if method == "lhs":
        raise CampaignError(f"{path}: method 'lhs': a Latin hypercube changes every draw when the sample count "
                            "changes, so a campaign could not grow; use 'sobol' (scrambled Sobol, extensible)")
    if method not in METHODS:
        raise CampaignError(f"{path}: method {method!r} is not one of {METHODS}")
    seed = _typed(path, data, "seed", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
                  "a whole number >= 0", 0)
    metrics = _typed(path, data, "metrics", lambda v: isinstance(v, list) and v and all(isinstance(m, str) for m in v),
                     "a non-empty list such as ['rmse.z']", ["rmse.z", "rmse.psi"])
    for m in metrics:
        kind, _, dof = m.partition(".")
        if kind not in METRIC_KINDS or dof not in DOFS:
            raise CampaignError(f"{path}: metrics: {m!r} is not <{'|'.join(METRIC_KINDS)}>.<dof>")
    params = parse_parameters(path, data["parameters"])
    return Campaign(name, scenario, laws, params, n, method, seed, metrics, str(path))


def acts_in(target: str, *where) -> bool:
    """Whether a drawn ``target`` acts in runs of ``where`` (a scenario, a law): a ``...@<name>`` one acts only
    where ``<name>`` is one of them, any other everywhere."""
    only = target.partition("@")[2]
    return not only or only in where


def overrides(values: dict, scenario: str, law: str | None = None) -> dict[str, dict]:
    """A draw's values as the parameters of each component in ``scenario``'s runs of ``law``: a ``...@other``
    value is another scenario's or another law's own, and a ``...@<law>`` value replaces the shared one in
    that law's runs."""
    out: dict[str, dict] = {}
    for target, value in sorted(values.items(), key=lambda item: "@" in item[0]):  # the shared first
        if acts_in(target, scenario, law):
            component, _, name = target.partition("@")[0].partition(".")
            out.setdefault(component, {})[name] = value
    return out


def parse_parameters(path: Path, table, scenarios: tuple[str, ...] = ()) -> list[Uncertain]:
    """The ``[parameters."<component>.<name>"]`` tables of a campaign-like file, each checked. A table with
    ``each_scenario = true`` is drawn once per scenario of ``scenarios`` (a tank's), independently: one
    ``<component>.<name>@<scenario>`` each."""
    if not isinstance(table, dict) or not table:
        raise CampaignError(f"{path}: parameters = {table!r} must be tables [parameters.\"<component>.<name>\"] "
                            "with a distribution each")
    params = []
    for target, spec in table.items():
        if not isinstance(spec, dict):
            raise CampaignError(f"{path}: parameters.{target} = {spec!r} must be a table with a distribution")
        component, _, pname = target.partition(".")
        if component not in COMPONENTS or not pname:
            raise CampaignError(f"{path}: parameters.{target}: unknown component {component!r}; "
                                f"components are {', '.join(COMPONENTS)}")
        extra = set(spec) - set(SPEC_FIELDS)
        if extra:
            raise CampaignError(f"{path}: parameters.{target}: unknown field {sorted(extra)}")
        values = spec.get("values", ())
        if not isinstance(values, list | tuple):
            raise CampaignError(f"{path}: parameters.{target}: values = {values!r} must be a list")
        source = spec.get("source", "")
        if not isinstance(source, str):
            raise CampaignError(f"{path}: parameters.{target}: source = {source!r} must be text")
        each = spec.get("each_scenario", False)
        if not isinstance(each, bool) or each and not scenarios:
            raise CampaignError(f"{path}: parameters.{target}: each_scenario = {each!r} must be true or false, and "
                                "true only in a tank file (its scenarios are the experiments drawn apart)")
        only = pname.partition("@")[2]
        if "@" in pname and (only not in (*scenarios, *LAWS) or each):
            raise CampaignError(f"{path}: parameters.{target}: '@{only}' must name a law ({', '.join(LAWS)}) or one "
                                f"of the tank's scenarios ({', '.join(scenarios) or 'none here: a campaign has one'}), "
                                "without each_scenario")
        p = Uncertain(target, spec.get("distribution", ""), spec.get("low"), spec.get("high"), spec.get("mean"),
                      spec.get("std"), spec.get("mu"), spec.get("sigma"), tuple(values), source).validate(str(path))
        params += [replace(p, target=f"{target}@{sc}") for sc in scenarios] if each else [p]
    return params


def check_parameters(campaign: Campaign, fmu_dir: Path) -> None:
    """Every uncertain name must be a parameter of its FMU, of a type its draws fit."""
    for p in campaign.parameters:
        known = _variables(str(Path(fmu_dir) / f"{COMPONENTS[p.component]}.fmu"))
        where = f"{campaign.source}: parameters.{p.target}"
        if p.parameter not in known or known[p.parameter][0] != "parameter":
            raise CampaignError(f"{where}: {p.parameter!r} is not a parameter of {COMPONENTS[p.component]}.fmu")
        kind = known[p.parameter][1]
        if kind in ("Integer", "Boolean") and p.distribution != "choice":
            raise CampaignError(f"{where} is {kind}: use a choice distribution")
        fits = {"Real": _number, "Integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
                "Boolean": lambda v: isinstance(v, bool), "String": lambda v: isinstance(v, str)}[kind]
        bad = [v for v in p.values if not fits(v)]
        if bad:
            raise CampaignError(f"{where}: values: {bad[0]!r} is not a {kind} value, as {p.parameter!r} of "
                                f"{COMPONENTS[p.component]}.fmu is")


# -- one task: a co-simulation in a worker process --------------------------------------------------
# The instances a worker's last run left, reset and reused by its next (cosim.master.run_system): loading
# and instantiating four FMUs cost about a tenth of a 70-s run.
_REUSED: dict = {}


@atexit.register
def _free_reused() -> None:
    for instance in _REUSED.values():
        instance.close()
    _REUSED.clear()


def run_one(fmus: dict[str, bytes], scenario_text: str, stop_time: float, law: str, sample: int, values: dict,
            metrics: list, algorithm: str = "jacobi") -> dict:
    """Run one sample with one law; never raises: a failure is a row with its error. The scenario and
    the FMUs arrive as data, so a worker needs no file system shared with the client. The warnings the
    run issued travel back in the row's ``warnings`` (:meth:`Pool.run` issues them in the client)."""
    from ..errors import CosimError
    from ..fmu import materialize
    from ..master import run_system
    from ..observer import analyse
    from ..scenario import build_system, parse_scenario

    start = time.perf_counter()
    row = {"sample": sample, "law": law, "status": "ok", "error": "", **values}
    with warnings.catch_warnings(record=True) as issued:
        warnings.simplefilter("always", CosimWarning)
        try:
            fmu_dir = materialize(fmus)
            scenario = parse_scenario(scenario_text, "campaign scenario")
            scenario.stop_time = stop_time
            system = build_system(scenario, law, fmu_dir, overrides=overrides(values, scenario.name, law),
                                  algorithm=algorithm)
            timings: dict = {}
            try:
                result = run_system(system, timings=timings, reuse=_REUSED)
            except CosimError as err:
                if err.result is None:
                    raise
                row.update(status="failed", error=str(err))
                result = err.result
            row.update(load_s=round(timings.get("load", math.nan), 4),
                       loop_s=round(timings.get("loop", math.nan), 4))
            if len(result.data) > 1:
                # the observer's truth costs more than a compiled run's steps: computed only for its metrics
                data = analyse(result.data, system) if needs_observer_truth(metrics) else result.data
                for m in metrics:
                    row[m] = compute_metric(data, m)
        except (CosimError, ValueError, OSError) as err:
            row.update(status="failed", error=str(err))
    row["warnings"] = [str(w.message) for w in issued if issubclass(w.category, CosimWarning)]
    row["wall_s"] = round(time.perf_counter() - start, 4)
    return row


# -- the campaign ------------------------------------------------------------------------------------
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


def fmu_guids(fmu_dir: Path) -> dict[str, str]:
    """The GUID of each FMU: a digest of its bundled code, so it changes exactly when the code does."""
    return {p.name: _model_description(str(p)).guid for p in sorted(Path(fmu_dir).glob("*.fmu"))}


def run_campaign(campaign: Campaign, out: str | Path, fmu_dir: str | Path | None = None, workers: int | None = None,
                 scheduler: str | None = None, serial: bool = False, progress: bool = True,
                 keep_failed: bool = False, restart: bool = False, fmi=2, pool: Pool | None = None) -> Path:
    """Run what ``out``'s store does not hold yet (and, unless ``keep_failed``, what failed there);
    export ``results.csv``; return its path. ``pool``, an open :class:`Pool`, serves several campaigns
    in turn (the other pool options are then its own)."""
    from ..api import ensure_fmus

    fmu_dir = ensure_fmus(fmu_dir, fmi)
    check_parameters(campaign, fmu_dir)
    out = Path(out)
    draws = campaign.draws()
    results = out / "results.csv"
    with Store(out, campaign.identity(fmu_guids(fmu_dir)), restart=restart) as store:
        store.set_meta("samples", campaign.samples)
        held = {(r["sample"], r["law"]): r for r in store.rows(campaign.samples)}
        kept = {k: r for k, r in held.items() if r["status"] == "ok" or keep_failed}
        retried = {k: r for k, r in held.items() if k not in kept}
        todo = [(i, law) for i in range(campaign.samples) for law in campaign.laws if (i, law) not in kept]
        if progress:
            print(f"[campaign] {campaign.name}: {len(kept)} runs kept in {store.path}, {len(todo)} to run"
                  + (f" ({len(retried)} failed before, retried)" if retried else ""), file=sys.stderr)
        bar = _Progress(len(todo), progress)

        def record(row):
            previous = retried.get((row["sample"], row["law"]))
            row["previous_error"] = previous["error"] if previous else ""
            store.add(row)
            bar.tick(row)

        scenario_text = dump_scenario(campaign.scenario)
        args = [(scenario_text, float(campaign.scenario.stop_time), law, i, draws[i], campaign.metrics,
                 campaign.algorithm) for i, law in todo]
        try:
            if args and pool is not None:
                pool.run(args, record)
            elif args:
                with Pool(fmu_dir, workers, scheduler, serial) as own:
                    own.run(args, record)
        except KeyboardInterrupt:
            print(f"\n[campaign] interrupted: {bar.done} new runs are in {store.path}; rerun the same command to "
                  "go on", file=sys.stderr)
            raise
        finally:
            if progress and sys.stderr.isatty() and bar.done:
                print(file=sys.stderr)
            export_csv(results, store.rows(campaign.samples), campaign.columns())
    return results


def _relaying(record):
    """``record`` of a row without its ``warnings``, each issued here as a CosimWarning."""
    def relay(row: dict) -> None:
        for text in row.pop("warnings", ()):
            warnings.warn(text, CosimWarning, stacklevel=2)
        record(row)

    return relay


class Pool:
    """Where run_one tasks run: in this process (``serial``), on a local Dask cluster, or on the one at
    ``scheduler``; the FMUs are sent to every worker once, and the cluster serves every batch."""

    def __init__(self, fmu_dir, workers: int | None = None, scheduler: str | None = None, serial: bool = False):
        self.fmus = {p.name: p.read_bytes() for p in sorted(Path(fmu_dir).glob("*.fmu"))}
        self.workers, self.scheduler, self.serial = workers, scheduler, serial
        self.client = self.cluster = self.shared = None

    def __enter__(self) -> Pool:
        if self.serial:
            return self
        import dask
        from distributed import Client, LocalCluster

        # the worker's sampling profiler interrupts a run every 10 ms to walk its Python stack: off. The event
        # loops' 20-ms tick (it only watches for a blocked loop), the 0.5-s system monitor (the dashboard's, which
        # is off) and the nanny's 0.1-s memory poll cost 12 % of a core with the pool idle, taken from the runs
        # on a machine with a core per worker: slowed to 2 %
        self._config = dask.config.set({"distributed.scheduler.allowed-failures": 1,
                                        "distributed.worker.daemon": False,
                                        "distributed.worker.profile.enabled": False,
                                        "distributed.admin.tick.interval": "1s",
                                        "distributed.admin.system-monitor.interval": "5s",
                                        "distributed.worker.memory.monitor-interval": "1s"})
        self._config.__enter__()
        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout="5s")
            except (OSError, TimeoutError) as err:
                self._config.__exit__(None, None, None)
                raise CampaignError(f"cannot reach the Dask scheduler at {self.scheduler}: {err}") from None
        else:
            self.cluster = LocalCluster(n_workers=self.workers or os.cpu_count() or 1, threads_per_worker=1,
                                        processes=True, dashboard_address=None, silence_logs=40)
            self.client = Client(self.cluster)
        [self.shared] = self.client.scatter([self.fmus], broadcast=True)  # sent to every worker once
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()
            self._config.__exit__(None, None, None)

    def map(self, function, args: list[tuple]) -> list:
        """``function(*a)`` for each ``a`` of ``args``, on the workers (in this process when serial), in order."""
        if self.serial:
            return [function(*a) for a in args]
        return self.client.gather([self.client.submit(function, *a, pure=False) for a in args])

    def run(self, args, record) -> None:
        """Run every task (run_one's arguments but the FMUs) and ``record`` each row as it finishes, once
        the warnings its run issued are issued here."""
        record = _relaying(record)
        if self.serial:
            for a in args:
                record(run_one(self.fmus, *a))
            return
        from distributed import as_completed

        futures = {self.client.submit(run_one, self.shared, *a, pure=False): a for a in args}
        for future in as_completed(futures):
            try:
                row = future.result()
            except Exception as err:  # the worker died (a crashed FMU) or the task could not run
                law, sample, values = futures[future][2:5]
                row = {"sample": sample, "law": law, "status": "failed", "wall_s": "",
                       "error": f"{type(err).__name__}: {err}", **values}
            record(row)
