"""Monte-Carlo campaigns on a real local Dask cluster: resume, failures, statistics, bad input."""

from __future__ import annotations

import csv
import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.studies.campaign import CampaignError, load_campaign, overrides, run_campaign
from cosim.studies.report import summarize, write_report

from .hosts import with_ctrl_c

EXAMPLE = Path(__file__).parent.parent / "examples" / "campaign.toml"

SMALL = """
name = "small"
scenario = "s1_nominal"
laws = ["PD", "RPD"]
samples = 8
method = "sobol"
seed = 3
stop_time = 4.0
metrics = ["rmse.z", "int.z"]

[parameters."plant.floater.B"]
distribution = "uniform"
low = 0.0
high = 18.0
"""


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def write(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def stored(out) -> int:
    """Runs committed to a campaign's store so far (0 before it exists)."""
    path = Path(out) / "results.sqlite"
    if not path.exists():
        return 0
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5) as db:
        try:
            return db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        except sqlite3.OperationalError:
            return 0


def test_small_campaign_on_dask_then_resume_runs_only_the_missing_rows(fmu_dir, tmp_path, capfd):
    campaign = load_campaign(write(tmp_path, SMALL))
    out = tmp_path / "out"
    results = run_campaign(campaign, out, fmu_dir=fmu_dir, workers=2)
    first = rows(results)
    assert len(first) == 16 and all(r["status"] == "ok" for r in first)
    assert {(r["sample"], r["law"]) for r in first} == {(str(i), law) for i in range(8) for law in ("PD", "RPD")}
    # paired: both laws of a sample saw the same draw
    by_sample = {}
    for r in first:
        by_sample.setdefault(r["sample"], set()).add(r["plant.floater.B"])
    assert all(len(v) == 1 for v in by_sample.values())
    # lose half the rows, as after an interrupted run, and run the same campaign again
    with sqlite3.connect(out / "results.sqlite") as db:
        db.execute("DELETE FROM runs WHERE sample >= 4")
    kept = first[:8]
    capfd.readouterr()
    run_campaign(campaign, out, fmu_dir=fmu_dir, workers=2)
    assert "8 runs kept" in capfd.readouterr().err
    second = rows(results)
    assert second[:8] == kept  # the kept rows are untouched, not run again
    assert len(second) == 16
    assert {(r["sample"], r["law"]) for r in second} == {(r["sample"], r["law"]) for r in first}
    again = {(r["sample"], r["law"]): r["rmse.z"] for r in second}
    assert all(again[(r["sample"], r["law"])] == r["rmse.z"] for r in first)  # deterministic


def test_a_failing_sample_is_recorded_and_the_rest_complete(fmu_dir, tmp_path):
    text = SMALL.replace("samples = 8", "samples = 4") + """
[parameters."plant.h"]
distribution = "choice"
values = [0.01, -1.0]
"""
    campaign = load_campaign(write(tmp_path, text))
    results = run_campaign(campaign, tmp_path / "out", fmu_dir=fmu_dir, workers=2)
    table = rows(results)
    failed = [r for r in table if r["status"] == "failed"]
    assert len(table) == 8 and failed and len(failed) < 8
    assert all(float(r["plant.h"]) == -1.0 and "parameter h = -1.0" in r["error"] for r in failed)
    assert all(r["status"] == "ok" for r in table if float(r["plant.h"]) > 0)
    report = write_report(tmp_path / "out")
    assert "failed" in report.read_text()
    # a rerun retries the failed runs, keeping their earlier error beside the new one
    again = rows(run_campaign(campaign, tmp_path / "out", fmu_dir=fmu_dir, serial=True, progress=False))
    retried = [r for r in again if r["status"] == "failed"]
    assert len(retried) == len(failed) and all(r["previous_error"] == r["error"] for r in retried)
    ok_before = {(r["sample"], r["law"]): r for r in table if r["status"] == "ok"}
    assert all(r == {**ok_before[(r["sample"], r["law"])]} for r in again if r["status"] == "ok")
    # --keep-failed runs nothing
    kept = rows(run_campaign(campaign, tmp_path / "out", fmu_dir=fmu_dir, serial=True, progress=False,
                             keep_failed=True))
    assert kept == again


