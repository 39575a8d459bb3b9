"""Figures in the paper's form, drawn from logged results (CSV), never pasted."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .metrics import tracking_error  # noqa: E402
from .results import read_csv  # noqa: E402

COLORS = {"PD": "tab:blue", "PID": "tab:green", "RPD": "tab:red", "BS": "tab:blue", "RBS": "tab:red"}


def force(d: np.ndarray, axis: str) -> tuple[np.ndarray, str]:
    """The body force along ``axis`` a log holds: what the plant applied (``plant.tau_applied.*``, after its
    saturation and thrusters), or else what the controller commanded (``controller.tau.*``)."""
    for column, what in ((f"plant.tau_applied.{axis}", "applied"), (f"controller.tau.{axis}", "commanded")):
        if column in d.dtype.names:
            return d[column], what
    raise KeyError(f"the log has neither plant.tau_applied.{axis} nor controller.tau.{axis}")


def _pushes(d: np.ndarray) -> list[tuple[float, float]]:
    """The intervals in which the disturbance pushes (any ``disturbance.w.*`` nonzero)."""
    columns = [n for n in d.dtype.names if n.startswith("disturbance.w.")]
    on = np.any([d[c] != 0.0 for c in columns], axis=0) if columns else np.zeros(len(d), bool)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], on.astype(int), [0]))))
    t = d["time"]
    return [(t[a], t[min(b, len(t) - 1)]) for a, b in zip(edges[::2], edges[1::2])]


def tracking_figure(title: str, logs: dict[str, np.ndarray], path: str | Path) -> Path:
    """Depth (left) and yaw (right): tracking with the reference dashed, errors, control inputs; the
    disturbance's pushes shaded."""
    fig, ax = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True)
    first = next(iter(logs.values()))
    t = first["time"]
    ax[0, 0].plot(t, first["trajectory.eta_d.z"], "k--", lw=1.2, label="reference")
    ax[0, 1].plot(t, np.degrees(first["trajectory.eta_d.psi"]), "k--", lw=1.2, label="reference")
    for i, (start, end) in enumerate(_pushes(first)):
        for a in ax.flat:
            a.axvspan(start, end, color="tab:orange", alpha=0.15, lw=0, label="push" if i == 0 else None)
    kinds = set()
    for order, (law, d) in enumerate(logs.items()):
        style = {"color": COLORS.get(law), "lw": 1.0, "label": law}
        ax[0, 0].plot(d["time"], d["plant.eta.z"], **style)
        ax[0, 1].plot(d["time"], np.degrees(d["plant.eta.psi"]), **style)
        ax[1, 0].plot(d["time"], tracking_error(d, "z"), **style)
        ax[1, 1].plot(d["time"], tracking_error(d, "psi"), **style)
        for a, axis in ((ax[2, 0], "Z"), (ax[2, 1], "N")):
            values, kind = force(d, axis)
            kinds.add(kind)
            # the first law's force on top: a noisy observer law drawn last would hide the others
            a.plot(d["time"], values, **style, zorder=len(logs) - order + 2)
    kind = " / ".join(sorted(kinds))
    labels = [("depth z [m]", "yaw psi [deg]"), ("depth error [m]", "yaw error [deg]"),
              (f"heave force tau_Z, {kind} [N]", f"yaw moment tau_N, {kind} [N m]")]
    for row, (left, right) in enumerate(labels):
        ax[row, 0].set_ylabel(left)
        ax[row, 1].set_ylabel(right)
        for a in ax[row]:
            a.grid(True, alpha=0.3)
    ax[0, 0].invert_yaxis()  # depth grows downwards, as the vehicle moves
    for a in ax[2]:
        a.set_xlabel("time [s]")
    ax[0, 1].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def disturbance_figure(logs: dict[str, np.ndarray], path: str | Path, law: str = "RPD") -> Path:
    """Figure 10 with the truth: per scenario, the observer's estimate over the true lumped disturbance
    (cosim/observer.py) for depth (left) and yaw (right), and the estimation error below."""
    rows = 2 * len(logs)
    fig, ax = plt.subplots(rows, 2, figsize=(11, 1.9 * rows + 0.8), sharex=True, squeeze=False)
    units = {"z": "m/s2", "psi": "rad/s2"}
    for i, (title, d) in enumerate(logs.items()):
        top, bottom = ax[2 * i], ax[2 * i + 1]
        for col, dof in enumerate(("z", "psi")):
            truth = f"observer.d.{dof}" in d.dtype.names
            estimate = d[f"observer.d_hat.{dof}"] if truth else d[f"controller.d_hat.{dof}"]
            top[col].plot(d["time"], estimate, color=COLORS.get(law), lw=0.8, label="estimate d_hat")
            if truth:
                top[col].plot(d["time"], d[f"observer.d.{dof}"], color="k", lw=1.0, ls="--", label="true d")
                bottom[col].plot(d["time"], d[f"observer.error.{dof}"], color="tab:gray", lw=0.7)
            top[col].set_ylabel(f"d {dof} [{units[dof]}]")
            bottom[col].set_ylabel(f"error [{units[dof]}]")
            for a in (top[col], bottom[col]):
                a.grid(True, alpha=0.3)
        top[0].set_title(title, fontsize=9, loc="left")
    ax[0, 1].legend(loc="best", fontsize=8)
    for a in ax[-1]:
        a.set_xlabel("time [s]")
    fig.suptitle(f"Estimated and true lumped disturbance ({law}, STA observer), and the estimation error")
    fig.tight_layout()
    return _save(fig, path)


