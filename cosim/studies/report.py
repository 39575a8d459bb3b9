"""Statistics of a campaign's results.csv: distributions per law, paired differences, worst samples."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..metrics import unit  # noqa: E402
from ..plots import COLORS  # noqa: E402
from ..scenario import dump_scenario, parse_scenario  # noqa: E402
from .campaign import overrides  # noqa: E402
from .store import Store, write_atomically  # noqa: E402


def _table(out: Path):
    """The campaign's identity (with the sample count last run) and its rows of those samples."""
    with Store(out) as store:
        spec = {**store.meta("identity"), "samples": store.meta("samples")}
        return spec, store.rows(spec["samples"])


def bootstrap_ci(values: np.ndarray, level: float = 0.95, resamples: int = 4000, seed: int = 0):
    """Percentile bootstrap confidence interval of the mean."""
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(resamples, values.size), replace=True).mean(axis=1)
    return float(np.quantile(means, (1 - level) / 2)), float(np.quantile(means, (1 + level) / 2))


def summarize(out: str | Path) -> dict:
    """{"laws": {law: {metric: stats}}, "paired": {"B - A": {metric: stats}}, "failed": [...], "worst": [...]}."""
    out = Path(out)
    spec, rows = _table(out)
    laws, metrics = spec["laws"], spec["metrics"]
    ok = [r for r in rows if r["status"] == "ok"]
    # a metric a run could not give (an observer that never converged) is NaN: left out of its statistics
    value = {(int(r["sample"]), r["law"]): {m: float(r[m]) for m in metrics} for r in ok}
    targets = [p["target"] for p in spec["parameters"]]
    draws = {int(r["sample"]): {t: r[t] for t in targets} for r in rows}
    result = {"campaign": spec["name"], "runs": len(rows), "ok": len(ok), "laws": {}, "paired": {},
              "failed": [{k: r[k] for k in ("sample", "law", "error")} for r in rows if r["status"] != "ok"],
              "worst": []}
    for law in laws:
        result["laws"][law] = {}
        for m in metrics:
            x = np.array([v[m] for (s, lw), v in value.items() if lw == law and np.isfinite(v[m])])
            if x.size:
                result["laws"][law][m] = {"n": int(x.size), "median": float(np.median(x)),
                                          "p5": float(np.percentile(x, 5)), "p95": float(np.percentile(x, 95)),
                                          "worst": float(x.max()), "mean": float(x.mean())}
    base = laws[0]
    for law in laws[1:]:
        key = f"{law} - {base}"
        result["paired"][key] = {}
        samples = sorted(s for (s, lw) in value if lw == law and (s, base) in value)
        for m in metrics:
            d = np.array([value[(s, law)][m] - value[(s, base)][m] for s in samples])
            d = d[np.isfinite(d)]
            if d.size:
                lo, hi = bootstrap_ci(d)
                result["paired"][key][m] = {"n": int(d.size), "mean": float(d.mean()), "ci95": [lo, hi],
                                            "better_fraction": float(np.mean(d < 0))}
    first = metrics[0]
    for law in laws:
        ranked = sorted(((v[first], s) for (s, lw), v in value.items() if lw == law and np.isfinite(v[first])),
                        reverse=True)[:3]
        for score, s in ranked:
            result["worst"].append({"law": law, "sample": s, first: score, "parameters": draws[s]})
    return result