def test_report_statistics_match_numpy(fmu_dir, tmp_path):
    campaign = load_campaign(write(tmp_path, SMALL.replace("samples = 8", "samples = 6")))
    out = tmp_path / "out"
    run_campaign(campaign, out, fmu_dir=fmu_dir, serial=True, progress=False)
    table = rows(out / "results.csv")
    summary = summarize(out)
    pd_ = {r["sample"]: float(r["rmse.z"]) for r in table if r["law"] == "PD"}
    rpd = {r["sample"]: float(r["rmse.z"]) for r in table if r["law"] == "RPD"}
    assert summary["laws"]["PD"]["rmse.z"]["median"] == pytest.approx(np.median(list(pd_.values())))
    assert summary["laws"]["RPD"]["rmse.z"]["p95"] == pytest.approx(np.percentile(list(rpd.values()), 95))
    diff = np.array([rpd[s] - pd_[s] for s in pd_])
    paired = summary["paired"]["RPD - PD"]["rmse.z"]
    assert paired["mean"] == pytest.approx(diff.mean())
    assert paired["ci95"][0] <= diff.mean() <= paired["ci95"][1]
    write_report(out)
    worst = sorted((out / "worst").glob("*.toml"))
    assert worst, "the worst samples are written as scenarios"


def test_draws_are_stratified_reproducible_extensible_and_within_bounds(tmp_path):
    text = SMALL.replace("samples = 8", "samples = 32") + """
[parameters."plant.extra_damping.N"]
distribution = "normal"
mean = 0.45
std = 0.3
low = 0.0
high = 1.5

[parameters."plant.m"]
distribution = "lognormal"
mu = 3.33
sigma = 0.05

[parameters."plant.seed"]
distribution = "choice"
values = [1, 2, 3]
"""
    campaign = load_campaign(write(tmp_path, text))
    draws = campaign.draws()
    assert draws == campaign.draws()
    b = np.array([d["plant.floater.B"] for d in draws])
    strata = np.floor(b / 18.0 * 32).astype(int)
    assert sorted(strata) == list(range(32))  # scrambled Sobol, 2^5 points: one draw per stratum
    grown = load_campaign(write(tmp_path, text), samples=64).draws()
    assert grown[:32] == draws  # more samples extend the campaign, they do not redraw it
    for method in ("sobol", "random"):
        c = load_campaign(write(tmp_path, text.replace('method = "sobol"', f'method = "{method}"')), samples=5)
        assert c.draws() == load_campaign(write(tmp_path, text.replace('method = "sobol"', f'method = "{method}"')),
                                          samples=20).draws()[:5]
    damping = np.array([d["plant.extra_damping.N"] for d in draws])
    assert damping.min() >= 0.0 and damping.max() <= 1.5
    assert all(d["plant.seed"] in (1, 2, 3) and isinstance(d["plant.seed"], int) for d in draws)
    assert all(d["plant.m"] > 0 for d in draws)


@pytest.mark.parametrize("change, needle", [
    (('"plant.floater.B"', '"plant.mass"'), "'mass' is not a parameter of AuvPlant"),
    (('"plant.floater.B"', '"hull.B"'), "unknown component 'hull'"),
    (('distribution = "uniform"\nlow = 0.0\nhigh = 18.0', 'distribution = "normal"\nmean = 1.0\nstd = -2.0'),
     "std = -2.0 must be > 0"),
    (("low = 0.0\nhigh = 18.0", "low = 5.0\nhigh = 1.0"), "low = 5.0 must be below high = 1.0"),
    (('laws = ["PD", "RPD"]', 'laws = ["PD", "LQG"]'), "unknown law 'LQG'"),
    (('distribution = "uniform"', 'distribution = "beta"'), "distribution 'beta'"),
    (("samples = 8", "samples = 0"), "samples = 0"),
    (('method = "sobol"', 'method = "lhs"'), "method 'lhs'"),
])
def test_bad_campaign_files_are_named_before_anything_runs(fmu_dir, tmp_path, change, needle):
    text = SMALL.replace(*change)
    with pytest.raises(CampaignError, match=needle):
        campaign = load_campaign(write(tmp_path, text))
        run_campaign(campaign, tmp_path / "out", fmu_dir=fmu_dir, serial=True)
    assert not (tmp_path / "out" / "results.csv").exists()