def thrusters_figure(title: str, logs: dict[str, np.ndarray], path: str | Path) -> Path:
    """Each thruster's thrust (plant.thruster<i>.thrust), one panel per law, and the allocation's rank."""
    fig, ax = plt.subplots(len(logs) + 1, 1, figsize=(11, 2.4 * len(logs) + 2.0), sharex=True, squeeze=False)
    for a, (law, d) in zip(ax[:, 0], logs.items()):
        for name in _thrust_columns(d):
            a.plot(d["time"], d[name], lw=0.8, label=name.split(".")[1])
        a.set_ylabel(f"{law}: thrust [N]")
        a.grid(True, alpha=0.3)
        ax[-1, 0].plot(d["time"], d["plant.thrusters.rank"], color=COLORS.get(law), lw=1.0, label=law)
    ax[0, 0].legend(loc="upper left", fontsize=7, ncol=4)
    ax[-1, 0].set_ylabel("allocation rank")
    ax[-1, 0].legend(loc="best", fontsize=8)
    ax[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{title}: thruster forces")
    fig.tight_layout()
    return _save(fig, path)


def _thrust_columns(d) -> list[str]:
    return [n for n in d.dtype.names if n.startswith("plant.thruster") and n.endswith(".thrust") and np.any(d[n])]


def tradeoff_figure(errors: dict, defaults, path: str | Path) -> Path:
    """RMS estimation error against K2, depth and yaw, with and without sensor noise; defaults marked.
    ``errors`` maps (dof, noisy) to [(K2, RMS error)]."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    units = {"z": "m/s2", "psi": "rad/s2"}
    for a, dof, default in zip(ax, ("z", "psi"), defaults):
        for noisy, style in ((True, {"color": "tab:red", "label": "with sensor noise"}),
                             (False, {"color": "k", "ls": "--", "label": "without"})):
            points = [(k, e) for k, e in errors.get((dof, noisy), []) if e is not None]
            if points:
                a.plot(*zip(*points), marker="o", **style)
        a.axvline(default, color="tab:gray", lw=0.8, ls=":", label=f"default K2 = {default:g}")
        a.set_xscale("log")
        a.set_yscale("log")
        a.set_xlabel(f"K2.{dof} (K1 = sqrt(3 K2), Levant's least for K2/2 = 2 L)")
        a.set_ylabel(f"RMS error of d_hat {dof} [{units[dof]}]")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("The observer's trade-off: convergence against noise (scenario 4, RPD, after convergence)")
    fig.tight_layout()
    return _save(fig, path)


def pareto_figure(points, front, defaults, names, units, path: str | Path) -> Path:
    """Every trial, the Pareto front and the defaults, for each pair of objectives."""
    pairs = [(i, j) for i in range(len(names)) for j in range(i + 1, len(names))] or [(0, 0)]
    fig, ax = plt.subplots(1, len(pairs), figsize=(4.6 * len(pairs), 4.0), squeeze=False)
    for a, (i, j) in zip(ax[0], pairs):
        finite = [p for p in points if np.all(np.isfinite(p))]
        if finite:
            a.scatter([p[i] for p in finite], [p[j] for p in finite], s=14, color="tab:gray", alpha=0.6,
                      label="trials")
        a.scatter([p[i] for p in front], [p[j] for p in front], s=30, color="tab:red", label="Pareto front")
        a.scatter([defaults[i]], [defaults[j]], s=160, marker="*", color="k", label="hand-picked defaults")
        a.set_xlabel(f"{names[i]} [{units[i]}]")
        a.set_ylabel(f"{names[j]} [{units[j]}]")
        a.grid(True, alpha=0.3)
    ax[0][0].legend(fontsize=8)
    fig.suptitle("Robust tuning: objectives over the tuning draws (lower is better)")
    fig.tight_layout()
    return _save(fig, path)


def realtime_figure(log: np.ndarray, period: float, path: str | Path, title: str) -> Path:
    """A paced run's timing (cosim/clock.py's log): how late each step started, and its compute time in
    total and per component, against the period; overruns marked."""
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t = log["time"]
    ax[0].plot(t, log["lateness_s"] * 1e3, color="k", lw=0.7)
    ax[0].set_ylabel("start after deadline [ms]")
    ax[1].plot(t, log["compute_s"] * 1e3, color="k", lw=0.9, label="step")
    for name in (n for n in log.dtype.names if n.startswith("compute.")):
        ax[1].plot(t, log[name] * 1e3, lw=0.6, label=name.removeprefix("compute.").removesuffix("_s"))
    ax[1].axhline(period * 1e3, color="tab:red", ls="--", lw=0.8, label="period")
    over = log["overrun"] > 0
    if over.any():
        ax[1].plot(t[over], log["compute_s"][over] * 1e3, "rv", ms=5, label="overrun")
    ax[1].set_yscale("log")
    ax[1].set_ylabel("compute [ms]")
    ax[1].set_xlabel("simulated time [s]")
    ax[1].legend(fontsize=8, ncol=3)
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_results(results: str | Path, out: str | Path | None = None) -> list[Path]:
    """A tracking figure per scenario folder of a results directory (and its thruster forces where the
    plant ran its thrusters), and the disturbance estimates."""
    results = Path(results)
    out = Path(out or results / "figures")
    written, estimates = [], {}
    for folder in sorted(p for p in results.iterdir() if p.is_dir() and any(p.glob("*.csv"))):
        logs = {csv.stem: read_csv(csv) for csv in sorted(folder.glob("*.csv"), key=_law_order)}
        logs = {k: v for k, v in logs.items() if len(v) > 1}
        if not logs:
            continue
        written.append(tracking_figure(_title(folder.name), logs, out / f"{folder.name}_tracking.png"))
        if any(_thrust_columns(d) for d in logs.values()):
            written.append(thrusters_figure(_title(folder.name), logs, out / f"{folder.name}_thrusters.png"))
        robust = next((law for law in ("RPD", "RBS") if law in logs), None)
        if robust:
            estimates[f"{folder.name} ({robust})"] = logs[robust]
    if estimates:
        written.append(disturbance_figure(estimates, out / "disturbance_estimates.png", law="RPD"))
    return written


def _title(name: str) -> str:
    from .scenario import ScenarioError, load_scenario

    try:
        return load_scenario(name).title or name
    except ScenarioError:
        return name


def _law_order(csv: Path) -> int:
    order = ["PD", "PID", "RPD", "BS", "RBS"]
    return order.index(csv.stem) if csv.stem in order else len(order)


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