def figures(out: Path, summary: dict) -> list[Path]:
    spec, rows = _table(out)
    laws, metrics = spec["laws"], spec["metrics"]
    ok = [r for r in rows if r["status"] == "ok"]
    paths = []
    if not ok:  # nothing to draw: every run failed
        return paths
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 4.2), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        data = [[float(r[m]) for r in ok if r["law"] == law and np.isfinite(float(r[m]))] for law in laws]
        parts = ax.boxplot(data, showfliers=True, patch_artist=True)
        ax.set_xticks(range(1, len(laws) + 1), laws)
        for patch, law in zip(parts["boxes"], laws):
            patch.set_facecolor(COLORS.get(law, "tab:gray"))
            patch.set_alpha(0.5)
        ax.set_ylabel(f"{m} [{unit(m)}]")
        positive = all(x > 0 for series in data for x in series)
        ax.set_yscale("log" if m.startswith("rmse") and positive else "linear")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{spec['name']}: {summary['ok']} runs ({spec['samples']} paired draws x {len(laws)} laws)")
    fig.tight_layout()
    paths.append(out / "figures" / "distributions.png")
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)
    # each metric against each uncertain parameter: where a law breaks down
    targets = [p["target"] for p in spec["parameters"]]
    if targets:
        m = metrics[0]
        fig, axes = plt.subplots(1, len(targets), figsize=(4.2 * len(targets), 3.8), squeeze=False, sharey=True)
        for ax, target in zip(axes[0], targets):
            for law in laws:
                pts = [(float(r[target]), float(r[m])) for r in ok if r["law"] == law and _numeric(r[target])]
                if pts:
                    x, y = zip(*pts)
                    ax.scatter(x, y, s=10, alpha=0.7, color=COLORS.get(law), label=law)
            ax.set_xlabel(target)
            ax.set_yscale("log" if all(float(r[m]) > 0 for r in ok) else "linear")
            ax.grid(True, alpha=0.3)
        axes[0][0].set_ylabel(f"{m} [{unit(m)}]")
        axes[0][0].legend()
        fig.tight_layout()
        paths.append(out / "figures" / f"{m.replace('.', '_')}_vs_parameters.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def write_report(out: str | Path) -> Path:
    """report.json, report.md, figures, and a scenario file for each worst sample."""
    out = Path(out)
    summary = summarize(out)
    write_atomically(out / "report.json", json.dumps(summary, indent=2) + "\n")
    spec, _ = _table(out)
    lines = [f"# Campaign {summary['campaign']}", "",
             f"{summary['ok']} of {summary['runs']} runs completed ({len(summary['failed'])} failed).", "",
             "| law | metric | n | median | 5th pct | 95th pct | worst |", "|---|---|---|---|---|---|---|"]
    for law, stats in summary["laws"].items():
        for m, s in stats.items():
            lines.append(f"| {law} | {m} [{unit(m)}] | {s['n']} | {s['median']:.4g} | {s['p5']:.4g} | "
                         f"{s['p95']:.4g} | {s['worst']:.4g} |")
    lines += ["", "Paired differences (same draw, same noise), mean with a 95 % bootstrap interval:", "",
              "| difference | metric | n | mean | 95 % CI | share of draws where it is lower |",
              "|---|---|---|---|---|---|"]
    for key, stats in summary["paired"].items():
        for m, s in stats.items():
            lines.append(f"| {key} | {m} | {s['n']} | {s['mean']:.4g} | [{s['ci95'][0]:.4g}, {s['ci95'][1]:.4g}] | "
                         f"{100 * s['better_fraction']:.0f} % |")
    worst_dir = out / "worst"
    worst_dir.mkdir(exist_ok=True)
    scenario = parse_scenario(spec["scenario"], out / "scenario.toml")
    lines += ["", f"Worst samples by {spec['metrics'][0]} (rerun one as a plain scenario):", ""]
    for w in summary["worst"]:
        name = f"{summary['campaign']}_sample{w['sample']}_{w['law']}"
        params = {k: dict(v) for k, v in scenario.parameters.items()}
        for component, values in overrides(w["parameters"], scenario.name, w["law"]).items():
            params.setdefault(component, {}).update(values)
        worst = type(scenario)(name, f"{summary['campaign']} sample {w['sample']}", [w["law"]], scenario.stop_time,
                               scenario.step_size, params, vehicle=scenario.vehicle)
        path = worst_dir / f"{name}.toml"
        write_atomically(path, dump_scenario(worst))
        shown = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                          for k, v in w["parameters"].items())
        lines.append(f"- {w['law']} sample {w['sample']}: {spec['metrics'][0]} = {w[spec['metrics'][0]]:.4g} "
                     f"({shown}): `auv-cosim run --scenario {path}`")
    if summary["failed"]:
        lines += ["", "Failed runs:", ""] + [f"- sample {f['sample']} {f['law']}: {f['error']}"
                                              for f in summary["failed"][:20]]
    paths = figures(out, summary)
    lines += [""] + [f"![{p.stem}]({p.relative_to(out)})" for p in paths]
    return write_atomically(out / "report.md", "\n".join(lines) + "\n")


def _numeric(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