def test_an_unreachable_scheduler_is_reported(fmu_dir, tmp_path):
    campaign = load_campaign(write(tmp_path, SMALL))
    with pytest.raises(CampaignError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        run_campaign(campaign, tmp_path / "out", fmu_dir=fmu_dir, scheduler="tcp://127.0.0.1:9")
    assert rows(tmp_path / "out" / "results.csv") == []


def test_example_campaign_end_to_end_through_the_cli(fmu_dir, tmp_path):
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "campaign", str(EXAMPLE), "--samples", "4",
                          "--workers", "2", "--out", str(tmp_path / "ex"), "--fmus", str(fmu_dir)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "Paired differences" in res.stdout
    report = json.loads((tmp_path / "ex" / "report.json").read_text())
    assert report["ok"] == 8
    assert (tmp_path / "ex" / "figures" / "distributions.png").exists()


def test_ctrl_c_keeps_the_finished_rows_and_the_rerun_completes_the_rest(fmu_dir, tmp_path):
    import signal
    import time

    # 40 runs of 30 s: about 5 s of work on two workers, so the interrupt lands with most of it left
    spec = write(tmp_path, SMALL.replace("samples = 8", "samples = 20").replace("stop_time = 4.0", "stop_time = 30.0"))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "cosim.cli", "campaign", str(spec), "--workers", "2", "--out", str(out),
           "--fmus", str(fmu_dir), "--quiet"]
    proc = subprocess.Popen(with_ctrl_c(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = out / "results.csv"
    deadline = time.time() + 120
    while time.time() < deadline and stored(out) < 4:
        time.sleep(0.1)
    assert proc.poll() is None, "the campaign ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    kept = rows(results)
    assert 4 <= len(kept) < 40, len(kept)
    assert "rerun the same command" in err
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    final = rows(results)
    assert all(r in final for r in kept)  # kept as they were, not run again
    assert sorted((int(r["sample"]), r["law"]) for r in final) == [(i, law) for i in range(20) for law in ("PD", "RPD")]


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        children = (task / "children").read_text().split()
        found += [int(c) for c in children]
    return found


def test_a_killed_worker_loses_no_row(fmu_dir, tmp_path):
    import os
    import signal
    import time

    spec = write(tmp_path, SMALL.replace("samples = 8", "samples = 16").replace("stop_time = 4.0", "stop_time = 10.0"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "campaign", str(spec), "--workers", "2", "--out",
                             str(out), "--fmus", str(fmu_dir), "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    results = out / "results.csv"
    deadline = time.time() + 120
    while time.time() < deadline and stored(out) < 2:
        time.sleep(0.2)
    workers = [c for c in _children(proc.pid) if "distributed" in Path(f"/proc/{c}/cmdline").read_text()
               or "multiprocessing" in Path(f"/proc/{c}/cmdline").read_text()]
    assert workers, "no worker process found"
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    table = rows(results)
    assert sorted((int(r["sample"]), r["law"]) for r in table) == [(i, law) for i in range(16) for law in ("PD", "RPD")]
    print(f"after killing a worker: {sum(r['status'] == 'ok' for r in table)} ok, "
          f"{[r['error'][:80] for r in table if r['status'] != 'ok']}")


def test_the_observer_truth_is_computed_for_the_observer_metrics_only(fmu_dir, monkeypatch):
    """analyse() (the true disturbance, replayed through the nominal model) costs more than a compiled run's
    steps, and only the d_* metrics read what it adds: it runs for those, and the other metrics are the same
    numbers either way."""
    from cosim import observer
    from cosim.scenario import dump_scenario, load_scenario
    from cosim.studies.campaign import run_one

    calls = []
    real = observer.analyse
    monkeypatch.setattr(observer, "analyse", lambda data, system: calls.append(1) or real(data, system))
    fmus = {p.name: p.read_bytes() for p in sorted(Path(fmu_dir).glob("*.fmu"))}
    text = dump_scenario(load_scenario("s2_parametric"))
    plain = run_one(fmus, text, 5.0, "RPD", 0, {}, ["rmse.z", "int.psi"])
    assert plain["status"] == "ok" and calls == []
    both = run_one(fmus, text, 5.0, "RPD", 0, {}, ["rmse.z", "int.psi", "d_rms.z"])
    assert both["status"] == "ok" and calls == [1] and np.isfinite(both["d_rms.z"])
    assert (both["rmse.z"], both["int.psi"]) == (plain["rmse.z"], plain["int.psi"])


def test_a_laws_own_value_replaces_the_shared_one_in_that_laws_runs_alone(fmu_dir):
    """``<component>.<name>@<law>``: in that law's runs it is the parameter, whichever order the draw lists them
    in; every other law's runs keep the shared value. Measured on the FMUs, through a campaign's own run."""
    from cosim.scenario import dump_scenario, load_scenario
    from cosim.studies.campaign import run_one

    fmus = {p.name: p.read_bytes() for p in sorted(Path(fmu_dir).glob("*.fmu"))}
    text = dump_scenario(load_scenario("s2_parametric"))

    def rmse(law, values):
        row = run_one(fmus, text, 6.0, law, 0, values, ["rmse.z"])
        assert row["status"] == "ok", row["error"]
        return row["rmse.z"]

    own = {"controller.Kp.z@PID": 400.0, "controller.Kp.z": 20.0}
    listed_first = dict(reversed(own.items()))
    assert rmse("PID", own) == rmse("PID", listed_first) == rmse("PID", {"controller.Kp.z": 400.0})
    assert rmse("PID", own) != rmse("PID", {"controller.Kp.z": 20.0})
    assert rmse("PD", own) == rmse("PD", {"controller.Kp.z": 20.0}) != rmse("PD", {"controller.Kp.z": 400.0})
    assert overrides(own, "s2_parametric", "RPD") == {"controller": {"Kp.z": 20.0}}


def test_a_laws_own_parameter_is_checked_and_its_worst_runs_rerun_with_it(fmu_dir, tmp_path):
    """``@<law>`` must name a law; a worst sample written out as a scenario carries the value its law ran with."""
    from cosim.scenario import tomllib

    text = SMALL.replace("samples = 8", "samples = 2") + (
        '[parameters."controller.Kp.z{at}"]\ndistribution = "choice"\nvalues = [400.0]\n')
    with pytest.raises(CampaignError, match=r"'@PIDD' must name a law \(PD, PID, .*\) or one of the tank's"):
        load_campaign(write(tmp_path, text.format(at="@PIDD")))
    campaign = load_campaign(write(tmp_path, text.format(at="@RPD")))
    assert [p.target for p in campaign.parameters] == ["plant.floater.B", "controller.Kp.z@RPD"]
    run_campaign(campaign, tmp_path / "out", fmu_dir=fmu_dir, serial=True, progress=False)
    write_report(tmp_path / "out")
    worst = {path.stem.rsplit("_", 1)[1]: tomllib.loads(path.read_text())["parameters"]
             for path in (tmp_path / "out" / "worst").glob("*.toml")}
    assert set(worst) == {"PD", "RPD"}
    assert worst["RPD"]["controller"]["Kp.z"] == 400.0 and "Kp.z" not in worst["PD"].get("controller", {})


def test_the_pools_workers_run_without_the_sampling_profiler(fmu_dir):
    """Dask's worker profiler interrupts a task every 10 ms to walk its Python stack: a campaign's runs are CPU
    work from start to end, so the pool's workers start with it off."""
    import dask

    from cosim.studies.campaign import Pool

    with Pool(fmu_dir, workers=1) as pool:
        seen = pool.client.run(lambda: dask.config.get("distributed.worker.profile.enabled"))
    assert list(seen.values()) == [False]
